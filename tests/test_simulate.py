"""nop.simulate, nop.Config, nop.Sampling and nop.studies.plots from Python."""

from __future__ import annotations

import pickle

import numpy as np
import pytest

import nop


def test_config_is_the_rust_struct_with_a_property_per_field():
    c = nop.Config()
    fields = nop.Config.fields()
    assert [f["name"] for f in fields] == list(c.to_dict())
    for f in fields:
        assert getattr(c, f["name"]) == (tuple(f["default"]) if isinstance(getattr(c, f["name"]), tuple) else f["default"])
        assert f["unit"] and f["doc"]
    # The paper's experiment.
    assert (c.dt, c.delay, c.duration, c.kp, c.kd, c.delay_steps) == (0.001, 0.2, 20.0, 40.0, 14.0, 200)
    c.validate()
    with pytest.raises(AttributeError):
        c.dt = 0.002  # frozen: replace() makes a changed copy
    d = c.replace(delay=0.1, reference_phases=np.zeros(6))
    assert d.delay == 0.1 and d.reference_phases == [0.0] * 6 and c.delay == 0.2
    assert d != c and d == nop.Config.from_dict(d.to_dict()) == nop.Config.from_json(d.to_json())
    assert pickle.loads(pickle.dumps(d)) == d
    assert repr(d).startswith("Config(") and "delay=0.1" in repr(d)


def test_config_files_round_trip_through_the_core(tmp_path):
    c = nop.Config(delay=0.1, plant_substeps=2)
    for name in ("c.toml", "c.yaml"):
        assert nop.Config.load(c.save(tmp_path / name)) == c
    assert "delay = 0.1  # s:" in (tmp_path / "c.toml").read_text()
    (tmp_path / "bad.toml").write_text("delay = 0.1\ndealy = 0.2\n")
    with pytest.raises(nop.ConfigError) as e:
        nop.Config.load(tmp_path / "bad.toml")
    assert e.value.field == "dealy"
    for bad, field in (
        (dict(dt="fast"), "dt"),
        (dict(plant_substeps=1.5), "plant_substeps"),
        (dict(noise_std_q=float("nan")), "noise_std_q"),
        (dict(use_urdf_effort_limits=1), "use_urdf_effort_limits"),
    ):
        with pytest.raises(nop.ConfigError) as e:
            nop.Config(**bad)
        assert e.value.field == field


def test_result_arrays_and_metrics():
    r = nop.simulate(duration=1.0, seed=3)
    k, n = 1000, 6
    assert r.t.shape == (k,) and r.t[1] == pytest.approx(0.001)
    for name in ("x", "x_meas", "z", "x_des"):
        assert getattr(r, name).shape == (k, 2 * n), name
    assert r.u_cmd.shape == r.u_applied.shape == (k, n)
    assert r.sample_times[0] == 0.0 and np.all(np.diff(r.sample_times) >= 0.02 - 1e-12)
    assert np.all(np.diff(r.sample_times) <= 0.1 + 1e-12)
    assert r.predictor_seconds.shape == r.sample_times.shape and np.all(r.predictor_seconds > 0)
    assert r.position_prediction_error.shape == r.state_prediction_error.shape == (k - r.delay_steps,)
    # The applied input is the commanded one, N steps later.
    np.testing.assert_array_equal(r.u_applied[200:], r.u_cmd[:-200])
    assert np.all(np.abs(r.u_cmd) <= 60.0)
    assert r.metrics()["samples"] == r.sample_times.size


