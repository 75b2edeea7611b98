"""The ONNX Runtime library that nop-core's neural predictors load.

nop-core does not link ONNX Runtime; it opens the ``libonnxruntime.so.*`` that
the PyPI ``onnxruntime`` wheel ships, at run time. ``ORT_DYLIB_PATH`` (an
absolute path to that file) overrides the search.
"""

from __future__ import annotations

import importlib.util
import os
from pathlib import Path
from typing import Any

from nop.errors import RuntimeLibraryError

MIN_VERSION = "1.22"


def _library_in(capi: Path) -> Path | None:
    names = [p for p in capi.glob("*onnxruntime*") if p.is_file() and "providers" not in p.name]
    names = [p for p in names if p.name.startswith("libonnxruntime.so") or p.name.endswith(".dylib") or p.name == "onnxruntime.dll"]
    # The fully versioned file (libonnxruntime.so.1.32.0) rather than a link.
    return max(names, key=lambda p: len(p.name), default=None)


def library_path() -> str:
    """Absolute path of the ONNX Runtime library: ``ORT_DYLIB_PATH`` when set,
    else the one inside the installed ``onnxruntime`` package (not imported)."""
    env = os.environ.get("ORT_DYLIB_PATH")
    if env:
        return env
    spec = importlib.util.find_spec("onnxruntime")
    if spec is None or not spec.submodule_search_locations:
        err = RuntimeLibraryError(
            f"the onnxruntime package is not installed: the neural predictors need its libonnxruntime.so "
            f"(pip install 'onnxruntime>={MIN_VERSION}', or set ORT_DYLIB_PATH to the library's absolute path)"
        )
        err.library, err.detail = "libonnxruntime.so", "onnxruntime not installed"
        raise err
    for location in spec.submodule_search_locations:
        found = _library_in(Path(location) / "capi")
        if found is not None:
            return str(found.resolve())
    capi = Path(list(spec.submodule_search_locations)[0]) / "capi"
    err = RuntimeLibraryError(f"no libonnxruntime.so.* in {capi}: reinstall onnxruntime or set ORT_DYLIB_PATH")
    err.library, err.detail = str(capi), "library file missing"
    raise err


def runtime_info() -> dict[str, Any]:
    """Load ONNX Runtime into nop-core (once per process); returns its path and version."""
    from nop import _core

    return dict(_core.runtime_info(library_path()))


def operator(path: str | os.PathLike[str] | None = None, case: int | None = None, threads: int = 1) -> Any:
    """An exported operator in nop-core's own ONNX Runtime session (the one the
    closed loop runs), default the bundled xArm6 model of `case`.

    ``op.evaluate(measurement, input_history[, reference])`` gives one
    evaluation; ``op.time(samples)`` the seconds per call.
    """
    from nop import _core
    from nop.errors import ConfigError
    from nop.export import bundled_model

    if path is None:
        if case is None:
            raise ConfigError("pass path= or case= (1 for M̂, 2 for P̂)")
        path = bundled_model(case)
    op = _core.Operator(str(path), threads=int(threads), library=library_path())
    if case is not None and op.case != case:
        raise ConfigError(f"{path} is a case-{op.case} model, expected case {case}")
    return op
