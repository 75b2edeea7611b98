"""The unicycle through the generic System path: simulate (exact prediction under a
constant and a time-varying delay, tracking), rollouts, a short Case 2 training, the
trained operator in the loop, and the model card refusing the wrong kind of system."""

from __future__ import annotations

import importlib
import importlib.util
from pathlib import Path

import numpy as np
import pytest

import nop

ROOT = Path(__file__).resolve().parents[1]
EXACT = nop.Config(noise_std_q=0.0, noise_std_v=0.0, initial_state_range=0.1, duration=10.0)


def test_exact_prediction_under_constant_and_varying_delays():
    uni = nop.Unicycle()
    for variation in (
        {"kind": "constant"},
        {"kind": "sinusoid", "amplitude": 0.1, "frequency": 1.5},
        {"kind": "piecewise", "times": [2.0, 6.0], "delays": [0.4, 0.1]},
    ):
        cfg = EXACT.replace(delay_variation=variation)
        r = nop.simulate(system=uni, config=cfg, seed=3)
        assert r.x.shape == (10_000, 3) and r.u_cmd.shape == (10_000, 2)
        assert r.state_prediction_error.size > 9_000
        assert r.state_prediction_error.max() < 1e-9, variation
        if variation["kind"] != "constant":
            assert np.ptp(r.horizon_steps) >= 100
        assert r.metadata["system"]["name"] == "unicycle"
        assert cfg.delay_variation == variation


def test_tracking_with_and_without_compensation():
    cfg = nop.Config(delay=0.5, duration=20.0, initial_state_range=0.1)
    uni = nop.Unicycle()
    with_ = nop.simulate(system=uni, config=cfg).metrics(skip=5.0)["rms_tracking_error"]
    without = nop.simulate(system=uni, config=cfg, predictor="none").metrics(skip=5.0)["rms_tracking_error"]
    assert with_ < 0.05 and without > 2 * with_, (with_, without)


def test_every_classical_predictor_runs_on_the_unicycle():
    # The one predictor trait: Picard (trapezoid, second order in dt) and the coarse numerical
    # predictor in the generic loop, close to the exact prediction; no prediction is far from it.
    uni = nop.Unicycle()
    picard = nop.simulate(system=uni, config=EXACT, predictor="picard", seed=3)
    coarse = nop.simulate(system=uni, config=EXACT.replace(predictor_step=0.02), seed=3)
    none = nop.simulate(system=uni, config=EXACT, predictor="none", seed=3)
    assert picard.predictor == "picard" and any(n.startswith("picard:") for n in picard.notes)
    assert 0 < picard.state_prediction_error.max() < 1e-4
    assert 0 < coarse.state_prediction_error.max() < 1e-4
    assert none.state_prediction_error.max() > 1e-2
    assert set(nop.SYSTEM_PREDICTORS) >= {"none", "numerical", "picard", "case2", "case2+guard", "residual"}


def test_bad_system_arguments_are_refused():
    from nop.operators.export import bundled_model

    with pytest.raises(nop.ConfigError, match="predictor"):
        nop.simulate(system=nop.Unicycle(), predictor="bogus")
    # Case 1 reads a robot's joint reference over its horizon: refused with the reason.
    with pytest.raises(nop.ConfigError, match="not a robot"):
        nop.simulate(system=nop.Unicycle(), predictor="case1", model=bundled_model(1), duration=0.1)
    with pytest.raises(nop.ConfigError, match="model"):
        nop.simulate(system=nop.Unicycle(), predictor="residual", duration=0.1)
    with pytest.raises(nop.ConfigError, match="robot"):
        nop.simulate(system=nop.Unicycle(), robot=nop.Robot.xarm6())
    with pytest.raises(nop.ConfigError, match="max_speed"):
        nop.simulate(system=nop.Unicycle(max_speed=0.0))
    with pytest.raises(nop.ConfigError, match="delay_variation"):
        nop.simulate(config=nop.Config(delay_variation={"kind": "sinusoid", "amplitude": 0.1, "frequency": 20.0}))


def _train_module():
    """`nop.train.fno`, what training/train_fno.py runs."""
    return importlib.import_module("nop.train.fno")


def test_rollouts_training_and_the_trained_operator_in_the_loop(tmp_path):
    pytest.importorskip("onnxscript")  # torch's ONNX exporter
    import torch

    torch.set_num_threads(1)
    uni = nop.Unicycle()
    data_cfg = nop.Config.paper_data().replace(initial_state_range=0.3)
    ds = nop.rollouts(n=6000, seed=0, system=uni, config=data_cfg, progress=False, threads=1)
    assert ds.measurement.shape == (6000, 3) and ds.input_history.shape == (6000, 200, 2)
    assert ds.reference.shape == (6000, 51, 3)
    path = ds.save(tmp_path / "unicycle.npz")
    assert nop.Dataset.load(path).metadata["system"]["state_dim"] == 3
    with pytest.raises(nop.ConfigError, match="robot's dataset"):
        ds.validate()
    tiny = ["--width", "16", "--layers", "2", "--modes", "8", "--grid", "50", "--threads", "1", "--test-n", "500", "--quiet"]
    train = _train_module()
    out = tmp_path / "models"
    args = ["--case", "2", "--data", str(path), "--out", str(out), "--epochs", "40", "--max-minutes", "0.75", "--lr", "2e-3", *tiny]
    assert train.main(args) == 0
    model = out / "unicycle_case2.onnx"
    card = nop.ModelCard.load(model)
    assert card.to_dict()["system"]["name"] == "unicycle" and "robot" not in card.to_dict()
    test_mse = card.to_dict()["metrics"]["test"]["zscored_mse"]
    assert test_mse < 1e-3, test_mse

    cfg = nop.Config(duration=20.0)
    numerical = nop.simulate(system=uni, config=cfg).metrics(skip=2.0)
    neural = nop.simulate(system=uni, config=cfg, predictor="case2", model=model).metrics(skip=2.0)
    # Measured (seed 0, this recipe): z-MSE 5.7e-5; tracking 0.0130 against 0.0137, prediction
    # 0.0096 against 0.0087 (the measurement noise dominates both). Bounds with room for other hosts.
    assert neural["rms_tracking_error"] < 1.25 * numerical["rms_tracking_error"], (neural, numerical)
    assert neural["rms_state_prediction_error"] < 1.5 * numerical["rms_state_prediction_error"], (neural, numerical)

    # Guarded: the coarse check agrees with a good P̂ at nearly every sample.
    guarded = nop.simulate(system=uni, config=cfg, predictor="case2+guard", model=model)
    stats = guarded.predictor_stats
    assert guarded.predictor == "case2+guard" and stats["guard_samples"] == guarded.sample_times.size
    assert stats["guard_fallbacks"] <= 0.05 * stats["guard_samples"], stats

    # The card refuses a unicycle model on a robot, and a robot's model on the unicycle.
    with pytest.raises(nop.ConfigError, match="model.system"):
        nop.simulate(predictor="case2", model=model, duration=0.1)
    with pytest.raises(nop.ConfigError, match="model.robot"):
        nop.simulate(system=uni, predictor="case2", model=nop.operators.export.bundled_model(2), duration=0.1)