def test_metrics_against_hand_computed_values():
    """The paper's prediction error is ‖Ẑ_q(t) − q(t + D)‖ over the joint positions
    (its evaluation code), the state error the norm over q and q̇; windows in seconds."""
    r = nop.simulate(duration=1.5, seed=5)
    n, N, dt = 6, r.delay_steps, r.config.dt
    K = r.t.size
    pos = np.array([np.linalg.norm(r.z[k, :n] - r.x[k + N, :n]) for k in range(K - N)])
    state = np.array([np.linalg.norm(r.z[k] - r.x[k + N]) for k in range(K - N)])
    track = np.linalg.norm(r.x - r.x_des, axis=1)
    np.testing.assert_allclose(r.position_prediction_error, pos, rtol=1e-12, atol=1e-15)
    np.testing.assert_allclose(r.state_prediction_error, state, rtol=1e-12, atol=1e-15)
    assert np.any(pos < 0.9 * state)  # the velocities matter: the two metrics differ
    first = r.metrics(until=1.0)
    k1 = int(round(1.0 / dt))
    assert first["rms_position_prediction_error"] == pytest.approx(np.sqrt(np.mean(pos[:k1] ** 2)), rel=1e-12)
    assert first["max_position_prediction_error"] == pytest.approx(pos[:k1].max(), rel=1e-12)
    assert first["rms_state_prediction_error"] == pytest.approx(np.sqrt(np.mean(state[:k1] ** 2)), rel=1e-12)
    late = r.metrics(skip=0.5)
    assert late["rms_tracking_error"] == pytest.approx(np.sqrt(np.mean(track[500:] ** 2)), rel=1e-12)
    assert late["rms_position_prediction_error"] == pytest.approx(np.sqrt(np.mean(pos[500:] ** 2)), rel=1e-12)


def test_coarse_numerical_predictor_from_python():
    exact = nop.simulate(duration=3.0, seed=2)
    explicit = nop.simulate(duration=3.0, seed=2, config=nop.Config(predictor_step=0.001))
    np.testing.assert_array_equal(exact.z, explicit.z)
    coarse = nop.simulate(duration=3.0, seed=2, config=nop.Config(predictor_step=0.02))
    clean = nop.simulate(duration=3.0, seed=2, noise_std=0.0, config=nop.Config(predictor_step=0.02))
    assert 0 < clean.position_prediction_error.max() < 1e-3
    a, b = exact.metrics(skip=1.0)["rms_tracking_error"], coarse.metrics(skip=1.0)["rms_tracking_error"]
    assert abs(a - b) < 0.01 * a
    with pytest.raises(nop.ConfigError, match="predictor_step"):
        nop.simulate(duration=0.5, config=nop.Config(predictor_step=0.0015))


def test_noise_free_prediction_is_exact_from_python():
    r = nop.simulate(duration=2.0, noise_std=0.0, sampling=nop.Sampling.dropout(nop.Sampling.uniform(0.02), 0.5))
    assert r.dropped_times.size > 10
    assert r.state_prediction_error.max() < 1e-9
    k = np.round(r.sample_times / 0.001).astype(int)
    np.testing.assert_array_equal(r.x_meas[k], r.x[k])


def test_seeds():
    a, b, c = (nop.simulate(duration=0.5, seed=s) for s in (1, 1, 2))
    np.testing.assert_array_equal(a.x, b.x)
    assert not np.array_equal(a.x, c.x)


def test_user_reference_equals_the_builtin_sinusoid():
    cfg = nop.Config(duration=1.0)
    t = np.arange(0, 1.0 + cfg.delay + 1e-9, cfg.dt)
    phases = np.linspace(0, np.pi / 2, 6)
    w, amp = cfg.reference_frequency, cfg.reference_amplitude
    q = amp * np.sin(w * t[:, None] + phases)
    v = amp * w * np.cos(w * t[:, None] + phases)
    a = -amp * w * w * np.sin(w * t[:, None] + phases)
    builtin = nop.simulate(config=cfg, seed=4)
    table = nop.simulate(config=cfg, seed=4, reference=(q, v, a))
    np.testing.assert_allclose(table.x, builtin.x, atol=1e-9)
    # Numerical derivatives are close too.
    approx = nop.simulate(config=cfg, seed=4, reference=q)
    assert np.abs(approx.x - builtin.x).max() < 1e-3


