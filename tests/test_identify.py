"""Under a wrong model: a payload identified from one short run of the loop on the plant,
by least squares on the joint-torque regressor, restores the tracking of a model that
knows the payload."""

from __future__ import annotations

import json

import numpy as np
import pytest

import nop
import nop.identify as ni


@pytest.fixture(scope="module")
def payload_run():
    nominal = nop.Robot.xarm6()
    plant = nominal.with_payload(1.0, [0.0, 0.0, 0.05])
    run = nop.simulate(robot=plant, model_robot=nominal, config=nop.Config(duration=3.0), seed=0)
    return nominal, plant, run


def test_a_payload_is_identified_from_three_seconds_of_the_loop(payload_run) -> None:
    nominal, plant, run = payload_run
    fit = ni.identify(nominal, *ni.samples_from_run(run, stride=5))
    truth = plant.inertial_parameters()[50:] - nominal.inertial_parameters()[50:]
    assert fit.bodies == [5] and fit.links == ["link6"]
    np.testing.assert_allclose(fit.delta, truth, atol=2e-4)  # measured: mass 1.0000, m·c_z 0.0500
    assert fit.residual_rms < 1e-3 * fit.nominal_residual_rms
    assert fit.condition < 1e3
    # The identified model in the controller and the predictor tracks as the one that knows the payload.
    config = nop.Config(duration=6.0)
    track = {
        name: nop.simulate(robot=plant, model_robot=m, config=config, seed=0).metrics(skip=1.0)["rms_tracking_error"]
        for name, m in (("nominal", nominal), ("identified", fit.robot), ("known", plant))
    }
    assert track["identified"] == pytest.approx(track["known"], rel=0.01), track
    assert track["nominal"] > 2 * track["known"], track
    assert fit.to_dict()["dynamics_hash"] == fit.robot.dynamics_hash


def test_bad_samples_and_non_physical_estimates(payload_run) -> None:
    nominal, _, run = payload_run
    q, v, a, tau = ni.samples_from_run(run, stride=5)
    with pytest.raises(nop.ShapeError):
        ni.identify(nominal, q[:, :5], v, a, tau)
    with pytest.raises(nop.ShapeError):
        ni.identify(nominal, q, v[:-1], a, tau)
    with pytest.raises(nop.ConfigError):
        ni.identify(nominal, q, v, a, np.where(np.arange(tau.size).reshape(tau.shape) == 7, np.nan, tau))
    with pytest.raises(nop.ConfigError) as e:
        ni.identify(nominal, q[:1], v[:1], a[:1], tau[:1])
    assert "samples" in str(e.value)
    with pytest.raises(nop.ConfigError):
        ni.identify(nominal, q, v, a, tau, bodies=[6])
    # Torques that no rigid body explains: a negative "payload" on the last link.
    with pytest.raises(nop.ConfigError, match="link6"):
        ni.identify(nominal, q, v, a, 2 * nominal.rnea(q, v, a) - tau - 20 * nominal.gravity(q))
    # A small error on the first moment leaves a positive mass without the rotational inertia
    # a body with that centre of mass needs: refused by the pseudo-inertia check.
    theta = nominal.inertial_parameters()
    theta[50:60] = [0.1, 0.0, 0.0, 0.05, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0]  # 0.1 kg at 0.5 m with no inertia about the origin
    bad = nominal.with_inertial_parameters(theta, require_physical=False)
    assert any("link6" in w and "not a physical rigid body" in w for w in bad.warnings)


@pytest.fixture(scope="module")
def noisy_log():
    """A 20 s log of the paper's loop on the nominal model with 1 kg on the end effector:
    measurements every 20–100 ms with σ = 0.005, and the inputs applied."""
    nominal = nop.Robot.xarm6()
    plant = nominal.with_payload(1.0, [0.0, 0.0, 0.05])
    return nominal, nop.simulate(robot=plant, model_robot=nominal, seed=0)


