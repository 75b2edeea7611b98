"""nop.rollouts and nop.Dataset: shapes, exact labels, reproducibility, storage, interruption."""

from __future__ import annotations

import subprocess
import sys

import numpy as np
import pytest

import nop

SMALL = dict(n=120, duration=1.0, progress=False)


@pytest.fixture(scope="module")
def ds() -> nop.Dataset:
    return nop.rollouts(seed=3, **SMALL)


def test_shapes_dtypes_and_metadata(ds):
    n = 120
    assert ds.measurement.shape == (n, 12) and ds.measurement.dtype == np.float64
    assert ds.input_history.shape == (n, 200, 6)
    assert ds.prediction.shape == (n, 12)
    assert ds.horizon.shape == (n, 51, 12)
    assert ds.reference.shape == (n, 51, 18)
    assert ds.time.shape == ds.rollout.shape == (n,)
    assert list(np.unique(ds.rollout)) == [0, 1, 2]  # 50 pairs per 1 s rollout
    np.testing.assert_allclose(ds.time[:50], np.arange(50) * 0.02)
    m = ds.metadata
    assert m["seed"] == 3 and m["config"]["noise_std_q"] == 0.01 and m["options"]["stride"] == 20
    assert m["nop_version"] == nop.__version__ and m["robot"]["name"] == "xarm6"
    f32 = nop.rollouts(seed=3, float32=True, **SMALL)
    assert f32.horizon.dtype == np.float32
    np.testing.assert_allclose(f32.horizon, ds.horizon.astype(np.float32), rtol=0, atol=0)


def _rk4(robot, x, tau, dt):
    n = robot.nv

    def f(x):
        return np.concatenate([x[n:], robot.aba(x[:n], x[n:], tau)])

    k1 = f(x)
    k2 = f(x + 0.5 * dt * k1)
    k3 = f(x + 0.5 * dt * k2)
    k4 = f(x + dt * k3)
    return x + dt / 6 * (k1 + 2 * k2 + 2 * k3 + k4)


def test_labels_recomputed_independently_in_python(ds):
    """An independent predictor and flow written here with robot.aba / robot.rnea."""
    robot = nop.Robot.xarm6()
    cfg = ds.config
    n = robot.nv
    for j in (0, 57, 119):
        x = ds.measurement[j].copy()
        for u in ds.input_history[j]:
            x = _rk4(robot, x, u, cfg.dt)
        np.testing.assert_allclose(ds.prediction[j], x, rtol=0, atol=1e-10)
        z = ds.prediction[j].copy()
        for s in range(50):
            np.testing.assert_allclose(ds.horizon[j, s], z, rtol=0, atol=1e-10)
            qd, vd, ad = np.split(ds.reference[j, s], 3)
            acc = ad + cfg.kd * (vd - z[n:]) + cfg.kp * (qd - z[:n])
            tau = np.clip(robot.rnea(z[:n], z[n:], acc), -cfg.torque_limit, cfg.torque_limit)
            z = _rk4(robot, z, tau, cfg.dt)
        np.testing.assert_allclose(ds.horizon[j, 50], z, rtol=0, atol=1e-10)
        # The reference is the sinusoid at T + D + s·dt.
        t = ds.time[j] + cfg.delay + 0.001 * np.arange(51)
        q_ref = 0.2 * np.sin(0.6 * t[:, None] + np.linspace(0, np.pi / 2, 6))
        np.testing.assert_allclose(ds.reference[j, :, :6], q_ref, atol=1e-12)


def test_validate_recomputes_exactly(ds):
    report = ds.validate(k=10)
    assert report["checked"] == 10
    assert report["max_prediction_diff"] == 0.0 and report["max_horizon_diff"] == 0.0


def test_noise_free_prediction_is_the_plant_state_one_delay_later():
    ds = nop.rollouts(seed=8, noise_std=0.0, **SMALL)
    r = nop.simulate(config=ds.config.replace(duration=1.2), sampling=nop.Sampling.uniform(0.05), seed=8)
    k = np.round(ds.time[:50] / 0.001).astype(int)
    np.testing.assert_allclose(ds.prediction[:50], r.x[k + 200], rtol=0, atol=1e-9)


