"""The delay nobody knows exactly: estimated online (nop.simulate, nop.Compensator), the
plant's own delay, and the typed errors of both."""

import numpy as np
import pytest

import nop
from nop.errors import ConfigError, DivergenceError


def test_simulate_finds_an_unknown_delay_the_told_loop_does_not_survive():
    config = nop.Config(delay=0.2, duration=6)
    with pytest.raises(DivergenceError):
        nop.simulate(config=config, plant_delay=0.26)
    r = nop.simulate(config=config, delay_range=(0.05, 0.5), plant_delay=0.26)
    est = r.delay_estimate
    assert est is not None and est["estimates"].shape == (len(est["t"]), 1)
    assert abs(est["estimates"][-1, 0] - 0.26) < 0.002
    assert np.all(est["truth"] == 0.26) and est["updates"] > 50
    known = nop.simulate(config=nop.Config(delay=0.26, duration=6), plant_delay=0.26)
    assert r.metrics(skip=3)["rms_tracking_error"] < 1.05 * known.metrics(skip=3)["rms_tracking_error"]


def test_a_plant_told_its_own_delay_is_the_loop_of_today():
    # plant_delay equal to the told delay goes through the plant's own channel: same result.
    a = nop.simulate(config=nop.Config(duration=2))
    b = nop.simulate(config=nop.Config(duration=2), plant_delay=0.2)
    assert np.array_equal(a.x, b.x)


def test_per_input_delays_are_estimated_each_on_its_own():
    truths = [0.15, 0.17, 0.19, 0.21, 0.23, 0.25]
    r = nop.simulate(config=nop.Config(delay=0.2, duration=6), delay_range=(0.05, 0.5), per_input=True, plant_delay=truths)
    last = r.delay_estimate["estimates"][-1]
    assert last.shape == (6,)
    assert np.max(np.abs(last - truths)) < 0.008, last


def test_the_compensator_reports_its_estimate_in_your_loop():
    robot = nop.Robot.xarm6()
    config = nop.Config(delay=0.2, duration=10, noise_std_q=0, noise_std_v=0, initial_state_range=0)
    comp = nop.Compensator(robot=robot, config=config, predictor="numerical", delay_range=(0.1, 0.4))
    assert comp.delay_estimate == pytest.approx(0.2)
    assert nop.Compensator(robot=robot, config=config).delay_estimate is None
    # The plant outside nop: RK4 at dt, each input delayed 0.23 s by a FIFO, a measurement every 50 ms.
    true_steps = 230
    x = np.zeros(12)
    fifo = None
    for k in range(3000):
        t = k * config.dt
        if k % 50 == 0:
            comp.measure(t, x)
        u = comp.command(t)
        if fifo is None:
            fifo = [comp.delay_line[0].copy()] * true_steps
        fifo.append(u.copy())
        x = robot.rk4_step(x, fifo.pop(0), config.dt)
    assert abs(comp.delay_estimate - 0.23) < 0.002
    stats = comp.stats["delay"]
    assert stats["determined"] == [True] and stats["standard_error_s"][0] < 0.002
    assert stats["compensated_s"][0] == pytest.approx(round(comp.delay_estimate, 3))


@pytest.mark.parametrize(
    ("kwargs", "field"),
    [
        ({"delay_range": (0.3, 0.1)}, "delay_range"),
        ({"delay_range": (-0.1, 0.3)}, "delay_range"),
        ({"delay_range": (float("nan"), 0.3)}, "delay_range"),
        ({"delay_range": (0.1, 5000.0)}, "delay_range"),
        ({"delay_range": "0.1-0.3"}, "delay_range"),
        ({"delay_range": (0.25, 0.3)}, "delay"),
        ({"per_input": True}, "per_input"),
        ({"delay_options": {"memory": 1.0}}, "delay_options"),
        ({"delay_range": (0.1, 0.3), "delay_options": {"memry": 1.0}}, "memry"),
        ({"delay_range": (0.1, 0.3), "delay_options": {"memory": -1.0}}, "memory"),
    ],
)
def test_bad_delay_ranges_name_the_argument(kwargs, field):
    with pytest.raises(ConfigError) as e:
        nop.Compensator(config=nop.Config(delay=0.2), **kwargs)
    assert e.value.field == field
    with pytest.raises(ConfigError) as e:
        nop.simulate(config=nop.Config(delay=0.2, duration=0.5), **kwargs)
    assert e.value.field == field


def test_per_input_needs_two_inputs_and_bad_plant_delays_are_refused():
    pendulum = nop.Robot.from_urdf_string(
        """<robot name="p"><link name="base"/><link name="arm"><inertial><mass value="1"/><origin xyz="0 0 -0.5"/>
        <inertia ixx="0.01" iyy="0.01" izz="0.01" ixy="0" ixz="0" iyz="0"/></inertial></link>
        <joint name="j" type="revolute"><parent link="base"/><child link="arm"/><axis xyz="0 1 0"/>
        <limit effort="50" velocity="5" lower="-3" upper="3"/></joint></robot>"""
    )
    with pytest.raises(ConfigError) as e:
        nop.Compensator(robot=pendulum, delay_range=(0.1, 0.3), per_input=True)
    assert e.value.field == "per_input"
    for bad in (-0.1, float("nan"), [0.1, 0.2], "soon", np.zeros((3, 3))):
        with pytest.raises(ConfigError) as e:
            nop.simulate(config=nop.Config(duration=0.5), plant_delay=bad)
        assert e.value.field == "plant_delay", bad


def test_a_log_gives_its_delay_and_payload_with_standard_errors(tmp_path):
    from nop.cli import main
    from nop.identify import identify_file, save_log

    nominal = nop.Robot.xarm6()
    plant = nominal.with_payload(1.0)
    run = nop.simulate(
        robot=plant, model_robot=nominal, config=nop.Config(delay=0.2, duration=20), delay_range=(0.05, 0.5), plant_delay=0.23
    )
    run.robot = plant
    log = save_log(run, tmp_path / "log.npz")
    fit = identify_file(log, nominal, delay_range=(0.05, 0.5))
    (delay,), (se,) = fit["delay"]["delays"], fit["delay"]["standard_errors"]
    assert abs(delay - 0.23) < 0.004 and 0 < se < 0.003, (delay, se)
    mass = dict(zip(fit["names"], fit["estimate"]))["link6.payload.m"]
    assert abs(mass - 1.0) < 0.02, mass
    # Told the delay instead, the payload comes out the same way; the log's own inputs need neither.
    given = identify_file(log, nominal, delay=0.23)
    assert abs(dict(zip(given["names"], given["estimate"]))["link6.payload.m"] - 1.0) < 0.02
    assert main(["identify", str(log), "--delay-range", "0.05", "0.5"]) == 0
    # A log of applied inputs only cannot show its delay: one line, status 2.
    data = dict(np.load(log))
    del data["commanded"]
    np.savez(tmp_path / "applied_only.npz", **data)
    assert main(["identify", str(tmp_path / "applied_only.npz"), "--delay-range", "0.05", "0.5"]) == 2
    with pytest.raises(ConfigError) as e:
        identify_file(log, nominal, delay_range=(0.5, 0.05))
    assert e.value.field == "delay_range"