def test_a_payload_is_identified_from_a_sparse_noisy_log_without_accelerations(noisy_log) -> None:
    nominal, run = noisy_log
    fit = ni.identify_run(run, nominal)
    names = dict(zip(fit["names"], range(len(fit["names"]))))
    m = fit["estimate"][names["link6.payload.m"]]
    com_z = fit["estimate"][names["link6.payload.mcz"]] / m
    # Measured: 0.9992 kg (σ 0.0024), within −0.28 … +0.02 % and 1.3 σ on seeds 0–3 with 1 and 3 kg.
    assert abs(m - 1.0) < 0.02, m
    assert abs(m - 1.0) < 2.0 * fit["standard_errors"][names["link6.payload.m"]], "the standard error covers the truth"
    assert abs(com_z - 0.05) < 0.002, com_z
    # One balance per ≥ 0.2 s (each closing at the first measurement past it, ≤ 0.1 s later);
    # with no window, one per interval between two measurements.
    assert 20.0 / 0.3 <= fit["updates"] <= 20.0 / 0.2, fit["updates"]
    assert ni.identify_run(run, nominal, momentum_window=0.0)["updates"] == run.sample_times.size - 1
    # The noise model holds: the innovations' variance factor is near 1 (measured 1.01–1.37 on seeds 0–3).
    assert 0.8 < fit["variance_factor"] < 1.6, fit["variance_factor"]
    assert np.all(fit["prior_fraction"] < 0.5) and np.isfinite(fit["condition"])
    # With the dampings too: they are found near zero (the plant has none).
    fit = ni.identify_run(run, nominal, adapt={"damping": True})
    dampings = [fit["estimate"][i] for i, n in enumerate(fit["names"]) if n.endswith(".damping")]
    assert len(dampings) == 6 and max(abs(b) for b in dampings) < 0.2, dampings


def test_a_momentum_window_removes_the_errors_in_variables_bias() -> None:
    # Measurements every 10 ms: per interval, the noise of q̇ at each end weighs as much as
    # the balance itself, and the estimate is pulled toward the nominal model (measured
    # 2.437 kg for 3 kg); over 0.2 s balances (the default) 2.9987 kg (σ 0.0043).
    nominal = nop.Robot.xarm6()
    run = nop.simulate(robot=nominal.with_payload(3.0, [0.0, 0.0, 0.05]), model_robot=nominal, seed=0, sampling=nop.Sampling.uniform(0.01))
    per_interval, windowed = (ni.identify_run(run, nominal, momentum_window=w) for w in (0.0, None))
    i = per_interval["names"].index("link6.payload.m")
    assert per_interval["estimate"][i] < 2.7, per_interval["estimate"][i]
    assert abs(windowed["estimate"][i] - 3.0) < 2.0 * windowed["standard_errors"][i] < 0.03, windowed["estimate"][i]
    assert windowed["updates"] < per_interval["updates"] / 10
    with pytest.raises(nop.ConfigError, match="momentum_window"):
        ni.identify_run(run, nominal, adapt={"momentum_window": 0.1})
    with pytest.raises(nop.ConfigError, match="momentum_window"):
        ni.identify_run(run, nominal, momentum_window=-1.0)


def test_too_little_excitation_a_missing_input_or_link_are_clear_errors(noisy_log) -> None:
    nominal, run = noisy_log
    short = nop.simulate(robot=nominal, duration=0.12, seed=0)
    with pytest.raises(nop.ConfigError) as e:
        ni.identify_run(short, nominal, adapt={"scaled_links": ["*"]})
    assert e.value.field == "excitation" and "condition number" in str(e.value) and "link1.scale" in str(e.value)

    class Log:
        config, sample_times, x_meas, u_applied = run.config, run.sample_times, run.x_meas, None

    with pytest.raises(nop.ConfigError) as e:
        ni.identify_run(Log(), nominal)
    assert e.value.field == "u_applied"
    with pytest.raises(nop.ConfigError) as e:
        ni.identify_run(run, nominal, adapt={"payload_link": "link9"})
    assert e.value.field == "payload_link"
    # Inputs that stop before the last sample: the log lacks them.
    with pytest.raises(nop.ConfigError) as e:
        ni.identify_log(
            nominal, run.config, run.sample_times, run.x_meas[np.rint(run.sample_times / 0.001).astype(int)], run.u_applied[:5000]
        )
    assert e.value.field == "applied"


