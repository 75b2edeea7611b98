"""Hostile but realistic input (issue 12): every probe gets a typed `nop.NopError`
naming what is wrong, or the right answer; never a crash, a hang, a panic, a
silent NaN or memory read in the wrong order. Probes that could crash or hang
the interpreter run in a subprocess under a timeout."""

from __future__ import annotations

import json
import os
import subprocess
import sys
import textwrap
import threading
from pathlib import Path

import numpy as np
import pytest
from conftest import write_card

import nop

ROBOT = nop.Robot.xarm6()
RNG = np.random.default_rng(0)
Q = RNG.uniform(-1, 1, (50, 6))
V = RNG.uniform(-1, 1, (50, 6))
A = RNG.uniform(-1, 1, (50, 6))


def _in_subprocess(code: str, timeout: float = 60) -> subprocess.CompletedProcess:
    # faulthandler: a crash in the child shows its stack in stderr.
    return subprocess.run(
        [sys.executable, "-X", "faulthandler", "-c", textwrap.dedent(code)], capture_output=True, text=True, timeout=timeout
    )


# --- array layouts ------------------------------------------------------------

LAYOUTS = {
    "fortran": lambda a: np.asfortranarray(a),
    "transposed view": lambda a: np.ascontiguousarray(a.T).T,
    "strided": lambda a: np.repeat(a, 2, axis=0)[::2],
    "reversed": lambda a: a[::-1].copy()[::-1],
    "float32": lambda a: a.astype(np.float32),
    "int-valued": lambda a: np.round(a * 3).astype(np.int64),
}


@pytest.mark.parametrize("layout", LAYOUTS)
def test_every_array_layout_reads_the_same_values(layout):
    f = LAYOUTS[layout]
    q, v, a = (f(x) for x in (Q, V, A))
    ref = [np.asarray(x, dtype=np.float64) for x in (q, v, a)]
    np.testing.assert_array_equal(ROBOT.gravity(q), ROBOT.gravity(np.ascontiguousarray(ref[0])))
    np.testing.assert_array_equal(ROBOT.aba(q, v, a), ROBOT.aba(*[np.ascontiguousarray(x) for x in ref]))
    np.testing.assert_array_equal(ROBOT.crba(q), ROBOT.crba(np.ascontiguousarray(ref[0])))


def test_fortran_reference_and_history_are_read_in_logical_order():
    cfg = nop.Config(duration=0.5)
    t = np.arange(0, 0.5 + cfg.delay + 1e-9, cfg.dt)
    q = 0.1 * np.sin(t[:, None] + np.arange(6))
    a = nop.simulate(config=cfg, reference=q, seed=1)
    b = nop.simulate(config=cfg, reference=np.asfortranarray(q), seed=1)
    np.testing.assert_array_equal(a.x, b.x)
    op = nop.Operator(case=2)
    ds = nop.rollouts(n=3, seed=5, progress=False)
    h = ds.input_history[0]
    np.testing.assert_array_equal(op(ds.measurement[0], np.asfortranarray(h)), op(ds.measurement[0], h))


# --- huge finite inputs and bad models -------------------------------------------


@pytest.mark.parametrize("big", ["v", "tau"])
def test_huge_finite_inputs_are_input_errors_not_nan(big):
    q, v, tau = np.zeros(6), np.zeros(6), np.zeros(6)
    if big == "v":
        v[2] = 1e155
    else:
        tau[:] = 1e308
    with pytest.raises(nop.InputError, match="finite"):
        ROBOT.aba(q, v, tau)
    with pytest.raises(nop.InputError):
        ROBOT.rnea(q, v, tau)


def _urdf(
    joint_extra: str = "",
    inertia: str = 'ixx="0.1" iyy="0.1" izz="0.1" ixy="0" ixz="0" iyz="0"',
    origin: str = "0 0 0.1",
    limit: str = '<limit lower="-1" upper="1" effort="10" velocity="1"/>',
) -> str:
    return f"""<robot name="r">
      <link name="base"/>
      <link name="l1"><inertial><mass value="1"/><inertia {inertia}/></inertial></link>
      <joint name="j1" type="revolute"><parent link="base"/><child link="l1"/><origin xyz="{origin}"/>
        <axis xyz="0 0 1"/>{limit}{joint_extra}</joint>
    </robot>"""


def test_the_probe_urdf_loads():
    assert nop.Robot.from_urdf_string(_urdf()).nv == 1


