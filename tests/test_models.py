"""The trained operators shipped in models/: self-contained, matching the simulation,
and as accurate on freshly generated pairs as their cards say."""

from __future__ import annotations

import os
from pathlib import Path

import numpy as np
import pytest

pytest.importorskip("onnxruntime")

import nop  # noqa: E402
from nop.operators.export import bundled_model  # noqa: E402

ROOT = Path(__file__).resolve().parents[1]


@pytest.mark.parametrize("case", [1, 2])
def test_bundled_model_matches_its_card_on_fresh_pairs(case):
    op = nop.Operator(case=case)
    # The default operator is the bundled file, the one the repository's models/ holds, for this case.
    assert op.path == str(bundled_model(case)) and op.case == case
    assert os.path.samefile(ROOT / "models" / f"xarm6_case{case}.onnx", bundled_model(case))
    op.check(config=nop.Config())
    assert op.card.horizon == 0.05 and op.card.horizon_points == 51
    card = op.card.to_dict()
    data_cfg = nop.Config.from_dict(card["dataset"]["config"])
    fresh = nop.rollouts(n=1000, seed=4242, config=data_cfg, duration=10.0, progress=False)
    if case == 2:
        pred, label = op(fresh.measurement, fresh.input_history), fresh.prediction
    else:
        pred, label = op(fresh.measurement, fresh.input_history, fresh.reference), fresh.horizon
    assert pred.shape == label.shape
    rel = float(np.linalg.norm(pred - label) / np.linalg.norm(label))
    stated = card["metrics"]["test"]["relative_l2"]
    assert rel <= 1.5 * stated, f"case {case}: relative L2 {rel:.3e} on fresh pairs, card states {stated:.3e}"


@pytest.mark.parametrize("case", [1, 2])
def test_bundled_envelope_model_matches_its_card_and_tracks_outside_the_papers_reference(case):
    """The envelope-trained operators: as accurate on fresh pairs of their card's envelope as the
    card says, and, unguarded, tracking within 10 % of the exact numerical predictor at a
    reference the paper's operators diverge on (A = 0.4 rad, ω = 1.0 rad/s, random phases)."""
    path = bundled_model(f"case{case}_envelope")
    assert os.path.samefile(ROOT / "models" / f"xarm6_case{case}_envelope.onnx", path)
    op = nop.Operator(path)
    op.check(config=nop.Config())
    card = op.card.to_dict()
    options = card["dataset"]["options"]
    assert op.card.envelope["amplitude"][1] >= 0.5 and op.card.envelope["frequency"] == options["frequency_range"]
    # The card's own distribution, from at least 20 references (the card's test set is drawn the same way).
    fresh = nop.dataset.fresh_pairs(nop.Config.from_dict(card["dataset"]["config"]), options, 1000, 4242)
    assert nop.RolloutOptions.from_dict(fresh.metadata["options"]).rollout_count(fresh.config) >= 20
    if case == 2:
        pred, label = op(fresh.measurement, fresh.input_history), fresh.prediction
    else:
        pred, label = op(fresh.measurement, fresh.input_history, fresh.reference), fresh.horizon
    rel = float(np.linalg.norm(pred - label) / np.linalg.norm(label))
    stated = card["metrics"]["test"]["relative_l2"]
    assert rel <= 1.5 * stated, f"case {case}: relative L2 {rel:.3e} on fresh envelope pairs, card states {stated:.3e}"
    phases = list(np.random.default_rng(1).uniform(0.0, 2 * np.pi, 6))
    cfg = nop.Config(reference_amplitude=0.4, reference_frequency=1.0, reference_phases=phases)
    sampling = nop.Sampling.uniform(op.card.horizon) if case == 1 else nop.Sampling.paper()
    track = lambda r: r.metrics(skip=1.0)["rms_tracking_error"]  # noqa: E731
    mine = nop.simulate(predictor=f"case{case}", model=str(path), config=cfg, sampling=sampling, seed=1)
    exact = nop.simulate(predictor="numerical", config=cfg, sampling=sampling, seed=1)
    assert track(mine) <= 1.10 * track(exact), (track(mine), track(exact))
