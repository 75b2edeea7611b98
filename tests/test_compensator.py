"""nop.Compensator from Python: driven by a plant written here it reproduces
nop.simulate bit for bit for every predictor (the neural ones too); the guard is
the default; bad input is a typed error that changes nothing."""

from __future__ import annotations

import numpy as np
import pytest

import nop

# Noise-free, so that a plant written in NumPy sees what nop's plant sees;
# measurements at explicit times (lost ones between them), 1.5 s.
CONFIG = nop.Config(duration=1.5, noise_std_q=0.0, noise_std_v=0.0)
TIMES = [0.0, 0.02, 0.07, 0.12, 0.2, 0.33, 0.34, 0.5, 0.55, 0.6, 0.8, 0.95, 1.0, 1.2, 1.3]


def drive(comp: nop.Compensator, robot: nop.Robot, x0: np.ndarray, config: nop.Config, times: list[float]):
    """A user's loop: the plant integrated here, measurements at `times`, one command per tick.
    The delay is the compensator's line: the input commanded D earlier."""
    dt, steps = config.dt, int(round(config.duration / config.dt))
    sample_steps = {int(round(t / dt)) for t in times}
    n, d = robot.nv, int(round(config.delay / dt))
    x = x0.copy()
    xs, zs, us = [], [], []
    sent = [None] * steps
    hold = np.clip(robot.gravity(x0[:n]), -config.torque_limit, config.torque_limit)
    for k in range(steps):
        t = k * dt
        xs.append(x.copy())
        if k in sample_steps:
            assert comp.measure(t, x)
        u = comp.command(t)
        zs.append(comp.predicted_state)
        us.append(u)
        sent[k] = u
        applied = sent[k - d] if k >= d else hold
        x = robot.rk4_step(x, applied, dt)
    return np.array(xs), np.array(zs), np.array(us)


NEURAL = ["case2", "case1", "residual", "case2+guard", "case1+guard"]


@pytest.mark.parametrize("predictor", ["numerical", "picard", "none", *NEURAL])
def test_driven_by_a_python_plant_it_is_simulate_bit_for_bit(predictor: str) -> None:
    robot = nop.Robot.xarm6()
    config = CONFIG.replace(duration=0.9) if predictor == "none" else CONFIG  # unguarded "none" diverges later
    sampling = nop.Sampling.uniform(0.05) if predictor.startswith("case1") else nop.Sampling.at(TIMES)
    times = list(np.arange(0.0, config.duration, 0.05)) if predictor.startswith("case1") else TIMES
    r = nop.simulate(robot, config, predictor=predictor, sampling=sampling, seed=4)
    comp = nop.Compensator(robot, config, predictor=predictor, guard=None if "+" in predictor else False)
    xs, zs, us = drive(comp, robot, r.x[0], config, times)
    np.testing.assert_array_equal(xs, r.x, err_msg=f"{predictor}: plant")
    np.testing.assert_array_equal(zs, r.z, err_msg=f"{predictor}: prediction")
    np.testing.assert_array_equal(us, r.u_cmd, err_msg=f"{predictor}: commands")
    if "+guard" in predictor:
        stats = comp.stats["predictor"]
        assert stats["guard_samples"] == r.predictor_stats["guard_samples"]
        assert stats["guard_fallbacks"] == r.predictor_stats["guard_fallbacks"]


def test_the_neural_predictors_are_guarded_by_default() -> None:
    comp = nop.Compensator(predictor="case2")
    assert comp.predictor == "case2+guard"
    assert nop.Compensator(predictor="case2", guard=False).predictor == "case2"
    assert nop.Compensator(predictor="case1").predictor == "case1+guard"
    assert nop.Compensator(predictor="numerical").predictor == "numerical"
    with pytest.raises(nop.ConfigError) as e:
        nop.Compensator(predictor="numerical", guard=True)
    assert e.value.field == "guard"
    # The fallback counts are readable at any time, before and during the run.
    x = nop.simulate(duration=0.01).x[0]
    assert comp.stats["predictor"]["guard_fallbacks"] == 0
    comp.measure(0.0, x)
    comp.command(0.0)
    assert comp.stats["predictor"]["guard_samples"] == 1
    assert comp.stats["measurements"] == 1
    assert comp.stats["predict_time"]["calls"] == 1


def _script(comp: nop.Compensator, x: np.ndarray) -> np.ndarray:
    comp.measure(0.0, x)
    out = [comp.command(k * 0.001) for k in range(50)]
    comp.measure(0.04, x)  # 10 ms late
    out += [comp.command(k * 0.001) for k in range(50, 80)]
    return np.array(out)


def test_bad_input_is_a_typed_error_that_changes_nothing() -> None:
    x = nop.simulate(duration=0.01).x[0]
    fresh = _script(nop.Compensator(), x)
    comp = nop.Compensator()
    with pytest.raises(nop.InputError):
        comp.command(0.0)  # before any measurement
    with pytest.raises(nop.ShapeError):
        comp.measure(0.0, x[:5])
    with pytest.raises(nop.InputError) as e:
        comp.measure(0.0, np.where(np.arange(12) == 2, np.nan, x))
    assert e.value.what == "measurement" and "index 2" in str(e.value)
    with pytest.raises(nop.InputError):
        comp.measure(-0.5, x)
    comp.measure(0.0, x)
    comp.command(0.0)
    with pytest.raises(nop.InputError, match="two commands in one tick"):
        comp.command(0.0)
    comp.command(0.001)
    with pytest.raises(nop.InputError, match="time going backwards"):
        comp.command(0.0)
    with pytest.raises(nop.ShapeError):
        comp.record(0.002, np.zeros(3))
    with pytest.raises(nop.ShapeError):
        comp.measure(0.002, np.zeros((2, 12)))
    assert comp.next_time == pytest.approx(0.002)
    comp.reset()
    np.testing.assert_array_equal(_script(comp, x), fresh)
    s = comp.stats
    assert (s["measurements"], s["late_measurements"], s["commands"]) == (2, 1, 80)