def test_a_log_file_from_the_shell(noisy_log, tmp_path) -> None:
    import subprocess
    import sys

    nominal, run = noisy_log
    path = ni.save_log(run, tmp_path / "log.npz")
    log = ni.load_log(path)
    assert log["measurements"].shape == (run.sample_times.size, 12) and log["applied"].shape == (20000, 6)
    assert log["metadata"]["format"] == ni.LOG_FORMAT and log["dt"] == run.config.dt
    # The file gives what the run gives.
    from_file, from_run = ni.identify_file(path, nominal), ni.identify_run(run, nominal)
    np.testing.assert_array_equal(from_file["estimate"], from_run["estimate"])
    assert from_file["robot"].dynamics_hash == from_run["robot"].dynamics_hash != nominal.dynamics_hash
    out = tmp_path / "fit.json"
    r = subprocess.run([sys.executable, "-m", "nop.cli", "identify", str(path), "--out", str(out)], capture_output=True, text=True)
    assert r.returncode == 0, r.stderr
    assert "| link6.payload.m |" in r.stdout and "variance factor" in r.stdout
    import json

    record = json.loads(out.read_text())
    assert record["estimate"] == from_file["estimate"].tolist()
    assert record["identified_robot"]["dynamics_hash"] == from_file["robot"].dynamics_hash
    # A file that is no log, or lacks an array, is an error naming it.
    np.savez(tmp_path / "bad.npz", sample_times=log["sample_times"], measurements=log["measurements"], dt=log["dt"])
    with pytest.raises(nop.NopIOError, match="applied"):
        ni.load_log(tmp_path / "bad.npz")
    (tmp_path / "text.npz").write_text("not a log")
    with pytest.raises(nop.NopIOError, match="text.npz"):
        ni.load_log(tmp_path / "text.npz")
    r = subprocess.run([sys.executable, "-m", "nop.cli", "identify", str(tmp_path / "bad.npz")], capture_output=True, text=True)
    assert r.returncode == 2 and "applied" in r.stderr and "Traceback" not in r.stderr


def test_the_default_body_is_the_last_body_on_a_robot_with_mimic_joints() -> None:
    """A mimic joint keeps its body but is no coordinate: the end effector is body nb − 1, not nv − 1."""
    from urdf_gen import gripper_urdf

    robot = nop.Robot.from_urdf_string(gripper_urdf('<mimic joint="finger1" multiplier="-0.7" offset="0.01"/>'))
    theta = robot.inertial_parameters()
    assert robot.nv == 2 and theta.size == 30  # three bodies
    heavier = theta.copy()
    heavier[20:30] *= 1.5  # the mimic finger, the last body
    plant = robot.with_inertial_parameters(heavier)
    rng = np.random.default_rng(0)
    q = rng.uniform(-1, 1, (200, 2)) * [1.0, 0.04]
    v, a = rng.normal(size=(2, 200, 2))
    tau = np.stack([plant.rnea(*s) for s in zip(q, v, a)])
    fit = nop.identify.identify(robot, q, v, a, tau)
    assert fit.links == ["b"]
    assert abs(fit.theta[20] - 0.3) < 1e-9  # its mass, 1.5 × 0.2 kg
    with pytest.raises(nop.ConfigError, match=r"body indices in \[0, 3\)"):
        nop.identify.identify(robot, q, v, a, tau, bodies=[3])


# --- odd log files (issue 40): one line, exit status 2, naming the file and the field --------------


@pytest.fixture(scope="module")
def small_log(tmp_path_factory) -> tuple[dict, bytes]:
    """A 1 s log's arrays (save_log's) and its file's bytes."""
    run = nop.simulate(config=nop.Config(duration=1.0), seed=0)
    path = ni.save_log(run, tmp_path_factory.mktemp("log") / "log.npz")
    with np.load(path) as f:
        arrays = {name: f[name] for name in f.files}
    return arrays, path.read_bytes()


def _identify_fails(capsys, path, *fields: str) -> str:
    from nop import cli

    assert cli.main(["identify", str(path)]) == 2
    out, err = capsys.readouterr()
    lines = err.splitlines()
    assert len(lines) == 1 and "Traceback" not in err, err
    assert lines[0].startswith("nop: error: ") and str(path) in lines[0], lines[0]
    for field in fields:
        assert field in lines[0], (field, lines[0])
    return lines[0]