def test_bad_arguments_raise_typed_errors():
    with pytest.raises(nop.ConfigError, match="delay"):
        nop.simulate(delay=0.2005, duration=0.1)
    with pytest.raises(nop.ConfigError, match="h_min"):
        nop.Sampling.bounded(0.1, 0.02)
    with pytest.raises(nop.ConfigError, match="sampling.p"):
        nop.Sampling.dropout(nop.Sampling.uniform(0.05), 1.5)
    with pytest.raises(nop.ConfigError, match="sampling.h"):
        nop.simulate(sampling=nop.Sampling.uniform(0.0105), duration=0.1)
    with pytest.raises(nop.ConfigError, match="predictor"):
        nop.simulate(predictor="oracle")
    with pytest.raises(nop.ConfigError) as info:
        nop.Config(noise_std_q=-1.0).validate()
    assert info.value.field == "noise_std_q"
    with pytest.raises(nop.ConfigError, match="unknown_field"):
        nop.Config.from_dict({"unknown_field": 1})
    with pytest.raises(nop.ConfigError, match="finite number"):
        nop.Config.from_dict({"kp": "forty"})
    with pytest.raises(nop.ShapeError):
        nop.simulate(duration=0.1, reference=np.zeros((10, 5)))
    with pytest.raises(nop.ShapeError) as info:
        nop.simulate(duration=0.1, reference=(np.zeros((400, 6)),) * 4)
    assert info.value.what == "reference" and "4 arrays" in info.value.got
    with pytest.raises(nop.InputError):
        nop.simulate(duration=0.1, reference=np.full((400, 6), np.nan))


def test_divergence_is_an_error_with_time_and_place():
    cfg = nop.Config(kp=4e4, kd=0.0, torque_limit=1e9, max_velocity=50.0, duration=5.0)
    with pytest.raises(nop.DivergenceError) as info:
        nop.simulate(config=cfg, predictor="none", sampling=nop.Sampling.uniform(0.05))
    assert 0 < info.value.time < 5 and "joint" in info.value.detail


@pytest.mark.parametrize("suffix", [".toml", ".yaml"])
def test_config_file_round_trip(tmp_path, suffix):
    cfg = nop.Config(delay=0.1, kp=30.0, reference_phases=[0.0, 0.1, 0.2, 0.3, 0.4, 0.5], use_urdf_effort_limits=True)
    path = cfg.save(tmp_path / f"c{suffix}")
    assert nop.Config.load(path) == cfg
    assert not [p for p in tmp_path.iterdir() if p.name.startswith(".")], "no temporary file left"


def test_config_file_errors(tmp_path):
    bad = tmp_path / "bad.toml"
    bad.write_text("delay = [1, 2\n")
    with pytest.raises(nop.ConfigError, match="valid TOML"):
        nop.Config.load(bad)
    bad.write_text("dealy = 0.2\n")
    with pytest.raises(nop.ConfigError, match="dealy"):
        nop.Config.load(bad)
    with pytest.raises(nop.NopIOError):
        nop.Config.load(tmp_path / "missing.toml")


def test_picard_matches_numerical_when_tight():
    cfg = nop.Config(duration=0.3, noise_std_q=0.0, noise_std_v=0.0, picard_substeps=4, picard_tolerance=1e-12, picard_max_iterations=500)
    s = nop.Sampling.uniform(0.05)
    num = nop.simulate(config=cfg, sampling=s)
    pic = nop.simulate(config=cfg, sampling=s, predictor="picard")
    k = np.round(num.sample_times / cfg.dt).astype(int)
    assert np.abs(pic.z[k] - num.z[k]).max() < 1e-6
    assert "iterations" in pic.notes[0]


def test_plots_write_png_and_pdf(tmp_path):
    import nop.studies.plots

    runs = {"Numerical": nop.simulate(duration=1.2), "None": nop.simulate(duration=1.2, predictor="none", delay=0.05)}
    paths = nop.studies.plots.save(nop.studies.plots.figure(runs), tmp_path / "fig")
    assert [p.suffix for p in paths] == [".png", ".pdf"]
    assert paths[0].read_bytes()[:8] == b"\x89PNG\r\n\x1a\n" and paths[1].read_bytes()[:4] == b"%PDF"