def test_a_model_that_does_not_fit_is_refused() -> None:
    with pytest.raises(nop.ConfigError) as e:
        nop.Compensator(config=nop.Config(delay=0.1), predictor="case2")
    assert "delay" in e.value.field
    with pytest.raises(nop.ConfigError) as e:
        nop.Compensator(predictor="nonsense")
    assert e.value.field == "predictor"
    with pytest.raises(nop.ConfigError) as e:
        nop.Compensator(max_measurement_age=float("nan"))
    assert e.value.field == "max_measurement_age"


def test_predict_only_mode_and_setpoints() -> None:
    """Your own controller: predict() then record() of each tick; and setpoints per call."""
    robot = nop.Robot.xarm6()
    x = nop.simulate(duration=0.01).x[0]
    a, b, c = nop.Compensator(robot), nop.Compensator(robot), nop.Compensator(robot)
    for comp in (a, b, c):
        comp.measure(0.0, x)
    cfg = a.config
    phases = np.linspace(0, np.pi / 2, robot.nv)
    w, amp = cfg.reference_frequency, cfg.reference_amplitude
    for k in range(30):
        t = k * cfg.dt
        u = a.command(t)
        z = b.predict(t)
        np.testing.assert_array_equal(z, a.predicted_state)
        # The computed-torque law written here, on Ẑ against the reference at t + D.
        s = t + cfg.delay
        qd, vd, ad = amp * np.sin(w * s + phases), amp * w * np.cos(w * s + phases), -amp * w * w * np.sin(w * s + phases)
        q, v = z[:6], z[6:]
        own = np.clip(robot.rnea(q, v, ad + cfg.kd * (vd - v) + cfg.kp * (qd - q)), -cfg.torque_limit, cfg.torque_limit)
        np.testing.assert_allclose(own, u, rtol=1e-9, atol=1e-9)
        b.record(t, u)
        np.testing.assert_allclose(c.command_to(t, np.concatenate([qd, vd, ad])), u, rtol=1e-9, atol=1e-9)
    np.testing.assert_array_equal(a.delay_line, b.delay_line)
    assert a.delay_line.shape == (200, 6)
    assert "max_measurement_age" in nop.Compensator.describe_options()


def _realtime_example():
    import importlib.util
    from pathlib import Path

    path = Path(__file__).resolve().parents[1] / "examples" / "realtime_loop.py"
    spec = importlib.util.spec_from_file_location("realtime_loop", path)
    assert spec and spec.loader
    example = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(example)
    return example


def test_the_realtime_example_runs_and_tracks() -> None:
    """examples/realtime_loop.py: a plant process, jitter, dropouts, a 1 kHz loop.
    On a loaded machine ticks are missed (they are held and counted); the loop must
    still use late measurements and track."""
    example = _realtime_example()
    result = example.main(["--duration", "3"])
    s = result["stats"]
    assert s["measurements"] >= 20, s
    assert s["late_measurements"] >= 1, "delivery jitter makes some measurements late"
    assert s["commands"] + s["held_ticks"] + result["deadline_misses"] >= 2500
    # The paper's loop tracks at about 0.22; a real-time loop on a shared 2-core machine
    # misses ticks and loses measurements, but must not diverge.
    assert np.isfinite(result["rms_tracking_error"]) and result["rms_tracking_error"] < 1.0, result


def test_the_realtime_example_stops_at_the_plants_end_message() -> None:
    """A controller that fell behind the plant finds the plant's end message among the
    measurements: it stops there and reports it (CI once read it as a measurement)."""
    import socket
    import time

    example = _realtime_example()
    ours, theirs = socket.socketpair(socket.AF_UNIX, socket.SOCK_DGRAM)
    theirs.send(example.END.pack(0.5, 3))
    result = example.controller(ours, time.monotonic(), 0.05, "numerical")
    assert result["rms_tracking_error"] == 0.5 and result["plant_overruns"] == 3, result


def test_shipped_cards_carry_the_dynamics_hash_and_a_modified_robot_is_refused() -> None:
    """A P̂ or M̂ trained on the bundled xArm6 does not run on another xArm6 silently."""
    import json
    from pathlib import Path

    folder = Path(nop.__file__).parent / "models"
    for card in sorted(folder.glob("*.json")):
        robot = json.loads(card.read_text())["robot"]
        assert robot.get("dynamics_hash") == nop.Robot.xarm6().dynamics_hash, card.name
    heavier = nop.Robot.xarm6().with_payload(2.0, [0.0, 0.0, 0.05])
    for predictor in ("case2", "case1"):
        with pytest.raises(nop.ConfigError) as e:
            nop.Compensator(robot=heavier, predictor=predictor)
        assert e.value.field == "model.robot.dynamics_hash"
        with pytest.raises(nop.ConfigError) as e:
            nop.simulate(robot=heavier, predictor=predictor, duration=0.2)
        assert e.value.field == "model.robot.dynamics_hash"
    # The plant may differ; the model the predictor serves is what the card must fit.
    nop.simulate(robot=heavier, model_robot=nop.Robot.xarm6(), predictor="case2", duration=0.2)
