"""The trained operators shipped in models/: self-contained, matching the simulation,
and as accurate on freshly generated pairs as their cards say."""

from __future__ import annotations

import os
from pathlib import Path

import numpy as np
import pytest

pytest.importorskip("onnxruntime")

import nop  # noqa: E402
from nop.export import bundled_model  # noqa: E402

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