@pytest.mark.parametrize(
    "kwargs, match",
    [
        ({"origin": "0 0 1e300"}, "origin"),
        ({"inertia": 'ixx="1" iyy="0.1" izz="0.1" ixy="5" ixz="0" iyz="0"'}, "positive definite"),
        ({"inertia": 'ixx="-1" iyy="0.1" izz="0.1" ixy="0" ixz="0" iyz="0"'}, "positive definite"),
        ({"limit": ""}, "limit"),
        ({"joint_extra": '<mimic joint="j0" multiplier="1"/>'}, "mimic"),
    ],
)
def test_urdf_that_would_give_wrong_dynamics_is_refused(kwargs, match):
    with pytest.raises(nop.UrdfError, match=match):
        nop.Robot.from_urdf_string(_urdf(**kwargs))


@pytest.mark.parametrize("depth", [15_000, 200_000])
def test_deeply_nested_xml_is_refused_quickly(depth):
    code = f"""
        import nop, time
        text = "<robot name='x'>" + "<a>" * {depth} + "</a>" * {depth} + "</robot>"
        start = time.perf_counter()
        try:
            nop.Robot.from_urdf_string(text)
        except nop.UrdfError as e:
            print("UrdfError", e, time.perf_counter() - start)
    """
    r = _in_subprocess(code, timeout=60)
    assert r.returncode == 0, r.stderr[-2000:]
    assert "UrdfError" in r.stdout and "nest" in r.stdout, r.stdout


def test_a_huge_urdf_string_is_refused():
    with pytest.raises(nop.UrdfError, match="MB"):
        nop.Robot.from_urdf_string("<robot name='x'>" + " " * (65 << 20) + "</robot>")


# --- references ---------------------------------------------------------------------


def test_short_or_one_dimensional_references_are_shape_errors():
    cfg = nop.Config(duration=1.0)
    with pytest.raises(nop.ShapeError, match="rows"):
        nop.simulate(config=cfg, reference=np.zeros((500, 6)))
    with pytest.raises(nop.ShapeError):
        nop.simulate(config=cfg, reference=np.zeros(6))
    with pytest.raises(nop.ShapeError):
        nop.simulate(config=cfg, reference=())


# --- sizes ----------------------------------------------------------------------------


@pytest.mark.parametrize(
    "call, field",
    [
        ("nop.simulate(duration=0.5, delay=1e6)", "delay"),
        ("nop.simulate(config=nop.Config(picard_substeps=2**40), predictor='picard', duration=0.5)", "picard_substeps"),
        ("nop.simulate(duration=1e12)", "duration"),
        ("nop.rollouts(n=10**12, progress=False)", "n_pairs"),
        ("nop.rollouts(n=10, horizon=1e9, progress=False)", "horizon"),
        ("nop.Config(dt=1e-300).validate()", "dt"),
        ("nop.simulate(predictor='case2', threads=10**6, duration=0.5)", "threads"),
        ("nop.simulate(predictor='case2', threads=2**40, duration=0.5)", "threads"),
        ("nop.rollouts(n=10, threads=10**6, progress=False)", "threads"),
        ("nop.simulate(duration=0.5, seed=-1)", "seed"),
    ],
)
def test_sizes_derived_from_input_are_checked_before_allocating(call, field):
    code = f"""
        import nop
        try:
            {call}
            print("no error")
        except nop.ConfigError as e:
            print("ConfigError", e.field)
    """
    r = _in_subprocess(code, timeout=60)
    assert r.returncode == 0, r.stderr[-2000:]
    assert r.stdout.split() == ["ConfigError", field], r.stdout + r.stderr[-1000:]


def test_nan_in_a_config_field_names_the_field():
    with pytest.raises(nop.ConfigError) as e:
        nop.simulate(config=nop.Config(kp=float("nan")), duration=0.5)
    assert e.value.field == "kp"


# --- robots without joints, threads, Ctrl-C --------------------------------------------


def test_a_robot_without_movable_joints_is_refused_or_works():
    fixed = (
        '<robot name="f"><link name="a"/><link name="b"/><joint name="j" type="fixed"><parent link="a"/><child link="b"/></joint></robot>'
    )
    try:
        r = nop.Robot.from_urdf_string(fixed)
    except nop.UrdfError as e:
        assert "movable" in str(e)
        return
    assert r.gravity(np.zeros(0)).shape == (0,)


def test_the_operator_works_from_another_thread():
    op = nop.Operator(case=2)
    m, h = np.zeros(12), np.zeros((200, 6))
    expected = op(m, h)
    out = {}

    def work():
        try:
            out["value"] = op(m, h)
        except BaseException as e:  # noqa: BLE001 - the test reports it
            out["error"] = e

    t = threading.Thread(target=work)
    t.start()
    t.join()
    assert "error" not in out, repr(out.get("error"))
    np.testing.assert_array_equal(out["value"], expected)


