"""Pinocchio C++ timed live: the reference of `nop bench`'s dynamics rows.

`pinocchio_bench.cpp` (beside this file) times Pinocchio's own ``rnea``, ``aba`` and ``crba``
on a URDF loaded with ``pinocchio::urdf::buildModel``. It is compiled here against the headers
and shared libraries of the PyPI wheel ``pin`` (its ``cmeel.prefix``, with the headers of
``cmeel-eigen`` and ``cmeel-urdfdom-headers``), with the system's C++ compiler, once per
(source, pin version, compiler, flags): the binary is cached under ``$NOP_CACHE_DIR`` (default
``$XDG_CACHE_HOME/nop`` or ``~/.cache/nop``), ``pinocchio-bench/<key>/``.

Flags: ``-O3 -march=native -DNDEBUG``, plus two that keep this build's Eigen memory layout
and allocator the same as the wheel's (compiled for baseline x86-64, 16-byte alignment), whose
compiled URDF parser fills the model this build reads: ``EIGEN_MAX_ALIGN_BYTES=16`` and
``EIGEN_MALLOC_ALREADY_ALIGNED=1`` (without them -march=native changes the layout of Pinocchio's
model and the program crashes). The timed algorithms are instantiated from the headers with
these flags, not taken from the wheel's compiled library.

`build()` raises `Unavailable` with the reason when something is missing or the compilation
fails; the bench then reports the reference as not measured."""

from __future__ import annotations

import hashlib
import json
import os
import shutil
import subprocess
import sys
import sysconfig
import tempfile
import time
from concurrent.futures import ThreadPoolExecutor
from dataclasses import dataclass, field
from importlib import metadata, resources
from pathlib import Path
from typing import Any

SOURCE = "pinocchio_bench.cpp"
OPT_FLAGS = ("-std=c++17", "-O3", "-march=native", "-DNDEBUG")
# Layout and allocator as in the wheel's compiled libraries (see the module doc).
ABI_FLAGS = ("-DEIGEN_MAX_ALIGN_BYTES=16", "-DEIGEN_MALLOC_ALREADY_ALIGNED=1")
# The definitions Pinocchio's CMake targets give their users (lib/cmake/pinocchio).
PINOCCHIO_DEFINES = (
    "-DBOOST_MPL_LIMIT_LIST_SIZE=30",
    "-DBOOST_MPL_LIMIT_VECTOR_SIZE=30",
    "-DBOOST_MPL_CFG_NO_PREPROCESSED_HEADERS",
    "-DBOOST_FUSION_INVOKE_MAX_ARITY=12",
    "-DPINOCCHIO_WITH_URDFDOM",
    "-DPINOCCHIO_URDFDOM_HEADERS_MAJOR_VERSION=3",
    "-DPINOCCHIO_URDFDOM_HEADERS_MINOR_VERSION=0",
    "-DPINOCCHIO_URDFDOM_HEADERS_PATCH_VERSION=0",
)
# The parts of the source, each its own translation unit; main alone uses the wheel's compiled
# instantiations (URDF parser, Data), the algorithms are instantiated with this build's flags.
PARTS = {
    "main": ("-DPINOCCHIO_ENABLE_TEMPLATE_INSTANTIATION",),
    "rnea": ("-DNOP_PART_RNEA",),
    "aba": ("-DNOP_PART_ABA",),
    "crba": ("-DNOP_PART_CRBA",),
}
LIBS = ("-lpinocchio_parsers", "-lpinocchio_default", "-lurdfdom_model")
# Variants the binary times, per nop function: the reference is the fastest of them.
VARIANTS = {"rnea": ("rnea",), "aba": ("aba_local", "aba_world"), "crba": ("crba_local", "crba_world")}


class Unavailable(RuntimeError):
    """Pinocchio C++ cannot be timed here; the message says why."""


@dataclass
class Build:
    """A compiled bench and how it was made."""

    binary: Path
    pin_version: str
    compiler: str
    flags: list[str]
    compiled_now: bool
    compile_s: float | None
    info: dict[str, Any] = field(default_factory=dict)

    def describe(self) -> dict[str, Any]:
        return {
            "pin_version": self.pin_version,
            "compiler": self.compiler,
            "flags": self.flags,
            "binary": str(self.binary),
            "compiled_in_this_run": self.compiled_now,
            "compile_s": self.compile_s,
        }


def cmeel_prefix() -> Path:
    """The `cmeel.prefix` folder of the installed `pin` wheel (raises `Unavailable`)."""
    try:
        version = metadata.version("pin")
    except metadata.PackageNotFoundError:
        raise Unavailable("the Python package `pin` is not installed (pip install 'nop[test]')") from None
    for key in ("platlib", "purelib"):
        prefix = Path(sysconfig.get_paths()[key]) / "cmeel.prefix"
        if (prefix / "include" / "pinocchio" / "config.hpp").is_file():
            return prefix
    raise Unavailable(f"pin {version} is installed but its C++ headers (cmeel.prefix/include/pinocchio) are not found")


def _compiler() -> tuple[str, str]:
    cxx = os.environ.get("CXX", "g++")
    path = shutil.which(cxx)
    if path is None:
        raise Unavailable(f"no C++ compiler: {cxx!r} is not on PATH (set CXX or install g++)")
    try:
        version = subprocess.run([path, "--version"], capture_output=True, text=True, timeout=30, check=True).stdout.splitlines()[0]
    except (OSError, subprocess.SubprocessError, IndexError) as e:
        raise Unavailable(f"{path} --version failed: {e}") from None
    return path, version


def cache_root() -> Path:
    if os.environ.get("NOP_CACHE_DIR"):
        return Path(os.environ["NOP_CACHE_DIR"])
    base = os.environ.get("XDG_CACHE_HOME") or str(Path.home() / ".cache")
    return Path(base) / "nop"


