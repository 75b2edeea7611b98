"""Command-line arguments that `nop`'s commands and the training scripts share: one
parser for each kind of value, so ``nop demo --lock`` and ``train_fno.py --lock`` read
the same text, and every count, duration and σ of every command is checked by the same
function before any work starts (``--threads -1``, ``--seeds 0``: refused by name, never
replaced by a default).

Each is an argparse ``type=``: a bad value is an ``ArgumentTypeError``, which argparse
reports as ``argument --FLAG: ...`` (one line and exit status 2, `nop.cli`)."""

from __future__ import annotations

import argparse
import math
import re
import sys
from collections.abc import Callable
from typing import Any, NoReturn

from nop import _core

MAX_THREADS: int = _core.MAX_THREADS
"""The core's limit on worker threads (errors.md, ``nop_core::sim::config::limits``), read from it."""
MAX_INT = 2**63 - 1
"""The largest count any flag takes: beyond it a count does not fit the core's integers."""
MAX_SEED = 2**64 - 1
"""Seeds are integers in [0, 2⁶⁴)."""


_NUMBER = re.compile(r"^-(\d+\.?\d*|\.\d+)([eE][-+]?\d+)?$")


class Parser(argparse.ArgumentParser):
    """An ``ArgumentParser`` whose usage errors are one line on stderr and exit status 2:
    ``PROG: error: MESSAGE (try `PROG --help`)``, without the usage block. An unknown
    flag is named as such even where a required argument is missing too (argparse
    alone reports ``nop --bogus`` as "the following arguments are required: command").
    Subcommands' parsers are of this class too (``add_subparsers`` makes them so)."""

    _arguments: list[str] | None = None

    def parse_known_args(self, *args: Any, **kwargs: Any) -> Any:
        argv = args[0] if args else kwargs.get("args")
        self._arguments = list(sys.argv[1:] if argv is None else argv)
        return super().parse_known_args(*args, **kwargs)

    def _unknown_flags(self) -> list[str]:
        """The tokens of this parser's arguments that look like flags and are none of its own."""
        unknown = []
        for token in self._arguments or []:
            if token == "--":
                break
            if not token.startswith("-") or token == "-" or _NUMBER.match(token):
                continue
            name = token.split("=", 1)[0]
            if not any(option.startswith(name) for option in self._option_string_actions):
                unknown.append(token)
        return unknown

    def error(self, message: str) -> NoReturn:
        if message.startswith("the following arguments are required"):
            unknown = self._unknown_flags()
            if unknown:
                message = f"unrecognized arguments: {' '.join(unknown)}"
            else:
                for action in self._subparsers._group_actions if self._subparsers is not None else ():
                    if message.endswith(f": {action.dest}") and isinstance(action.choices, dict):
                        message = f"a command is required ({', '.join(action.choices)})"
        line = " ".join(message.split())
        self.exit(2, f"{self.prog}: error: {line} (try `{self.prog} --help`)\n")


def _integer(text: str) -> int:
    try:
        return int(text, 10)
    except ValueError:
        raise argparse.ArgumentTypeError(f"{text!r} is not an integer") from None


def integer(minimum: int, maximum: int = MAX_INT, what: str = "") -> Callable[[str], int]:
    """The ``type=`` of an integer flag in [`minimum`, `maximum`]; `what` words the range
    in the message (default "a positive integer" or "an integer ≥ minimum")."""
    expected = what or ("a positive integer" if minimum == 1 else f"an integer ≥ {minimum}")

    def parse(text: str) -> int:
        value = _integer(text)
        if value < minimum:
            raise argparse.ArgumentTypeError(f"{value}: expected {expected}")
        if value > maximum:
            raise argparse.ArgumentTypeError(f"{value}: expected {what or f'at most {maximum}'}")
        return value

    parse.__name__ = "integer"
    return parse


positive_int = integer(1)
"""A count of at least 1 (pairs, seeds per point, arms, rollouts per shard, steps)."""
non_negative_int = integer(0)
"""A count that may be 0 (DAgger iterations: 0 is none)."""
threads = integer(1, MAX_THREADS, what=f"a number of threads from 1 to {MAX_THREADS}")
"""Worker threads: 1 to `MAX_THREADS`."""
seed = integer(0, MAX_SEED, what="a seed, an integer in [0, 2**64)")
"""A seed, [0, 2⁶⁴)."""


def _finite(text: str) -> float:
    try:
        value = float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"{text!r} is not a number") from None
    if not math.isfinite(value):
        raise argparse.ArgumentTypeError(f"{text!r}: expected a finite number")
    return value


def positive_float(text: str) -> float:
    """A finite number > 0 (seconds, minutes, a delay, a threshold)."""
    value = _finite(text)
    if value <= 0:
        raise argparse.ArgumentTypeError(f"{text}: expected a finite number > 0")
    return value


def non_negative_float(text: str) -> float:
    """A finite number ≥ 0 (a noise σ, a window that may be 0)."""
    value = _finite(text)
    if value < 0:
        raise argparse.ArgumentTypeError(f"{text}: expected a finite number ≥ 0")
    return value


def lock_argument(text: str) -> tuple[str, float]:
    """One ``--lock NAME[=VALUE]``: the joint's name and its value (0 without one)."""
    name, sep, value = text.partition("=")
    if not name:
        raise argparse.ArgumentTypeError(f"{text!r}: expected NAME or NAME=VALUE")
    try:
        number = float(value) if sep else 0.0
    except ValueError:
        raise argparse.ArgumentTypeError(f"{text!r}: VALUE must be a number (rad or m)") from None
    if not math.isfinite(number):
        raise argparse.ArgumentTypeError(f"{text!r}: VALUE must be a finite number (rad or m)")
    return name, number


def locks(args: object) -> dict[str, float] | None:
    """The joints of ``--lock`` (`args.lock`, of a command line or of options), {name: value} (None
    without any); a joint named twice is refused."""
    from nop.errors import config_error

    out: dict[str, float] = {}
    for name, value in getattr(args, "lock", None) or []:
        if name in out:
            raise config_error(f"locked_joints['{name}']", value, f"each joint locked once: --lock {name} is given twice")
        out[name] = value
    if out and not getattr(args, "urdf", None):
        raise config_error("lock", out, "--lock with --urdf PATH (the bundled xArm6 is used as published)")
    return out or None