def test_operator_outputs_are_finite_or_an_error():
    op = nop.Operator(case=2)
    with pytest.raises(nop.InputError):
        op(np.full(12, 1e38), np.full((200, 6), 1e38))


def test_ctrl_c_stops_simulate_quickly():
    from interrupts import seconds_to_stop_after_ctrl_c

    assert seconds_to_stop_after_ctrl_c(lambda: nop.simulate(duration=300.0, predictor="picard"), after=0.4) < 0.2


def test_ctrl_c_in_the_first_simulate_of_a_process_is_a_keyboard_interrupt():
    code = """
        import os, signal, threading, time, nop
        # A shell's background job starts with SIGINT ignored, and Python then
        # installs no handler: install Python's own, as an interactive session has.
        signal.signal(signal.SIGINT, signal.default_int_handler)
        threading.Timer(0.3, lambda: os.kill(os.getpid(), signal.SIGINT)).start()
        try:
            nop.simulate(duration=300.0, predictor="case2")
        except KeyboardInterrupt:
            print("KeyboardInterrupt", flush=True)
    """
    r = _in_subprocess(code)
    assert "PanicException" not in r.stderr and r.stdout.strip() == "KeyboardInterrupt", f"rc {r.returncode}: {r.stdout}{r.stderr[-2000:]}"


# --- files, datasets, cards -------------------------------------------------------------


def test_saving_into_a_read_only_folder_is_a_nop_io_error(tmp_path):
    if os.geteuid() == 0:
        target = Path("/proc/nop-cannot-write/d.npz")
    else:
        ro = tmp_path / "ro"
        ro.mkdir()
        ro.chmod(0o500)
        target = ro / "d.npz"
    ds = nop.rollouts(n=3, progress=False)
    with pytest.raises(nop.NopIOError):
        ds.save(target)
    with pytest.raises(nop.NopIOError):
        nop.Config().save(target.with_suffix(".toml"))


def test_the_cli_prints_one_line_on_a_write_error():
    r = subprocess.run(
        [sys.executable, "-m", "nop.cli", "rollouts", "--n", "3", "--out", "/proc/nop-cannot-write/d.npz", "--no-progress"],
        capture_output=True,
        text=True,
        timeout=120,
    )
    assert r.returncode != 0 and "Traceback" not in r.stderr and r.stderr.startswith("nop: error"), r.stderr


def test_bad_dataset_files_are_nop_errors(tmp_path):
    np.save(tmp_path / "x.npy", np.zeros(3))
    with pytest.raises(nop.NopIOError):
        nop.Dataset.load(tmp_path / "x.npy")
    ds = nop.rollouts(n=5, progress=False)
    path = ds.save(tmp_path / "d.npz")
    with np.load(path) as f:
        arrays = {k: f[k] for k in f.files}
    no_meta = {k: v for k, v in arrays.items() if k != "__nop_metadata__"}
    np.savez(tmp_path / "no_meta.npz", **no_meta)
    with pytest.raises(nop.NopIOError, match="metadata"):
        nop.Dataset.load(tmp_path / "no_meta.npz")
    for name, bad in (
        ("measurement", arrays["measurement"][:, :5]),
        ("input_history", arrays["input_history"].astype(np.complex128)),
        ("horizon", arrays["horizon"][:, :, :3]),
        ("prediction", arrays["prediction"].astype(object)),
    ):
        np.savez(tmp_path / "bad.npz", **{**arrays, name: bad})
        with pytest.raises(nop.NopIOError, match=name):
            nop.Dataset.load(tmp_path / "bad.npz")


def test_binary_config_files_and_bad_validate_arguments_are_nop_errors(tmp_path):
    (tmp_path / "c.toml").write_bytes(b"\xff\xfe\x00binary")
    with pytest.raises(nop.ConfigError):
        nop.Config.load(tmp_path / "c.toml")
    ds = nop.rollouts(n=5, progress=False)
    with pytest.raises(nop.ConfigError):
        ds.validate(-1)


def test_cards_without_fields_or_contradicting_the_graph_are_model_errors(tmp_path):
    import shutil

    from nop.operators.export import bundled_model

    src = bundled_model(2)
    onnx = tmp_path / "m.onnx"
    shutil.copy(src, onnx)
    card = json.loads(src.with_suffix(".json").read_text())
    for change in ({"case": None}, {"nv": 7}, {"delay": 0.1, "delay_steps": 100}):
        bad = dict(card)
        for k, v in change.items():
            if v is None:
                bad.pop(k)
            else:
                bad[k] = v
        if "nv" in change:
            bad["robot"] = {**card["robot"], "nv": 7}
        write_card(onnx.with_suffix(".json"), bad)
        with pytest.raises(nop.NopError):
            nop.Operator(onnx)
        with pytest.raises(nop.NopError):
            nop.Operator(str(onnx)) if hasattr(nop, "Operator") else nop.Operator(onnx)


