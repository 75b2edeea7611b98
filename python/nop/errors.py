"""The exception hierarchy of nop: everything it raises derives from `NopError`.

The classes are created by the compiled core (`nop._core`), which raises them
with the details as attributes; this module is where they are documented and
imported from. ``config_error(field, value, expected)`` builds a
``ConfigError`` ``io_error(path, detail)`` a ``NopIOError`` and
``shape_error(what, expected, got)`` a ``ShapeError``, worded
as the core's.
"""

from __future__ import annotations

from nop._core import (
    ConfigError,
    DivergenceError,
    InputError,
    ModelError,
    NopError,
    NopIOError,
    RuntimeLibraryError,
    ShapeError,
    UrdfError,
    config_error,
    io_error,
    shape_error,
)

__all__ = [
    "NopError",
    "UrdfError",
    "ShapeError",
    "InputError",
    "ConfigError",
    "DivergenceError",
    "NopIOError",
    "RuntimeLibraryError",
    "ModelError",
    "config_error",
    "io_error",
    "shape_error",
]
