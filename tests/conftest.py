"""Helpers shared by the tests: the vendor's files outside the repository, and cards edited on purpose."""

from __future__ import annotations

import json
import os
from pathlib import Path
from typing import Any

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


def write_card(path: Path, card: dict[str, Any]) -> None:
    """Write a model card edited on purpose, sealed again (what ``nop card reseal`` does, without
    its field checks), so that the field checks, not the card's seal, are what a test exercises."""
    import nop

    text = json.dumps(card, allow_nan=True)
    try:
        text = nop.ModelCard.seal_text(text)
    except nop.ModelError:  # not JSON nop reads (NaN): written as it is, and its loader says so
        pass
    path.write_text(text)
