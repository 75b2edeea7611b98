"""DAgger (`nop.train.dagger`) and the pairs of a logged loop (`nop.dataset.logged`): a logged
run's labels are the plant's true futures, equal to the exact predictor's when the model is
the plant; bad input is refused; and DAgger aggregates the loop's own states and retrains."""

from __future__ import annotations

import json

import numpy as np
import pytest

import nop
from nop import _core
from nop.dataset.logged import pairs_from_run
from nop.errors import ConfigError
from nop.simulation import Sampling, simulate

ROBOT = nop.Robot.xarm6()


def _metadata(config: nop.Config) -> dict:
    return {"config": config.to_dict(), "robot": {"nv": ROBOT.nv}, "options": {}, "seed": 0}


def test_logged_labels_are_the_exact_predictors_when_the_model_is_the_plant():
    # No mismatch, no torque noise: the plant's state N steps on is what the exact
    # predictor computes from the true state and the line (the same RK4 steps).
    config = nop.Config(duration=1.5)
    run = simulate(robot=ROBOT, config=config, predictor="numerical", sampling=Sampling.paper(), seed=4)
    ds = pairs_from_run(run, stride=50, noise_std=(0.0, 0.0), seed=0, rollout=7, metadata=_metadata(config))
    big_n = config.delay_steps
    assert len(ds) == len(range(big_n, 1500 - big_n, 50)) and ds.horizon.shape == (len(ds), 0, 12)
    assert np.all(ds.rollout == 7) and np.allclose(ds.time, np.arange(big_n, 1500 - big_n, 50) * config.dt)
    ds._check_shapes("logged")  # the dataset format's own checks
    exact = _core.predict_pairs(ROBOT, config, "numerical", ds.measurement, ds.input_history.reshape(-1, ROBOT.nv), threads=1)
    scale = np.abs(ds.prediction).max()
    assert np.abs(exact["prediction"] - ds.prediction).max() < 1e-12 * scale
    # Noise goes on the measurement only, with the σ asked for, from the seed.
    noisy = pairs_from_run(run, stride=50, noise_std=(0.01, 0.02), seed=3, rollout=0, metadata=_metadata(config))
    diff = noisy.measurement - ds.measurement
    assert np.array_equal(noisy.prediction, ds.prediction)
    assert 0.007 < diff[:, :6].std() < 0.013 and 0.014 < diff[:, 6:].std() < 0.026
    again = pairs_from_run(run, stride=50, noise_std=(0.01, 0.02), seed=3, rollout=0, metadata=_metadata(config))
    assert np.array_equal(again.measurement, noisy.measurement)


def test_logged_pairs_refuse_bad_input():
    config = nop.Config(duration=0.3)
    run = simulate(robot=ROBOT, config=config, predictor="numerical", seed=0)
    with pytest.raises(ConfigError, match="2N"):
        pairs_from_run(run, stride=20, noise_std=(0.0, 0.0), seed=0, rollout=0, metadata={})
    long = simulate(robot=ROBOT, config=nop.Config(duration=1.0), predictor="numerical", seed=0)
    with pytest.raises(ConfigError, match="stride"):
        pairs_from_run(long, stride=0, noise_std=(0.0, 0.0), seed=0, rollout=0, metadata={})
    varying = nop.Config(duration=1.0, delay_variation={"kind": "sinusoid", "amplitude": 0.02, "frequency": 1.0})
    vrun = simulate(robot=ROBOT, config=varying, predictor="numerical", seed=0)
    with pytest.raises(ConfigError, match="constant delay"):
        pairs_from_run(vrun, stride=20, noise_std=(0.0, 0.0), seed=0, rollout=0, metadata={})


def test_dagger_options_are_checked():
    from nop.train.dagger import DaggerOptions

    for bad in ({"iterations": 0}, {"loops": -1}, {"stride": 1.5}, {"seed": -2}, {"cut_before_divergence": float("nan")}):
        with pytest.raises(ConfigError):
            DaggerOptions(**bad).validate()


def test_dagger_aggregates_its_own_loops_and_retrains(tmp_path):
    """One iteration on a 3 kg payload: the loops run with the plant-trained P̂ on the plant,
    their states are labelled by the plant, the aggregate holds them, and the new model is
    trained on it (its card records the aggregate's size and the DAgger record)."""
    pytest.importorskip("torch")
    from nop.studies.mismatch import PLANT_RECIPE, make_plant
    from nop.train import FnoTrainOptions, fit_fno
    from nop.train.dagger import DaggerOptions, dagger

    plant = make_plant(ROBOT, "payload", 3.0)
    data_cfg = nop.dataset.default_data_config()
    ds = nop.rollouts(n=400, seed=0, config=data_cfg, robot=plant, model_robot=ROBOT, progress=False, threads=1)

    def train(path, i):
        name = f"p{i}"
        options = FnoTrainOptions(data=str(path), out=str(tmp_path), name=name, max_minutes=0.03, **{**PLANT_RECIPE, "epochs": 2})
        assert fit_fno(options).exit_code == 0
        return tmp_path / f"{name}.onnx"

    start = train(ds.save(tmp_path / "expert.npz"), 0)
    loop_cfg = nop.Config(duration=2.0)
    seen = []
    options = DaggerOptions(iterations=1, loops=2, seed=100)
    its = dagger(
        plant=plant,
        nominal=ROBOT,
        data=ds,
        model=start,
        predictor="case2",
        config=loop_cfg,
        sampling=Sampling.paper(),
        train=train,
        evaluate=lambda p: seen.append(p) or {"path": str(p)},
        options=options,
    )
    assert len(its) == 1 and seen == [tmp_path / "p1.onnx"]
    it = its[0]
    assert [c["seed"] for c in it.collection] == [100, 101]
    assert all(c["predictor"] == "case2+guard" for c in it.collection)
    assert all(0 <= c["guard_fallbacks"] <= c["guard_samples"] for c in it.collection if c["diverged"] is None)
    kept = sum(c.get("pairs", 0) for c in it.collection)
    assert it.pairs_added == kept and it.pairs_total == len(ds) + kept
    # Each loop that did not diverge gives (K − 2N)/stride pairs.
    for c in it.collection:
        if c["diverged"] is None:
            assert c["pairs"] == len(range(200, 2000 - 200, 20))
    card = json.loads((tmp_path / "p1.json").read_text())
    assert card["dataset"]["n"] == it.pairs_total and card["dataset"]["options"]["horizon"] == 0.0
    assert card["dataset"]["dagger"]["iteration"] == 1 and card["dataset"]["dagger"]["collected_with"]["path"] == str(start)
    assert card["dataset"]["labels"].startswith("the plant's true future states")


def test_dagger_collects_with_the_guard_where_one_exists():
    from nop.train.dagger import guarded

    assert guarded("case2") == "case2+guard" and guarded("case1") == "case1+guard"
    assert guarded("residual") is None and guarded("numerical") is None
