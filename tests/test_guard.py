"""The deployment guard of the neural predictors, through nop.simulate (the core's tests check
bit-identity and tracking in depth: crates/nop-core/tests/guard.rs)."""

import numpy as np
import pytest

import nop


def test_guarded_names_are_predictors():
    assert {"case1+guard", "case2+guard"} <= set(nop.PREDICTORS)
    with pytest.raises(nop.errors.ConfigError):
        nop.simulate(predictor="numerical+guard", duration=0.1)


def test_guard_reports_its_samples_and_changes_nothing_when_it_agrees():
    cfg = nop.Config(duration=2.0)
    plain = nop.simulate(config=cfg, predictor="case2", seed=1)
    guarded = nop.simulate(config=cfg, predictor="case2+guard", seed=1)
    s = guarded.predictor_stats
    assert s["guard_samples"] == plain.sample_times.size
    assert s["guard_fallbacks"] == 0
    assert s["guard_threshold"] == cfg.guard_threshold
    assert s["guard_check_steps"] == round(cfg.guard_step / cfg.dt)
    assert guarded.predictor_series["guard_disagreement"].shape == (plain.sample_times.size,)
    np.testing.assert_array_equal(plain.z, guarded.z)
    assert guarded.predictor == "case2+guard"
    assert any(n.startswith("guard:") for n in guarded.notes)
    assert plain.predictor_stats == {}


def test_guard_falls_back_outside_the_envelope():
    cfg = nop.Config(reference_amplitude=0.3)
    with pytest.raises(nop.errors.DivergenceError):
        nop.simulate(config=cfg, predictor="case2", seed=0)
    r = nop.simulate(config=cfg, predictor="case2+guard", seed=0)
    s = r.predictor_stats
    assert 0 < s["guard_fallbacks"] < s["guard_samples"]
    assert s["guard_outside_envelope"] == 1.0
    exact = nop.simulate(config=cfg, predictor="numerical", seed=0)
    ratio = r.metrics()["rms_tracking_error"] / exact.metrics()["rms_tracking_error"]
    assert abs(ratio - 1) < 0.1, ratio


def test_guard_parameters_are_config_fields():
    with pytest.raises(nop.errors.ConfigError) as e:
        nop.simulate(config=nop.Config(guard_threshold=-1.0), predictor="case2+guard", duration=0.1)
    assert e.value.field == "guard_threshold"
    r = nop.simulate(config=nop.Config(duration=1.0, guard_threshold=1e-12), predictor="case2+guard")
    assert r.predictor_stats["guard_fallbacks"] == r.predictor_stats["guard_samples"]


def test_the_shipped_cards_envelope_is_the_papers_reference():
    from nop.operators.export import bundled_model

    card = nop.ModelCard.load(bundled_model(2))
    assert card.envelope == {"amplitude": [0.2, 0.2], "frequency": [0.6, 0.6]}
