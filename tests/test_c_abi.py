"""The C ABI (crates/nop-c) from C and C++: the 1 kHz C++ example (examples/cpp/loop_1khz.cpp)
built with g++ against libnop.a and run; its measurements replayed through Python's
`nop.Compensator` give its commands bit for bit. A C program built against libnop.so checks the
error codes (NULL, wrong length, freed handle, ...), and the pkg-config file names the tree.

The libraries are `make c-lib`'s (target/ci, or $NOP_C_LIB_DIR). Without them or without g++/gcc
these tests skip, except under NOP_REQUIRE_C_ABI=1 (set by `make test`), where they fail."""

from __future__ import annotations

import os
import shutil
import subprocess
from pathlib import Path

import numpy as np
import pytest

import nop

ROOT = Path(__file__).resolve().parents[1]
LIB_DIR = Path(os.environ.get("NOP_C_LIB_DIR", ROOT / "target" / "ci"))
INCLUDE = ROOT / "crates" / "nop-c" / "include"


def _missing(what: str) -> None:
    if os.environ.get("NOP_REQUIRE_C_ABI") == "1":
        pytest.fail(f"{what} and NOP_REQUIRE_C_ABI=1 (make test builds the libraries with `make c-lib`)")
    pytest.skip(f"{what} (build the C ABI with `make c-lib`; NOP_REQUIRE_C_ABI=1 makes this a failure)")


def _compiler(name: str) -> str:
    path = shutil.which(name)
    if path is None:
        _missing(f"no {name} on PATH")
    return str(path)


def _library(name: str) -> Path:
    path = LIB_DIR / name
    if not path.is_file():
        _missing(f"{path} is missing")
    return path


def _build(tmp: Path, command: list[str]) -> None:
    done = subprocess.run(command, capture_output=True, text=True, timeout=120, check=False)
    assert done.returncode == 0, f"{' '.join(command)}\n{done.stdout}\n{done.stderr}"


def _read_log(path: Path) -> tuple[str, list[tuple[float, np.ndarray]], list[tuple[float, np.ndarray]]]:
    """The example's log: its config JSON, its measurements (t, x) and its commands (t, u)."""
    config, measurements, commands = "", [], []
    for line in path.read_text().splitlines():
        if line.startswith("# config "):
            config = line[len("# config ") :]
            continue
        if line.startswith("#"):
            continue
        kind, t, *values = line.split()
        row = (float(t), np.array([float(v) for v in values]))
        (measurements if kind == "m" else commands).append(row)
    return config, measurements, commands


@pytest.fixture(scope="module")
def example_run(tmp_path_factory: pytest.TempPathFactory) -> tuple[Path, str]:
    """The C++ example built against libnop.a and run for 3 s paced at 1 kHz: its log and its output."""
    gxx = _compiler("g++")
    static = _library("libnop.a")
    tmp = tmp_path_factory.mktemp("cpp")
    binary = tmp / "loop_1khz"
    source = ROOT / "examples" / "cpp" / "loop_1khz.cpp"
    libs = ["-lm", "-lrt", "-lpthread", "-ldl", "-lgcc_s", "-lutil", "-lc"]
    _build(
        tmp, [gxx, "-std=c++17", "-O2", "-Wall", "-Wextra", "-Werror", f"-I{INCLUDE}", str(source), str(static), *libs, "-o", str(binary)]
    )
    log = tmp / "loop.log"
    done = subprocess.run([str(binary), "--seconds", "3", "--log", str(log)], capture_output=True, text=True, timeout=60, check=False)
    assert done.returncode == 0, done.stderr
    return log, done.stdout


