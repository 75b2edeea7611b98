"""nop's C ABI timed from C: the C caller of `nop bench`'s compensator rows.

`c_abi_bench.c` (beside this file) runs the ticks of `nop.studies.bench.compensator_overhead`
through nop.h: the same schedule of measurements and the same noise (from a file this module
writes), the same plant (the bundled xArm6 through ``nop_robot_rk4_step``, its input the command
of D earlier), and times ``nop_compensator_measure`` + ``nop_compensator_command`` per tick with
``clock_gettime`` around the two calls only: the C caller's cost, no Python in it.

The library is the one pkg-config finds as ``nop`` (``make c-lib`` writes
``target/ci/pkgconfig/nop.pc``: ``PKG_CONFIG_PATH=target/ci/pkgconfig nop bench``; ``make
install-c`` installs one). It is compiled with the system's C compiler (``-O2``) into a
temporary folder each time (a second), linked against the shared library. `build()` raises
`Unavailable` with the reason when something is missing; the bench then reports the C row as
not measured and why."""

from __future__ import annotations

import os
import shutil
import subprocess
import tempfile
from dataclasses import dataclass
from importlib import resources
from pathlib import Path
from typing import Any

import numpy as np

SOURCE = "c_abi_bench.c"
FLAGS = ("-std=c11", "-O2", "-ffp-contract=off")


class Unavailable(RuntimeError):
    """The C ABI cannot be timed here; the message says why."""


@dataclass
class Build:
    """A compiled C caller: its folder (removed by `close`), binary, compiler and library."""

    folder: Path
    binary: Path
    compiler: str
    libdir: str

    def close(self) -> None:
        shutil.rmtree(self.folder, ignore_errors=True)


def _pkg_config(*args: str) -> str:
    tool = shutil.which("pkg-config")
    if tool is None:
        raise Unavailable("no pkg-config on PATH (it finds nop's C library, nop.pc)")
    done = subprocess.run([tool, *args, "nop"], capture_output=True, text=True, check=False)
    if done.returncode != 0:
        raise Unavailable(
            "pkg-config finds no nop.pc: build the C ABI with `make c-lib` and set "
            "PKG_CONFIG_PATH=target/ci/pkgconfig (or `make install-c`)"
        )
    return done.stdout.strip()


def build() -> Build:
    """The C caller compiled against the shared libnop that pkg-config finds (raises `Unavailable`)."""
    compiler = os.environ.get("CC") or shutil.which("cc") or shutil.which("gcc")
    if not compiler:
        raise Unavailable("no C compiler (cc, gcc or $CC)")
    cflags, libs, libdir = _pkg_config("--cflags").split(), _pkg_config("--libs").split(), _pkg_config("--variable=libdir")
    folder = Path(tempfile.mkdtemp(prefix="nop-c-abi-bench-"))
    src, binary = folder / SOURCE, folder / "c_abi_bench"
    src.write_bytes(resources.files("nop.studies").joinpath(SOURCE).read_bytes())
    cmd = [compiler, *FLAGS, *cflags, str(src), *libs, f"-Wl,-rpath,{libdir}", "-o", str(binary)]
    done = subprocess.run(cmd, capture_output=True, text=True, check=False, timeout=300)
    if done.returncode != 0:
        shutil.rmtree(folder, ignore_errors=True)
        tail = " ".join(done.stderr.strip().splitlines()[-3:])[-500:]
        raise Unavailable(f"compiling {SOURCE} failed (exit {done.returncode}): {tail}")
    return Build(folder, binary, compiler, libdir)


def run(build: Build, config_json: str, steps: int, samples: dict[int, np.ndarray], nv: int) -> dict[str, Any]:
    """The C caller over `steps` ticks with the measurement noise `samples` ({tick: noise (2nv,)}):
    per-tick nanoseconds (``tick_ns``) and the commands sent (``commands``, steps × nv)."""
    schedule, out = build.folder / "schedule.txt", build.folder / "ticks.bin"
    lines = [config_json.replace("\n", " "), f"{steps} {len(samples)}"]
    lines += [f"{k} " + " ".join(f"{v:.17g}" for v in noise) for k, noise in sorted(samples.items())]
    schedule.write_text("\n".join(lines) + "\n")
    done = subprocess.run([str(build.binary), str(schedule), str(out)], capture_output=True, text=True, check=False, timeout=600)
    if done.returncode != 0:
        raise Unavailable(f"{SOURCE} failed (exit {done.returncode}): {done.stderr.strip()[-500:]}")
    raw = out.read_bytes()
    ticks = np.frombuffer(raw[: 8 * steps], dtype=np.int64)
    commands = np.frombuffer(raw[8 * steps :], dtype=np.float64).reshape(steps, nv)
    return {"tick_ns": ticks, "commands": commands}