def test_threads_do_not_change_the_data_and_seeds_do():
    a = nop.rollouts(seed=5, threads=1, **SMALL)
    b = nop.rollouts(seed=5, threads=2, **SMALL)
    for name in ("measurement", "input_history", "prediction", "horizon", "reference"):
        np.testing.assert_array_equal(getattr(a, name), getattr(b, name))
    c = nop.rollouts(seed=6, threads=2, **SMALL)
    assert not np.array_equal(a.measurement, c.measurement)


def test_options_change_the_distribution():
    wide = nop.rollouts(
        seed=1, amplitude_range=(0.1, 0.5), frequency_range=(0.3, 1.2), random_phases=True, initial_state_range=0.2, **SMALL
    )
    base = nop.rollouts(seed=1, **SMALL)
    assert np.abs(wide.measurement[0, :6]).max() > np.abs(base.measurement[0, :6]).max()
    amp = [np.ptp(wide.reference[wide.rollout == r, :, 0]) for r in range(3)]
    assert len(set(np.round(amp, 6))) == 3


def test_fresh_pairs_keep_the_distribution_and_span_many_references():
    cfg = nop.Config(duration=2.0)
    wide = {"stride": 20, "amplitude_range": [0.0, 0.5], "frequency_range": [0.2, 1.5], "random_phases": True}
    fresh = nop.dataset.fresh_pairs(cfg, wide, 200, seed=3, min_references=10)
    opts = fresh.metadata["options"]
    assert len(fresh.measurement) == 200 and opts["random_phases"] and opts["amplitude_range"] == [0.0, 0.5]
    # At the data's stride, 200 pairs of 2 s rollouts come from 2 references; raised: >= 10.
    assert nop.RolloutOptions(n_pairs=200, stride=20).rollout_count(cfg) < 10
    assert opts["stride"] % 20 == 0 and opts["stride"] > 20
    assert len(np.unique(fresh.rollout)) >= 10
    # One reference for every rollout (the paper's data): the stride, so the pairs, stay the data's.
    paper = nop.dataset.fresh_pairs(cfg, {"stride": 20}, 200, seed=3, min_references=10)
    assert paper.metadata["options"]["stride"] == 20
    assert len(np.unique(paper.rollout)) == nop.RolloutOptions(n_pairs=200, stride=20).rollout_count(cfg)


def test_save_load_round_trip_is_exact_and_atomic(ds, tmp_path):
    path = ds.save(tmp_path / "d.npz")
    back = nop.Dataset.load(path)
    for name in ("measurement", "input_history", "prediction", "horizon", "reference", "time", "rollout"):
        np.testing.assert_array_equal(getattr(back, name), getattr(ds, name))
    assert back.metadata == ds.metadata
    assert sorted(p.name for p in tmp_path.iterdir()) == ["d.npz"]