def test_the_cpp_example_commands_equal_the_python_compensators_bit_for_bit(example_run: tuple[Path, str]) -> None:
    log, out = example_run
    config_json, measurements, commands = _read_log(log)
    assert len(commands) == 3000 and len(measurements) == 60, out
    assert "3000 ticks of 1 ms (paced), 60 measurements, 3000 commands" in out
    comp = nop.Compensator(nop.Robot.xarm6(), nop.Config.from_json(config_json), predictor="numerical")
    pending = iter(measurements)
    nxt = next(pending, None)
    ours = []
    for t, _ in commands:
        if nxt is not None and nxt[0] == t:
            assert comp.measure(t, nxt[1])
            nxt = next(pending, None)
        ours.append(comp.command(t))
    theirs = np.array([u for _, u in commands])
    ours_a = np.array(ours)
    assert np.all(np.isfinite(theirs))
    # Bit for bit: the same float64 bits at every tick and joint.
    assert np.array_equal(ours_a.view(np.uint64), theirs.view(np.uint64)), np.abs(ours_a - theirs).max()
    # The loop was a real delayed loop: the commands moved with the reference, not a constant.
    assert np.ptp(theirs[:, 0]) > 1e-3


def test_from_c_bad_input_gets_a_status_and_nothing_crashes(tmp_path: Path) -> None:
    gcc = _compiler("gcc")
    _library("libnop.so")
    binary = tmp_path / "abi_errors"
    source = ROOT / "tests" / "c" / "abi_errors.c"
    flags = ["-std=c11", "-Wall", "-Wextra", "-Werror", "-pedantic"]
    _build(tmp_path, [gcc, *flags, f"-I{INCLUDE}", str(source), f"-L{LIB_DIR}", "-lnop", f"-Wl,-rpath,{LIB_DIR}", "-o", str(binary)])
    done = subprocess.run([str(binary)], capture_output=True, text=True, timeout=60, check=False)
    assert done.returncode == 0, done.stdout + done.stderr
    assert "all checks passed" in done.stdout
    assert done.stdout.count("\nok ") >= 20


def test_the_pkg_config_file_names_this_tree() -> None:
    pc = LIB_DIR / "pkgconfig" / "nop.pc"
    if not pc.is_file():
        _missing(f"{pc} is missing")
    pkg_config = shutil.which("pkg-config")
    if pkg_config is None:
        pytest.skip("no pkg-config on PATH")
    env = {**os.environ, "PKG_CONFIG_PATH": str(pc.parent)}
    flags = subprocess.run([pkg_config, "--cflags", "--libs", "nop"], capture_output=True, text=True, env=env, check=True).stdout.split()
    assert flags == [f"-I{INCLUDE}", f"-L{LIB_DIR}", "-lnop"]
    version = subprocess.run([pkg_config, "--modversion", "nop"], capture_output=True, text=True, env=env, check=True).stdout.strip()
    assert version == nop.__version__


def test_nop_bench_times_the_c_caller_beside_python_on_the_same_ticks(monkeypatch: pytest.MonkeyPatch, tmp_path: Path) -> None:
    from nop.studies import bench

    pc = LIB_DIR / "pkgconfig" / "nop.pc"
    if not pc.is_file() or shutil.which("pkg-config") is None or shutil.which("cc") is None:
        _missing(f"{pc}, pkg-config or cc is missing")
    monkeypatch.setenv("PKG_CONFIG_PATH", str(pc.parent))
    r = bench.compensator_overhead(duration=1.0)
    c = r["c_abi"]
    assert c["measured"], c
    assert c["commands_equal_python"], "the C caller's commands differ from Python's on the same measurements"
    assert 0 < c["tick_median_us"] <= c["tick_p99_us"]
    assert "nop's C ABI from C" in bench.format_compensator(r) and "bit for bit the same as Python's" in bench.format_compensator(r)
    # Without the library the row says why, and the Python rows stand.
    monkeypatch.setenv("PKG_CONFIG_PATH", str(tmp_path))
    monkeypatch.setenv("PKG_CONFIG_LIBDIR", str(tmp_path))
    r = bench.compensator_overhead(duration=0.2)
    assert not r["c_abi"]["measured"] and "make c-lib" in r["c_abi"]["why"]
    assert "not measured" in bench.format_compensator(r) and r["tick_median_us"] > 0
