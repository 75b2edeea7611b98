"""What every study returns: `StudyResult`, its measured record (the JSON it writes), its
table (Markdown) and the files it wrote; each study's subclass names its own fields."""

from __future__ import annotations

import json
import math
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np


@dataclass
class StudyResult:
    """A study's outcome. ``data`` is the record as written to its JSON file (every number with
    its configuration and provenance); ``result["rows"]`` reads it as the dict it is."""

    data: dict[str, Any]
    table: str
    files: list[Path] = field(default_factory=list)

    def __getitem__(self, key: str) -> Any:
        return self.data[key]

    @property
    def notes(self) -> list[str]:
        """What was left out, and why."""
        return list(self.data.get("notes", []))

    def to_json(self) -> str:
        """The record as JSON (NaN as NaN, as Python's json writes it)."""
        return json.dumps(self.data, indent=2)


def strict_json(x: Any) -> Any:
    """`x` as strict JSON: infinite ratios (a divergence) and NaN become null."""
    if isinstance(x, dict):
        return {k: strict_json(v) for k, v in x.items()}
    if isinstance(x, (list, tuple)):
        return [strict_json(v) for v in x]
    if isinstance(x, np.generic):
        x = x.item()
    if isinstance(x, float) and not math.isfinite(x):
        return None
    return x