def test_sigterm_during_save_leaves_no_temporary_file(tmp_path):
    code = f"""
        import os, signal, threading, nop
        ds = nop.rollouts(n=20000, progress=False)
        threading.Timer(0.05, lambda: os.kill(os.getpid(), signal.SIGTERM)).start()
        for i in range(200):
            ds.save({str(tmp_path)!r} + "/d.npz")
    """
    r = _in_subprocess(code, timeout=120)
    assert r.returncode != 0
    leftovers = [p.name for p in tmp_path.iterdir() if p.name.startswith(".")]
    assert leftovers == [], leftovers


def test_a_worker_panic_is_a_nop_error_not_keyboard_interrupt():
    # A rollout that panics inside a worker: an internal error surfaces as NopError.
    from nop import _core

    if not hasattr(_core, "_panic_in_worker"):
        pytest.skip("the bindings expose no panic probe")
    with pytest.raises(nop.NopError, match="panic"):
        _core._panic_in_worker()


def test_ctrl_c_on_the_cli_is_one_line_and_exit_130(tmp_path) -> None:
    """SIGINT during `nop rollouts`: no traceback, one line, rc 130, no partial file."""
    import signal
    import subprocess
    import sys
    import time

    out = tmp_path / "big.npz"
    proc = subprocess.Popen(
        # 200 000 pairs: minutes of work (the signal comes after 4 s), and a dataset of about 2 GB
        # rather than 20, so that the run never waits on memory beside the suite's other worker.
        [sys.executable, "-m", "nop.cli", "rollouts", "--n", "200000", "--out", str(out)],
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
        # A suite started in the background of a shell without job control inherits SIGINT
        # ignored, and a process that starts with SIGINT ignored keeps ignoring it (POSIX):
        # give the child the default disposition, as a terminal's foreground job has.
        preexec_fn=lambda: signal.signal(signal.SIGINT, signal.SIG_DFL),
    )
    time.sleep(4.0)
    proc.send_signal(signal.SIGINT)
    stdout, stderr = proc.communicate(timeout=60)
    assert proc.returncode == 130, (proc.returncode, stderr[-2000:])
    assert "Traceback" not in stderr, stderr[-2000:]
    # The last line (the progress bar redraws its own line with carriage returns).
    assert stderr.endswith("nop: interrupted\n") and stderr.count("nop: interrupted") == 1, stderr[-500:]
    assert not out.exists()


def test_second_round_arguments_are_typed_errors() -> None:
    """Issue 30, findings 2, 5 and 6: a NopError naming the argument, never a raw exception."""
    import pytest as _pytest

    robot = nop.Robot.xarm6()
    for bad in (None, 3):
        with _pytest.raises(nop.ConfigError) as e:
            nop.simulate(predictor=bad, duration=0.1)
        assert e.value.field == "predictor"
    with _pytest.raises(nop.ConfigError) as e:
        nop.Compensator(predictor=3)  # None is its default, "numerical"
    assert e.value.field == "predictor"
    for com in ([0, 0], [[0, 0, 0]], "abc"):
        with _pytest.raises(nop.ShapeError) as e:
            robot.with_payload(1.0, com=com)
        assert e.value.what == "com"
    with _pytest.raises(nop.ShapeError):
        robot.with_payload(1.0, com=[0, 0, 0], inertia=[1, 2])
    # Mappings by name are accepted; unknown names and non-numbers are refused naming the argument.
    assert robot.with_scaled_inertias({"link1": 2.0}).modifications[-1] == '{"scaled_inertias": [2.0, 1.0, 1.0, 1.0, 1.0, 1.0]}'
    assert '"damping": [3.0, 1.0' in robot.with_joint_friction(damping={"joint1": 3.0}).modifications[-1]
    for call in (
        lambda: robot.with_scaled_inertias({"link9": 2.0}),
        lambda: robot.with_scaled_inertias("2"),
        lambda: robot.with_joint_friction(damping={"joint1": "x"}),
    ):
        with _pytest.raises(nop.ConfigError):
            call()
    # stable_substeps refuses an invalid step (it returned 1 or 1000).
    stiff = robot.with_joint_friction(damping=1.0)
    for dt in (0.0, -0.001, float("nan"), float("inf"), 10.0):
        with _pytest.raises(nop.ConfigError) as e:
            stiff.stable_substeps(dt)
        assert e.value.field == "dt"
    # A key beside kind = "constant" is refused as for the other kinds (it was dropped silently).
    with _pytest.raises(nop.ConfigError) as e:
        nop.Config(delay_variation={"kind": "constant", "amplitude": 5})
    assert e.value.field == "delay_variation"
    assert nop.Config(delay_variation={"kind": "constant"}).delay_variation == {"kind": "constant"}


