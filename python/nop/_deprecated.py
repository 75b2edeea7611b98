"""Deprecated module paths: each old path is the new module itself (the same object, so every
name and every ``isinstance`` agrees), with a `DeprecationWarning` when it is first imported.
They stay for one release (CHANGELOG.md says which, and where each went)."""

from __future__ import annotations

import importlib
import sys
import warnings

RELEASE = "0.3"
"""The release that removes the deprecated paths."""


def alias(old: str, new: str) -> None:
    """Make module `old` (being imported) the module `new`, with a `DeprecationWarning` that
    names the new path."""
    warnings.warn(f"{old} is deprecated: import {new} instead ({old} goes in nop {RELEASE})", DeprecationWarning, stacklevel=3)
    sys.modules[old] = importlib.import_module(new)
