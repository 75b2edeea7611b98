"""Command-line arguments that `nop`'s commands and the training scripts share (``--lock``):
one parser for each, so ``nop demo --lock`` and ``train_fno.py --lock`` read the same text."""

from __future__ import annotations

import argparse


def lock_argument(text: str) -> tuple[str, float]:
    """One ``--lock NAME[=VALUE]``: the joint's name and its value (0 without one)."""
    name, sep, value = text.partition("=")
    if not name:
        raise argparse.ArgumentTypeError(f"{text!r}: expected NAME or NAME=VALUE")
    try:
        return name, float(value) if sep else 0.0
    except ValueError:
        raise argparse.ArgumentTypeError(f"{text!r}: VALUE must be a number (rad or m)") from None


def locks(args: argparse.Namespace) -> dict[str, float] | None:
    """The joints of ``--lock``, {name: value} (None without any); a joint named twice is refused."""
    from nop.errors import config_error

    out: dict[str, float] = {}
    for name, value in getattr(args, "lock", None) or []:
        if name in out:
            raise config_error(f"locked_joints['{name}']", value, f"each joint locked once: --lock {name} is given twice")
        out[name] = value
    if out and not getattr(args, "urdf", None):
        raise config_error("lock", out, "--lock with --urdf PATH (the bundled xArm6 is used as published)")
    return out or None