def test_to_torch_and_an_empty_manifest_are_typed_errors(tmp_path) -> None:
    """Issue 30, finding 5: to_torch's dtype and seed, a manifest with no shards."""
    import json

    import numpy as np
    import pytest as _pytest

    torch = _pytest.importorskip("torch")
    small = nop.rollouts(n=100)
    sharded = nop.rollouts(n=200, out=tmp_path / "s", shard_rollouts=1)
    assert small.to_torch(2, dtype=np.float64).tensors[0].dtype == torch.float64
    assert small.to_torch(2, dtype="float16").tensors[0].dtype == torch.float16
    for bad in ("cuda", torch.int32, "x", 3):
        with _pytest.raises(nop.ConfigError) as e:
            small.to_torch(2, dtype=bad)
        assert e.value.field == "dtype"
    for seed in (1.5, -1, "0"):
        with _pytest.raises(nop.ConfigError) as e:
            sharded.to_torch(2, seed=seed)
        assert e.value.field == "seed"
    manifest = tmp_path / "s" / "manifest.json"
    data = json.loads(manifest.read_text())
    data["shards"], data["n"] = [], 0
    manifest.write_text(json.dumps(data))
    with _pytest.raises(nop.NopIOError, match="no shards"):
        nop.ShardedDataset(tmp_path / "s")


def test_two_writers_into_one_sharded_folder(tmp_path) -> None:
    """Issue 30, finding 4: the second writer fails at once naming the folder and the first."""
    import subprocess
    import sys
    import time

    import pytest as _pytest

    folder = tmp_path / "shared"
    script = f"import nop; nop.rollouts(n=400000, seed=1, out={str(folder)!r}, shard_rollouts=1, progress=False)"
    first = subprocess.Popen([sys.executable, "-c", script], stderr=subprocess.PIPE, text=True)
    try:
        deadline = time.time() + 60
        while not (folder / ".nop-writer.lock").exists():
            assert time.time() < deadline and first.poll() is None, "the first writer never took the lock"
            time.sleep(0.05)
        with _pytest.raises(nop.NopIOError) as e:
            nop.rollouts(n=4000, seed=2, out=folder, shard_rollouts=1)
        assert str(folder) in str(e.value) and f"pid {first.pid}" in str(e.value)
    finally:
        first.kill()
        first.wait()
    # The killed run's shards are refused without resume=True (issue 28); discarded here, its lock kept.
    for p in folder.iterdir():
        if p.name != ".nop-writer.lock":
            p.unlink()
    # The killed writer's lock is stale: the next run takes it over and completes.
    ds = nop.rollouts(n=200, seed=2, out=folder, shard_rollouts=1)
    assert ds.verify() == len(ds.shards)  # every shard's sha256 (a NopIOError on a mismatch)
    assert len(ds) == 200
    assert not (folder / ".nop-writer.lock").exists()


def test_commands_that_write_create_missing_parent_folders(tmp_path) -> None:
    """Issue 30, finding 7: every writing command creates missing parents, as `mkdir -p` does
    (and says so in --help)."""
    from nop import cli

    out = tmp_path / "a" / "b" / "pairs.npz"
    assert cli.main(["rollouts", "--n", "60", "--out", str(out)]) == 0 and out.is_file()
    folder = tmp_path / "c" / "d"
    assert cli.main(["bench", "--compensator", "--quick", "--out", str(folder)]) == 0
    assert (folder / "compensator.json").is_file()


def test_a_manifest_without_metadata_and_a_shard_out_of_range(tmp_path) -> None:
    """Issue 30, finding 5: metadata {} and shard(99) are NopErrors (were KeyError, IndexError)."""
    import json

    import pytest as _pytest

    nop.rollouts(n=200, out=tmp_path / "s", shard_rollouts=1)
    ds = nop.Dataset.open(tmp_path / "s")
    for bad in (99, -1, 1.5):
        with _pytest.raises(nop.ConfigError) as e:
            ds.shard(bad)
        assert e.value.field == "i"
    manifest = tmp_path / "s" / "manifest.json"
    data = json.loads(manifest.read_text())
    data["metadata"] = {}
    manifest.write_text(json.dumps(data))
    with _pytest.raises(nop.NopIOError, match="config"):
        nop.Dataset.open(tmp_path / "s")