def test_truncated_and_foreign_files_are_clear_errors(ds, tmp_path):
    path = ds.save(tmp_path / "d.npz")
    data = path.read_bytes()
    (tmp_path / "cut.npz").write_bytes(data[: len(data) // 3])
    with pytest.raises(nop.NopIOError, match="truncated or not a nop dataset"):
        nop.Dataset.load(tmp_path / "cut.npz")
    np.savez(tmp_path / "foreign.npz", a=np.zeros(3))
    with pytest.raises(nop.NopIOError, match="not a nop dataset"):
        nop.Dataset.load(tmp_path / "foreign.npz")
    (tmp_path / "text.npz").write_text("hello")
    with pytest.raises(nop.NopIOError):
        nop.Dataset.load(tmp_path / "text.npz")
    with pytest.raises(nop.NopIOError, match="no such file"):
        nop.Dataset.load(tmp_path / "missing.npz")


def test_invalid_arguments_are_config_errors():
    for kwargs, field in [
        (dict(n=0), "n_pairs"),
        (dict(n=10, stride=0), "stride"),
        (dict(n=10, threads=0), "threads"),
        (dict(n=10, horizon=0.0505), "horizon"),
        (dict(n=10, amplitude_range=(0.5, 0.1)), "amplitude_range"),
        (dict(n=10, noise_std=-1.0), "noise_std_q"),
    ]:
        with pytest.raises(nop.ConfigError, match=field):
            nop.rollouts(progress=False, **kwargs)


def test_ctrl_c_stops_quickly_with_keyboard_interrupt():
    from interrupts import seconds_to_stop_after_ctrl_c

    stopped = seconds_to_stop_after_ctrl_c(lambda: nop.rollouts(n=20000, progress=False), after=0.5)
    assert stopped < 0.5, f"took {stopped:.3f} s to stop"


def test_cli_rollouts(tmp_path):
    out = tmp_path / "d.npz"
    r = subprocess.run(
        [sys.executable, "-m", "nop.cli", "rollouts", "--n", "100", "--out", str(out), "--no-progress"],
        capture_output=True,
        text=True,
        timeout=120,
    )
    assert r.returncode == 0, r.stderr
    assert "pairs/s" in r.stdout and len(nop.Dataset.load(out)) == 100


def test_torch_bridge(ds):
    torch = pytest.importorskip("torch")
    t2 = ds.to_torch(case=2)
    m, h, p = t2[0]
    assert m.shape == (12,) and h.shape == (200, 6) and p.dtype == torch.float32
    t1 = ds.to_torch(case=1)
    assert len(t1[0]) == 4 and t1[0][3].shape == (51, 12)
    with pytest.raises(nop.ConfigError):
        ds.to_torch(case=3)


# --- --out FOLDER holding another tool's manifest.json or run.json (issue 40) --------------------

FOREIGN = {
    "manifest.json": [
        b'{"name": "my-dataset", "version": 3, "files": ["a.csv"]}\n',  # another tool's manifest
        b'{"format": "nop-shards/0", "n": 5}',  # a format this nop did not write
        b'["shard-00000.npz"]',  # JSON, not an object
        b"\x89PNG\r\n\x1a\n not json at all",  # not JSON
    ],
    "run.json": [
        b'{"format": "mlflow-run/2", "id": "abc"}',
        b'{"run": 1}',
        b"",
    ],
}


@pytest.mark.parametrize(("name", "content"), [(n, c) for n, cs in FOREIGN.items() for c in cs])
@pytest.mark.parametrize("resume", [False, True])
def test_another_tools_manifest_or_run_record_is_never_replaced(capsys, tmp_path, name, content, resume) -> None:
    from nop import cli

    out = tmp_path / "data"
    out.mkdir()
    (out / name).write_bytes(content)
    before = sorted(p.name for p in out.iterdir())
    argv = ["rollouts", "--n", "60", "--out", str(out), "--no-progress", *(["--resume"] if resume else [])]
    assert cli.main(argv) == 2
    captured = capsys.readouterr()
    lines = captured.err.splitlines()
    assert len(lines) == 1 and "Traceback" not in captured.err, captured.err
    assert str(out / name) in lines[0] and "was not written by nop" in lines[0], lines[0]
    assert (out / name).read_bytes() == content  # byte for byte
    assert sorted(p.name for p in out.iterdir()) == before  # nothing added, nothing removed, no lock left
    with pytest.raises(nop.NopIOError, match="was not written by nop"):
        nop.rollouts(out=out, resume=resume, **SMALL)
    assert (out / name).read_bytes() == content


def test_another_tools_manifest_beside_shards_keeps_the_shards(tmp_path) -> None:
    out = tmp_path / "data"
    nop.rollouts(out=out, shard_rollouts=1, **SMALL)
    shards = {p.name: p.read_bytes() for p in out.iterdir() if p.name != "manifest.json"}
    assert len(shards) == 3
    other = b'{"tool": "dvc", "outs": []}'
    (out / "manifest.json").write_bytes(other)
    with pytest.raises(nop.NopIOError, match=r"manifest\.json.*was not written by nop"):
        nop.rollouts(out=out, shard_rollouts=1, **SMALL)
    assert (out / "manifest.json").read_bytes() == other
    assert {p.name: p.read_bytes() for p in out.iterdir() if p.name != "manifest.json"} == shards


def test_nops_own_finished_folder_is_still_replaced(tmp_path) -> None:
    out = tmp_path / "data"
    first = nop.rollouts(out=out, seed=1, **SMALL)
    again = nop.rollouts(out=out, seed=2, **SMALL)
    assert again.metadata["seed"] == 2 and first.shards[0]["sha256"] != again.shards[0]["sha256"]
    assert sorted(p.name for p in out.iterdir()) == ["manifest.json", "shard-00000.npz"]
