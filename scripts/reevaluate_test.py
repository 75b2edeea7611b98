"""Re-measure a trained FNO's test metrics with the current test set, without retraining.

`train_fno.py` draws its test set with `nop.dataset.fresh_pairs`: since that function
spans at least 20 references when the training data's reference varies, a card written
before it (2 000 pairs from 4 long rollouts of an envelope dataset, 4 references) holds a
figure that depends on which 4 references were drawn. This script recomputes the card's
``metrics.test`` on the current test set, from the ONNX file itself (ONNX Runtime, float32),
with the z-scored MSE's σ of the training split's labels (the card's recipe: case, seed,
validation fraction, on the training data given with --data, which the card names). The
old figure stays in the card under ``metrics.test_superseded``, with the reason.

    python scripts/reevaluate_test.py models/xarm6_case2_envelope.onnx --data envelope_train.npz

It stays a script: not a study but maintenance of one model card (it rewrites the card's test
metrics in place).
"""

from __future__ import annotations

import argparse
import sys
import types
from pathlib import Path

import numpy as np

import nop
from nop.machine import provenance
from nop.metrics import accuracy
from nop.operators.export import ModelCard, write_card
from nop.train import fno as train_fno


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("model", help="an FNO's .onnx (its card beside it)")
    p.add_argument("--data", required=True, help="the model's training data (the card's dataset.source.path)")
    args = p.parse_args(argv)
    path = Path(args.model)
    card = ModelCard.load(path).to_dict()
    recipe = card["training"]["recipe"]
    ds = nop.Dataset.load(args.data)
    if ds.metadata["seed"] != card["dataset"]["seed"] or ds.metadata["options"] != card["dataset"]["options"]:
        raise SystemExit(f"{args.data}: not this model's training data (seed/options differ from {path.with_suffix('.json')})")
    if len(ds.measurement) != card["dataset"]["n"]:
        raise SystemExit(f"{args.data}: {len(ds.measurement)} pairs, the card's dataset has {card['dataset']['n']}")
    split = train_fno.split(ds, types.SimpleNamespace(case=card["case"], seed=recipe["seed"], val_fraction=recipe["val_fraction"]))
    sigma = train_fno.label_std_of(split).numpy().astype(np.float64)
    config = nop.Config.from_dict(card["dataset"]["config"])
    test = nop.dataset.fresh_pairs(config, card["dataset"]["options"], recipe["test_n"], recipe["test_seed"])
    op = nop.Operator(str(path))
    if card["case"] == 2:
        pred, label = op(test.measurement, test.input_history), test.prediction
    else:
        pred, label = op(test.measurement, test.input_history, test.reference), test.horizon
    metrics = {
        **accuracy(np.asarray(pred, dtype=np.float64), label, sigma),
        "n": recipe["test_n"],
        "seed": recipe["test_seed"],
        "stride": test.metadata["options"]["stride"],
        "rollouts": len(np.unique(test.rollout)),
        "reevaluated": {"by": "scripts/reevaluate_test.py (ONNX Runtime, float32)", **provenance()},
    }
    fields = {k: v for k, v in card.items() if k not in ("format", "io", "onnx_sha256")}
    old = card["metrics"]["test"]
    fields["metrics"] = {
        **card["metrics"],
        "test": metrics,
        "test_superseded": {**old, "reason": "the test set of train_fno.py before nop.dataset.fresh_pairs (too few references)"},
    }
    write_card(path, fields)
    print(
        f"{path}: test z-scored MSE {old['zscored_mse']:.3e} -> {metrics['zscored_mse']:.3e}, "
        f"relative L2 {old['relative_l2']:.3e} -> {metrics['relative_l2']:.3e} ({metrics['rollouts']} references)"
    )
    return 0


if __name__ == "__main__":
    sys.exit(main())
