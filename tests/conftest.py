"""Helpers shared by the tests: the vendor's files outside the repository."""

from __future__ import annotations

import os
from pathlib import Path

REPO_ROOT = Path(__file__).resolve().parents[1]


def shared_dirs() -> list[Path]:
    """Where the vendor's files (e.g. ``robots/xarm6.urdf``) may be: ``$NOP_SHARED_DIR``, and
    ``shared/`` beside the repository root. Nowhere else: a clone placed anywhere passes alike."""
    env = os.environ.get("NOP_SHARED_DIR")
    return [*([Path(env)] if env else []), REPO_ROOT.parent / "shared"]


def shared_file(relative: str) -> tuple[Path | None, str]:
    """The vendor's file ``relative`` (e.g. ``robots/xarm6.urdf``), or None, with the reason to
    skip: where it was looked for and how to point the tests at it."""
    looked = [d / relative for d in shared_dirs()]
    found = next((p for p in looked if p.is_file()), None)
    reason = f"the vendor's {relative} is absent (looked in {', '.join(map(str, looked))}); set NOP_SHARED_DIR to the folder that holds it"
    return found, reason