def _replaced(arrays: dict, **changes) -> dict:
    return {k: v for k, v in {**arrays, **changes}.items() if v is not None}


@pytest.mark.parametrize(
    ("changes", "fields"),
    [
        ({"metadata": np.array(json.dumps([1, 2]))}, ["metadata", "a JSON object", "list"]),
        ({"metadata": np.array('"a string"')}, ["metadata", "a JSON object", "str"]),
        ({"metadata": np.array("{not json")}, ["metadata", "not JSON"]),
        ({"metadata": np.array([1.0, 2.0])}, ["metadata", "one JSON string"]),
        ({"metadata": np.array(json.dumps({"config": [0.001]}))}, ["metadata.config", "list"]),
        ({"metadata": np.array(json.dumps({"config": {"dt": "fast"}}))}, ["metadata.config", "dt"]),
        ({"metadata": np.array(json.dumps({"config": {"dt": 0.002}}))}, ["dt", "metadata.config.dt"]),
        ({"dt": np.array([0.001, 0.001])}, ["dt", "shape (2,)"]),  # a vector dt
        ({"dt": np.array("0.001")}, ["dt", "real numbers"]),  # a string dt
        ({"dt": np.float64("nan")}, ["dt", "finite number > 0"]),
        ({"dt": np.float64(0.0)}, ["dt", "finite number > 0"]),
        ({"dt": np.float64(-0.001)}, ["dt", "finite number > 0"]),
        ({"measurements": np.array([["a"] * 12])}, ["measurements", "real numbers"]),
        ({"sample_times": np.zeros((2, 2))}, ["sample_times", "shape (S,)"]),
        ({"measurements": np.zeros((3, 12))}, ["measurements", "one row per sample time"]),
        ({"applied": np.zeros((10, 5))}, ["applied", "(K, 6)"]),
        ({"applied": np.array([1 + 2j])}, ["applied", "real numbers"]),
        ({"applied": None, "commanded": None}, ["lacks ['applied']"]),
        ({"applied": None}, ["applied: absent", "--delay-range"]),  # commanded only: the delay is needed
        ({"commanded": np.zeros((10, 5))}, ["commanded", "(K, 6)"]),
    ],
)
def test_odd_log_arrays_are_one_line_naming_the_file_and_field(capsys, tmp_path, small_log, changes, fields) -> None:
    arrays, _ = small_log
    path = tmp_path / "odd.npz"
    np.savez(path, **_replaced(arrays, **changes))
    _identify_fails(capsys, path, *fields)


def test_truncated_damaged_and_other_files_are_one_line(capsys, tmp_path, small_log) -> None:
    arrays, data = small_log
    for cut in (len(data) // 2, len(data) - 10, 30):
        (tmp_path / f"cut{cut}.npz").write_bytes(data[:cut])
        _identify_fails(capsys, tmp_path / f"cut{cut}.npz", "not a readable .npz log")
    # A bit flipped inside an array (the zip's CRC): the array named.
    damaged = bytearray(data)
    at = data.index(b"measurements.npy") + 200
    damaged[at] ^= 0xFF
    (tmp_path / "flipped.npz").write_bytes(bytes(damaged))
    line = _identify_fails(capsys, tmp_path / "flipped.npz")
    assert "measurements" in line or "not a readable" in line, line
    np.save(tmp_path / "one.npy", arrays["measurements"])
    _identify_fails(capsys, tmp_path / "one.npy", "holds one array (a .npy)")
    np.savez(tmp_path / "pickled.npz", **_replaced(arrays, applied=np.array([{"u": 1}], dtype=object)))
    _identify_fails(capsys, tmp_path / "pickled.npz", "applied", "unreadable")
    (tmp_path / "empty.npz").write_bytes(b"")
    _identify_fails(capsys, tmp_path / "empty.npz")
    _identify_fails(capsys, tmp_path / "missing.npz")
    _identify_fails(capsys, tmp_path, "not a readable")  # a folder


def test_a_log_without_metadata_is_read_at_its_dt(small_log, tmp_path) -> None:
    arrays, _ = small_log
    np.savez(tmp_path / "bare.npz", **_replaced(arrays, metadata=None))
    log = ni.load_log(tmp_path / "bare.npz")
    assert log["metadata"] == {} and log["dt"] == 0.001