def _prerequisites() -> tuple[Path, str, str]:
    """The wheel's prefix, the compiler and its version (raises `Unavailable` naming what is missing)."""
    prefix = cmeel_prefix()
    for what, path, package in (
        ("Eigen headers", prefix / "include" / "eigen3" / "Eigen" / "Core", "cmeel-eigen"),
        ("urdfdom headers", prefix / "include" / "urdfdom_headers" / "urdf_model" / "model.h", "cmeel-urdfdom-headers"),
        ("libpinocchio_parsers", prefix / "lib" / "libpinocchio_parsers.so", "pin"),
    ):
        if not path.exists():
            raise Unavailable(f"{what} missing ({path} not found; pip install {package})")
    return (prefix, *_compiler())


def missing() -> str | None:
    """Why the bench cannot be built here (a missing package or compiler), or None: then a
    failure of `build` is a failure of the build itself."""
    try:
        _prerequisites()
    except Unavailable as e:
        return str(e)
    return None


def build() -> Build:
    """The compiled bench, from the cache or compiled now (raises `Unavailable`)."""
    prefix, cxx, compiler = _prerequisites()
    pin_version = metadata.version("pin")
    source = resources.files("nop.studies").joinpath(SOURCE).read_bytes()
    includes = [f"-I{prefix / 'include'}", f"-I{prefix / 'include' / 'eigen3'}", f"-I{prefix / 'include' / 'urdfdom_headers'}"]
    flags = [*OPT_FLAGS, *ABI_FLAGS, *PINOCCHIO_DEFINES]
    link = [f"-L{prefix / 'lib'}", f"-Wl,-rpath,{prefix / 'lib'}", *LIBS]
    key = hashlib.sha256(
        b"\0".join([source, pin_version.encode(), compiler.encode(), " ".join(flags + includes + link).encode(), repr(PARTS).encode()])
    ).hexdigest()[:16]
    folder = cache_root() / "pinocchio-bench" / key
    binary = folder / "pinocchio_bench"
    made = {"pin_version": pin_version, "compiler": compiler, "flags": flags}
    if binary.is_file() and os.access(binary, os.X_OK):
        return Build(binary, pin_version, compiler, flags, False, None, made)
    folder.mkdir(parents=True, exist_ok=True)
    print(f"nop: compiling the Pinocchio C++ bench into {folder} (once; minutes)", file=sys.stderr, flush=True)
    start = time.perf_counter()
    with tempfile.TemporaryDirectory(dir=folder, prefix="build-") as tmp:
        src = Path(tmp) / SOURCE
        src.write_bytes(source)

        def compile_part(part: str) -> Path:
            obj = Path(tmp) / f"{part}.o"
            _run([cxx, *flags, *PARTS[part], *includes, "-c", str(src), "-o", str(obj)], f"compiling {SOURCE} ({part})")
            return obj

        # The parts are independent: compile them side by side on the cores this process may use.
        cores = len(os.sched_getaffinity(0)) if hasattr(os, "sched_getaffinity") else (os.cpu_count() or 1)
        with ThreadPoolExecutor(max_workers=max(1, min(len(PARTS), cores))) as pool:
            objects = list(pool.map(compile_part, PARTS))
        out = Path(tmp) / "pinocchio_bench"
        _run([cxx, *flags, *map(str, objects), "-o", str(out), *link], f"linking {SOURCE}")
        os.replace(out, binary)  # atomic: a half-written binary is never in the cache
    seconds = time.perf_counter() - start
    (folder / "build.json").write_text(json.dumps({**made, "compile_s": seconds}, indent=2) + "\n")
    return Build(binary, pin_version, compiler, flags, True, seconds, made)


def _run(cmd: list[str], what: str) -> None:
    try:
        done = subprocess.run(cmd, capture_output=True, text=True, timeout=1800)
    except (OSError, subprocess.SubprocessError) as e:
        raise Unavailable(f"{what} failed: {e}") from None
    if done.returncode != 0:
        tail = " ".join(done.stderr.strip().splitlines()[-3:])[-500:]
        raise Unavailable(f"{what} failed (exit {done.returncode}): {tail}")


def run(binary: Path, urdf: str | Path, samples: int, inner: int) -> dict[str, Any]:
    """One run of the bench: its JSON (per-call seconds of every variant, results at the state).
    Raises `Unavailable` when it fails or prints something else."""
    try:
        done = subprocess.run([str(binary), str(urdf), str(samples), str(inner)], capture_output=True, text=True, timeout=600)
    except (OSError, subprocess.SubprocessError) as e:
        raise Unavailable(f"running {binary} failed: {e}") from None
    if done.returncode != 0:
        raise Unavailable(f"{binary.name} exited {done.returncode}: {done.stderr.strip()[-500:]}")
    try:
        out = json.loads(done.stdout)
    except json.JSONDecodeError as e:
        raise Unavailable(f"{binary.name} printed no JSON ({e})") from None
    missing = [v for names in VARIANTS.values() for v in names if v not in out.get("seconds", {})]
    if missing:
        raise Unavailable(f"{binary.name} printed no timings for {missing}")
    return out


def bundled_urdf() -> Path:
    """The file `nop.Robot.xarm6()` is built from."""
    return Path(str(resources.files("nop").joinpath("data/xarm6.urdf")))


if __name__ == "__main__":  # python -m nop.studies.pinocchio_ref [URDF]: build and run once
    b = build()
    print(
        json.dumps({"build": b.describe(), "run": run(b.binary, sys.argv[1] if len(sys.argv) > 1 else bundled_urdf(), 5, 1000)}, indent=1)
    )