# --- time in the Compensator (issue 40) -----------------------------------------


def _compensator(**kwargs: object) -> nop.Compensator:
    return nop.Compensator(robot=ROBOT, config=nop.Config(duration=1.0), predictor="numerical", **kwargs)


def test_a_measurement_stamped_in_the_future_is_refused_and_does_not_wedge_the_loop() -> None:
    comp = _compensator()
    x = np.zeros(12)
    comp.measure(0.0, x)
    comp.command(0.0)
    before = {k: comp.stats[k] for k in ("measurements", "held_ticks", "commands")}
    with pytest.raises(nop.InputError, match=r"current tick 1 .*got t = 5 s"):
        comp.measure(5.0, x)
    assert {k: comp.stats[k] for k in before} == before
    comp.command(0.001)  # not "tick 1 is already commanded"
    # Early within max_measurement_age: kept for its tick, the command clock does not move.
    assert comp.measure(0.004, x)
    assert comp.next_time == pytest.approx(0.002) and comp.stats["early_measurements"] == 1
    comp.command(0.002)
    comp.command(0.004)
    assert comp.stats["measurements"] == 2 and comp.stats["held_ticks"] == 1


def test_the_work_does_not_grow_with_t() -> None:
    import time

    x = np.zeros(12)
    start = time.perf_counter()
    comp = _compensator()
    assert comp.measure(1e5, x)  # a loop that starts at a large t
    assert comp.stats["held_ticks"] == 0
    assert np.all(np.isfinite(comp.command(1e5)))
    # A gap of 4·10⁹ ticks after a command, with a told delay and with an estimated one (per
    # input, whose rings take the gap at once): the line is filled once, Ẑ dropped.
    for kwargs in ({}, {"delay_range": (0.05, 0.5), "per_input": True}):
        comp = _compensator(**kwargs)
        comp.measure(0.0, x)
        comp.command(0.0)
        with pytest.raises(nop.InputError, match="a measurement at t = 4000000 s first"):
            comp.command(4e6)
        assert comp.stats["held_ticks"] == 4_000_000_000 - 1
        assert comp.measure(4e6, x)
        assert np.all(np.isfinite(comp.command(4e6)))
    assert nop.Compensator.MAX_FLOWED_GAP_STEPS == 10_000
    assert time.perf_counter() - start < 5.0


def test_a_reference_table_that_does_not_cover_t_plus_d_is_refused() -> None:
    config = nop.Config(duration=0.05, delay=0.05)
    rows = 100  # what nop.simulate needs: duration + delay
    q, v, a = np.zeros((rows, 6)), np.zeros((rows, 6)), np.zeros((rows, 6))
    nop.simulate(ROBOT, config, "numerical", reference=(q, v, a))
    with pytest.raises(nop.ShapeError, match="reference q"):
        nop.simulate(ROBOT, config, "numerical", reference=(q[:-1], v[:-1], a[:-1]))
    comp = nop.Compensator(robot=ROBOT, config=config, predictor="numerical", reference=(q, v, a))
    comp.measure(0.0, np.zeros(12))
    for k in range(50):
        comp.command(k * 0.001)
    with pytest.raises(nop.InputError, match=r"t = 0\.1 s, past its last row 99 \(t = 0\.099 s\)"):
        comp.command(0.05)
    assert comp.next_time == pytest.approx(0.05)


# --- the vector env (issue 40) --------------------------------------------------


def _tasks() -> int:
    return len(os.listdir("/proc/self/task"))


def test_a_vector_env_too_big_for_memory_is_refused_before_allocation() -> None:
    from nop.adapters.gym import DelayedArmVecEnv

    with pytest.raises(nop.ConfigError, match=r"num_envs.*KiB.*MAX_ENV_BYTES"):
        DelayedArmVecEnv(10**7)
    assert nop._core.VecArmEnv.MAX_ENV_BYTES == 64 << 30


def test_closed_vector_envs_release_their_threads() -> None:
    from nop.adapters.gym import DelayedArmVecEnv

    before = _tasks()
    envs = [DelayedArmVecEnv(4, threads=4, duration=0.1) for _ in range(5)]
    assert _tasks() >= before + 15
    for env in envs:
        env.close()
    assert _tasks() == before
    assert envs[0].core.threads == 1
    import gymnasium

    with pytest.raises(gymnasium.error.ClosedEnvironmentError):
        envs[0].step(np.zeros((4, 6)))


