"""The exception hierarchy of nop: everything it raises derives from `NopError`.

The Rust core reports a typed error; the bindings turn each kind into one of
these classes, with the details as attributes.
"""

from __future__ import annotations


class NopError(Exception):
    """Base class of every error nop raises."""


class UrdfError(NopError, ValueError):
    """A robot description that cannot be read or is not a supported tree.

    Attributes: ``source`` (the file, or ``"<string>"``), ``detail``.
    """


class ShapeError(NopError, ValueError):
    """An array of the wrong shape, length or dtype.

    Attributes: ``what`` (the argument), ``expected``, ``got``.
    """


class InputError(NopError, ValueError):
    """An input value that cannot be used (for example NaN or infinity)."""


class ConfigError(NopError, ValueError):
    """An invalid parameter value. Attributes: ``field``, ``value``, ``expected``."""


class DivergenceError(NopError, RuntimeError):
    """A simulation that diverged. Attributes: ``time`` (s), ``step``, ``detail``."""


class NopIOError(NopError, OSError):
    """A file that cannot be read or written. Attributes: ``path``, ``detail``."""


class RuntimeLibraryError(NopError, ImportError):
    """The ONNX Runtime library is missing, cannot be loaded or is too old.

    Attributes: ``library`` (the path tried), ``detail``. Fix: ``pip install
    onnxruntime`` or set ``ORT_DYLIB_PATH`` to ``libonnxruntime.so.*``.
    """


class ModelError(NopError, ValueError):
    """A neural operator file (.onnx or its model card) that cannot be used.

    Attributes: ``path``, ``detail``.
    """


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
]
