"""Re-export trained operators with the current graph, keeping their weights bit for bit.

The training script keeps no torch checkpoint of a shipped model, so the weights come
from the .onnx file itself: its initializers, in the order the exporter wrote them, map
onto the parameters of the architecture its card records. The script checks the mapping
(the rebuilt torch module reproduces the old file's outputs), exports the folded graph
(`nop.operators.fno_inference`), rewrites the card with the new sha256 and prints the parity.

    python scripts/reexport_models.py models/xarm6_case2.onnx models/xarm6_case1.onnx
"""

from __future__ import annotations

import argparse
import shutil
import sys
import tempfile
from pathlib import Path

import numpy as np
import onnx
import onnxruntime as ort
import torch
from onnx import numpy_helper

from nop.operators import fno
from nop.operators.export import ModelCard, export_onnx, write_card

# Parameters that the old exporters stored under their own names, transposed, in graph order.
TRANSPOSED_ORDER = {
    2: ["backbone.lift.weight", "blocks", "backbone.project.0.weight", "attention.weight"],
    1: ["backbone.lift.weight", "blocks", "backbone.project.0.weight", "head.0.weight", "head.2.weight"],
}


def torch_module(path: Path) -> torch.nn.Module:
    """The architecture of `path`'s card with the weights of `path`'s initializers."""
    card = ModelCard.load(path).to_dict()
    arch = {k: v for k, v in card["architecture"].items() if k not in ("class", "parameters")}
    model = fno.build(fno.OperatorConfig(**arch))
    state = model.state_dict()
    inits = {i.name: numpy_helper.to_array(i) for i in onnx.load(str(path)).graph.initializer}
    new = {name: torch.from_numpy(inits.pop(name).copy()) for name in list(inits) if name in state}
    anonymous = list(inits.values())  # the rest, in graph order
    for name in TRANSPOSED_ORDER[card["case"]]:
        if name == "blocks":
            for i in range(arch["layers"]):
                if f"backbone.blocks.{i}.spectral.weight_real" in new:
                    continue
                stacked = torch.from_numpy(anonymous.pop(0).copy())  # (K, W, 2W) = [Re | Im]
                w = stacked.shape[1]
                new[f"backbone.blocks.{i}.spectral.weight_real"] = stacked[:, :, :w].contiguous()
                new[f"backbone.blocks.{i}.spectral.weight_imag"] = stacked[:, :, w:].contiguous()
                new[f"backbone.blocks.{i}.pointwise.weight"] = torch.from_numpy(anonymous.pop(0).T.copy())
        elif name not in new:
            new[name] = torch.from_numpy(anonymous.pop(0).T.copy())
    missing = sorted(set(state) - set(new))
    if missing or anonymous:
        raise SystemExit(f"{path}: cannot map initializers (missing {missing}, {len(anonymous)} left over)")
    model.load_state_dict({k: v.reshape(state[k].shape) for k, v in new.items()})
    return model.eval()


def sample_inputs(card: dict, n: int = 256, seed: int = 4242) -> list[np.ndarray]:
    """Fresh pairs from the card's data distribution (another seed than training)."""
    import nop

    data = nop.rollouts(n=n, seed=seed, config=nop.Config.from_dict(card["dataset"]["config"]), duration=5.0, progress=False)
    inputs = [data.measurement, data.input_history] + ([data.reference] if card["case"] == 1 else [])
    return [np.ascontiguousarray(x, dtype=np.float32) for x in inputs]


def run(path: Path, inputs: list[np.ndarray]) -> np.ndarray:
    sess = ort.InferenceSession(str(path), providers=["CPUExecutionProvider"])
    return sess.run(None, {i.name: x for i, x in zip(sess.get_inputs(), inputs)})[0]


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("models", nargs="+", type=Path)
    args = ap.parse_args(argv)
    for path in args.models:
        card = ModelCard.load(path).to_dict()
        model = torch_module(path)
        inputs = sample_inputs(card)
        old = run(path, inputs)
        with torch.no_grad():
            rebuilt = model(*map(torch.from_numpy, inputs)).numpy()
        print(f"{path}: rebuilt torch vs old ONNX max |Δ| {np.abs(rebuilt - old).max():.2e}")
        with tempfile.TemporaryDirectory() as tmp:
            fresh = export_onnx(model, Path(tmp) / path.name)
            new = run(fresh, inputs)
            print(f"{path}: new ONNX vs old ONNX max |Δ| {np.abs(new - old).max():.2e} (|out| max {np.abs(old).max():.2f})")
            if not np.allclose(new, old, rtol=0, atol=1e-5):
                raise SystemExit(f"{path}: the re-export does not reproduce the old model")
            fields = {k: v for k, v in card.items() if k not in ("format", "io", "onnx_sha256")}
            fields["reexport"] = {
                "note": "the same weights in the current graph form (scripts/reexport_models.py)",
                "previous_onnx_sha256": card["onnx_sha256"],
                "max_abs_change_on_fresh_pairs": float(np.abs(new - old).max()),
            }
            shutil.copyfile(fresh, path)
        write_card(path, fields)
        print(f"{path}: re-exported, {len(onnx.load(str(path)).graph.node)} nodes; card rewritten")
    return 0


if __name__ == "__main__":
    sys.exit(main())