def test_the_vector_env_keeps_the_guides_promises() -> None:
    import copy
    import pickle

    import gymnasium

    from nop.adapters.gym import DelayedArmEnv, DelayedArmVecEnv

    env = DelayedArmVecEnv(2, duration=0.1)
    with pytest.raises(gymnasium.error.ResetNeeded):
        env.step(np.zeros((2, 6)))
    env.reset(seed=0)
    for bad in (np.zeros((2, 6), dtype=complex), np.zeros((2, 6), dtype=object), np.zeros((2, 6), dtype=bool)):
        with pytest.raises(nop.InputError, match="actions"):
            env.step(bad)
    env.step(np.zeros((2, 6), dtype=np.float32))
    with pytest.raises(nop.ConfigError, match="bogus"):
        env.reset(options={"bogus": 1})
    env.reset(options={})
    assert env.render() is None
    for make in (DelayedArmVecEnv, DelayedArmEnv):
        with pytest.raises(nop.ConfigError, match="render_mode"):
            make(render_mode="human")
    single = DelayedArmEnv(duration=0.1)
    with pytest.raises(nop.ConfigError, match="bogus"):
        single.reset(options={"bogus": 1})
    for target in (env, single):
        for copier in (pickle.dumps, copy.deepcopy, copy.copy):
            with pytest.raises(TypeError, match="cannot be pickled or copied.*reset\\(seed="):
                copier(target)
    env.close()


# --- identification on the wrong robot (issue 40) ---------------------------------


@pytest.fixture(scope="module")
def xarm6_log(tmp_path_factory) -> Path:
    from nop import identify as ni

    plant = ROBOT.with_payload(1.0)
    run = nop.simulate(robot=plant, model_robot=ROBOT, config=nop.Config(duration=2.0), seed=0)
    return ni.save_log(run, tmp_path_factory.mktemp("log") / "xarm6.npz", robot=plant)


def test_a_log_fitted_with_another_robots_model_is_refused(xarm6_log, capsys) -> None:
    from nop import cli
    from nop import identify as ni
    from nop.studies.example_robots import UR5, example_robot

    ur5 = nop.Robot.from_urdf(example_robot(UR5))
    with pytest.raises(nop.ConfigError) as e:
        ni.identify_file(xarm6_log, ur5)
    message = str(e.value)
    assert e.value.field == "robot" and "xarm6" in message and "ur5" in message and "shoulder_pan_joint" in message, message
    assert "--other-robot" in message
    # The same robot with a payload (another dynamics hash) is what identification is for.
    assert ni.identify_file(xarm6_log, ROBOT)["updates"] > 0
    # The override, explicit: fitted anyway.
    assert "estimate" in ni.identify_file(xarm6_log, ur5, other_robot=True)
    assert cli.main(["identify", str(xarm6_log), "--urdf", str(example_robot(UR5))]) == 2
    err = capsys.readouterr().err
    assert len(err.splitlines()) == 1 and "ur5" in err and "xarm6" in err, err
    assert cli.main(["identify", str(xarm6_log), "--urdf", str(example_robot(UR5)), "--other-robot"]) == 0
    capsys.readouterr()


def test_a_huge_prior_is_reported_by_its_own_name(xarm6_log) -> None:
    from nop import identify as ni

    with pytest.raises(nop.ConfigError) as e:
        ni.identify_file(xarm6_log, ROBOT, adapt={"prior_payload_mass_std": 1e200})
    assert e.value.field == "prior_payload_mass_std", str(e.value)


# --- an unreachable Ray cluster (issue 40) ----------------------------------------


