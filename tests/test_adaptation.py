"""Online adaptation from Python: `nop.simulate(adapt=...)` and `nop.Compensator(adapt=...)`
(the estimator is the core's, `nop_core::sim::adaptation`; its closed-loop targets are
tested in crates/nop-core/tests/adaptation.rs)."""

from __future__ import annotations

import numpy as np
import pytest

import nop


def test_simulate_adapts_to_a_payload_and_records_the_estimates():
    nominal = nop.Robot.xarm6()
    plant = nominal.with_payload(1.0, com=[0.0, 0.0, 0.05])
    r = nop.simulate(robot=plant, model_robot=nominal, duration=6.0, adapt=True)
    tr = r.adaptation
    assert tr is not None and tr["names"][0] == "link6.payload.m"
    assert tr["estimates"].shape == (tr["t"].size, len(tr["names"]))
    assert tr["t"].size == r.sample_times.size
    at5 = np.searchsorted(tr["t"], 5.0)
    m, mcz = tr["estimates"][at5, 0], tr["estimates"][at5, 3]
    assert abs(m - 1.0) < 0.01 and abs(mcz / m - 0.05) < 0.003, (m, mcz)
    assert tr["updates"] == tr["t"].size - 1 and tr["rejected"] == 0
    assert tr["options"]["payload"] is True
    # Without adapt= there is no trace, and the loop is the nominal one.
    assert nop.simulate(robot=plant, model_robot=nominal, duration=0.5).adaptation is None


def test_the_compensator_adapts_in_a_users_loop():
    nominal = nop.Robot.xarm6()
    plant = nominal.with_payload(2.0, com=[0.0, 0.0, 0.05])
    config = nop.Config(duration=2.0)
    c = nop.Compensator(robot=nominal, config=config, adapt={"damping": False})
    assert c.adaptation["updates"] == 0 and c.adaptation["estimate"][0] == 0.0
    x = nop._core.initial_state(plant, config)
    dt = config.dt
    for k in range(1500):
        t = k * dt
        if k % 50 == 0:
            c.measure(t, x)
        applied = c.delay_line[0].copy()  # what the plant receives now, sent D ago
        c.command(t)
        x = _rk4(plant, x, applied, dt)
    a = c.adaptation
    assert a["updates"] == 29, a
    assert abs(a["estimate"][0] - 2.0) < 0.1, a["estimate"]
    assert np.all(a["standard_errors"] > 0)
    c.reset()
    assert c.adaptation["updates"] == 0


def _rk4(robot, x, tau, h):
    n = robot.nv

    def f(s):
        return np.concatenate([s[n:], robot.aba(s[:n], s[n:], tau)])

    k1 = f(x)
    k2 = f(x + 0.5 * h * k1)
    k3 = f(x + 0.5 * h * k2)
    k4 = f(x + h * k3)
    return x + h / 6 * (k1 + 2 * k2 + 2 * k3 + k4)


@pytest.mark.parametrize(
    "adapt, field",
    [
        ({"links": ["no_such_link"]}, "links"),
        ({"forgetting": 0.0}, "forgetting"),
        ({"no_such_option": 1}, "no_such_option"),
        ({"prior_payload_mass_std": "heavy"}, "prior_payload_mass_std"),
        ({"payload": False}, "payload"),
        ("yes", "adapt"),
    ],
)
def test_bad_adaptation_options_are_config_errors_naming_the_field(adapt, field):
    with pytest.raises(nop.ConfigError) as e:
        nop.simulate(duration=0.1, adapt=adapt)
    assert e.value.field == field
    with pytest.raises(nop.ConfigError) as e:
        nop.Compensator(adapt=adapt)
    assert e.value.field == field


def test_adaptation_is_refused_where_it_does_not_run():
    with pytest.raises(nop.ConfigError) as e:
        nop.simulate(duration=0.1, adapt=True, system=nop.Unicycle())
    assert e.value.field == "adapt"
    varying = nop.Config(delay_variation={"kind": "sinusoid", "amplitude": 0.05, "frequency": 2.0})
    with pytest.raises(nop.ConfigError) as e:
        nop.Compensator(config=varying, adapt=True)
    assert e.value.field == "delay_variation"


def test_the_options_are_described_by_the_core():
    text = nop.describe_adaptation_options()
    for name in ("payload", "payload_link", "links", "damping", "forgetting", "velocity_noise_std", "max_interval"):
        assert name in text