def test_an_unreachable_ray_address_fails_fast_with_one_line(tmp_path) -> None:
    from nop.dataset.distributed import RAY_CONNECT_TIMEOUT, check_reachable

    assert RAY_CONNECT_TIMEOUT == 30.0
    with pytest.raises(nop.ConfigError, match=r"ray_address = '127\.0\.0\.1:1': .*within 1 s"):
        check_reachable("127.0.0.1:1", timeout=1.0)
    with pytest.raises(nop.ConfigError, match="ray_address"):
        check_reachable("no-port-here")
    check_reachable("auto")  # Ray's to resolve
    # A port that accepts TCP but is not Ray's: silent, or another protocol.
    import socket
    import time

    for reply in (b"", b"HTTP/1.1 400 Bad Request\r\n\r\n"):
        server = socket.create_server(("127.0.0.1", 0))
        port = server.getsockname()[1]

        def serve(server: socket.socket = server, reply: bytes = reply) -> None:
            conn, _ = server.accept()
            conn.recv(64)
            if reply:
                conn.sendall(reply)
            time.sleep(2.0)
            conn.close()

        threading.Thread(target=serve, daemon=True).start()
        start = time.monotonic()
        with pytest.raises(nop.ConfigError, match=rf"127\.0\.0\.1:{port} accepted a connection but did not answer as Ray"):
            check_reachable(f"127.0.0.1:{port}", timeout=1.0)
        assert time.monotonic() - start < 1.9
        server.close()
    pytest.importorskip("ray")
    r = subprocess.run(
        [sys.executable, "-m", "nop.cli", "rollouts", "--n", "4", "--out", str(tmp_path / "d"), "--ray", "127.0.0.1:1"],
        capture_output=True,
        text=True,
        timeout=60,
    )
    assert r.returncode == 2, r.stderr
    lines = r.stderr.strip().splitlines()
    assert len(lines) == 1 and "127.0.0.1:1" in lines[0] and "Traceback" not in r.stderr, r.stderr


def test_wrong_types_negative_counts_and_meaningless_arguments_are_typed_errors_naming_them() -> None:
    """Issue 40, finding "raw exceptions name nothing": every public call's argument of the wrong
    type, a negative or too large count, or an argument the choice makes meaningless is a nop
    error naming it, never a bare TypeError, OverflowError or AttributeError."""
    import pytest as _pytest

    from nop.adapters.gym import DelayedArmEnv, DelayedArmVecEnv
    from nop.adapters.mujoco_plant import MujocoPlant
    from nop.adapters.ros import JointStateAdapter

    robot, short = nop.Robot.xarm6(), nop.Config(duration=0.1)

    def comp() -> nop.Compensator:
        return nop.Compensator(robot=robot, config=short)

    configs = {
        "threads": [
            lambda: nop.Compensator(threads=-1),
            lambda: nop.Compensator(threads="2"),
            lambda: nop.Compensator(threads=300),
            lambda: nop.simulate(config=short, threads=-1),
            lambda: nop.simulate(config=short, threads=10_000),
            lambda: nop.rollouts(n=2, threads=-2),
            lambda: DelayedArmVecEnv(4, threads=-1),
        ],
        "num_envs": [lambda: DelayedArmVecEnv(-1), lambda: DelayedArmVecEnv("4"), lambda: DelayedArmVecEnv(True)],
        "robot": [lambda: nop.Compensator(robot="xarm6"), lambda: nop.simulate(robot="xarm6", config=short), lambda: MujocoPlant(robot=3)],
        "config": [lambda: nop.Compensator(config="x"), lambda: DelayedArmEnv(config="x")],
        "sampling": [lambda: nop.simulate(sampling="paper", config=short)],
        "model": [
            lambda: nop.Compensator(predictor="numerical", model="models/xarm6_case2.onnx"),
            lambda: nop.simulate(config=short, model="models/xarm6_case2.onnx"),
        ],
        "path": [lambda: nop.Robot.from_urdf(None), lambda: nop.Robot.from_urdf(123), lambda: nop.Dataset.load(None)],
        "locked_joints": [lambda: nop.Robot.from_urdf(nop.Robot.xarm6().source, locked_joints=[1])],
        "urdf": [lambda: MujocoPlant(123)],
        "compensator": [lambda: JointStateAdapter("comp")],
        "dt": [lambda: robot.rk4_step(np.zeros(12), np.zeros(6), "x"), lambda: robot.stable_substeps(None)],
        "h": [lambda: nop.Sampling.uniform("x")],
    }
    for field, calls in configs.items():
        for call in calls:
            with _pytest.raises(nop.ConfigError) as e:
                call()
            assert e.value.field == field, (field, str(e.value))
    for call in (
        lambda c: c.measure("0", np.zeros(12)),
        lambda c: c.command(None),
        lambda c: c.predict(True),
        lambda c: c.record([0.1], np.zeros(6)),
    ):
        with _pytest.raises(nop.InputError, match="^input error: t: a time in seconds"):
            call(comp())
    # A finite setpoint whose torque overflows is refused, and the command before it stands.
    c = comp()
    c.measure(0.0, np.zeros(12))
    first = c.command_to(0.0, np.zeros(18)).copy()
    with _pytest.raises(nop.InputError) as e:
        c.command_to(0.001, np.full(18, 1e308))
    assert "desired" in str(e.value) and "finite" in str(e.value)
    # The refused call sent nothing: tick 1 can still be commanded.
    assert np.isfinite(first).all() and np.isfinite(c.command_to(0.001, np.zeros(18))).all()
