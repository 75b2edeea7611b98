"""Residual operators: the coarse numerical predictor plus a learned correction.

Export parity (torch, onnxruntime in Python, the Rust session), the folded
export graph, the I/O contract and card checks, a training smoke test, and the
shipped model against its card and in the loop."""

from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

import nop
from nop import _core
from nop.operators.export import bundled_model

ROOT = Path(__file__).resolve().parents[1]


@pytest.fixture(scope="module")
def pairs():
    return nop.rollouts(n=64, seed=77, duration=2.0, progress=False)


def _coarse(pairs, step: float) -> np.ndarray:
    out = _core.predict_pairs(
        nop.Robot.xarm6(),
        nop.Config().replace(predictor_step=step),
        "numerical",
        np.ascontiguousarray(pairs.measurement),
        np.ascontiguousarray(pairs.input_history).reshape(-1, 6),
        threads=1,
    )
    return out["prediction"]


def test_the_io_contract_of_a_residual_operator():
    io = nop.ModelCard.io_contract(2, 6, 200, 0, residual=True)
    assert [name for name, _ in io["inputs"]] == ["measurement", "input_history", "coarse_prediction"]
    assert io["inputs"][2][1] == [-1, 12] and io["output"] == ("correction", [-1, 12])
    with pytest.raises(nop.ConfigError, match="case"):
        nop.ModelCard.io_contract(1, 6, 200, 51, residual=True)


def test_folded_export_is_the_trained_function_and_the_runtimes_agree(tmp_path, pairs):
    torch = pytest.importorskip("torch")
    ort = pytest.importorskip("onnxruntime")
    from nop.operators.export import export_onnx, write_card
    from nop.operators.residual import ResidualConfig, ResidualMLP

    torch.manual_seed(0)
    model = ResidualMLP(ResidualConfig(nv=6, history=200, coarse_step=0.05, bins=20, width=32, depth=2))
    coarse = _coarse(pairs, 0.05)
    f = lambda a: torch.as_tensor(np.asarray(a), dtype=torch.float32)  # noqa: E731
    xs = [f(pairs.measurement), f(pairs.input_history), f(coarse)]
    correction = f(pairs.prediction - coarse)
    model.fit_normalization(*xs, correction)
    # Non-trivial statistics, so that a folding error shows.
    assert float(model.norm_coarse.std.min()) > 0 and float(model.norm_out.std.max()) < 1
    with torch.no_grad():
        ref = model(*xs).double().numpy()
        folded = model.folded()(*xs).double().numpy()
    scale = np.abs(ref).max()
    assert np.max(np.abs(folded - ref)) <= 1e-5 * scale, "folding the normalisations changed the function"

    path = export_onnx(model.folded(), tmp_path / "r.onnx")
    card = write_card(
        path,
        {
            "name": "r",
            "case": 2,
            "residual": {"base": "numerical", "coarse_step": 0.05},
            "robot": {
                "name": "xarm6",
                "nv": 6,
                "joint_names": nop.Robot.xarm6().joint_names,
                "dynamics_hash": nop.Robot.xarm6().dynamics_hash,
            },
            "dt": 0.001,
            "delay": 0.2,
            "delay_steps": 200,
            "horizon": 0.0,
            "horizon_points": 1,
        },
    )
    assert card.coarse_step == 0.05
    session = ort.InferenceSession(str(path), providers=["CPUExecutionProvider"])
    assert [i.name for i in session.get_inputs()] == ["measurement", "input_history", "coarse_prediction"]
    python = session.run(None, {"measurement": xs[0].numpy(), "input_history": xs[1].numpy(), "coarse_prediction": xs[2].numpy()})[0]
    rust = nop.Operator(path)
    batch = rust(pairs.measurement, pairs.input_history, coarse_prediction=coarse)
    single = np.stack([rust(pairs.measurement[i], pairs.input_history[i], coarse_prediction=coarse[i]) for i in range(8)])
    for name, got in (("onnxruntime in Python", python), ("the Rust session (batch)", batch)):
        assert np.max(np.abs(got - ref)) <= 1e-6 * max(1.0, scale) + 1e-7, f"{name} differs from torch"
    np.testing.assert_allclose(single, batch[:8], atol=1e-7, rtol=0)
    # The graph is almost all Gemm: a handful of nodes.
    import onnx

    nodes = [n.op_type for n in onnx.load(str(path)).graph.node]
    assert nodes.count("Gemm") + nodes.count("MatMul") == 3 and len(nodes) <= 12, nodes
    # Inputs are checked: a residual operator needs its coarse prediction, and P̂'s call refuses one.
    with pytest.raises(nop.ShapeError, match="coarse_prediction"):
        rust(pairs.measurement, pairs.input_history)
    with pytest.raises(nop.ShapeError, match="coarse_prediction"):
        nop.Operator(case=2)(pairs.measurement[0], pairs.input_history[0], coarse_prediction=coarse[0])
    # In the loop: "case2" refuses it, "residual" runs it.
    with pytest.raises(nop.ConfigError, match="residual"):
        nop.simulate(predictor="case2", model=str(path), config=nop.Config(duration=0.3))
    r = nop.simulate(predictor="residual", model=str(path), config=nop.Config(duration=0.3))
    assert r.predictor == "residual" and np.isfinite(r.z).all()


def test_training_smoke(tmp_path):
    pytest.importorskip("torch")
    out = tmp_path / "models"
    cmd = [
        sys.executable,
        str(ROOT / "training" / "train_residual.py"),
        "--n",
        "2000",
        "--max-minutes",
        "0.15",
        "--width",
        "16",
        "--depth",
        "1",
    ]
    cmd += ["--test-pairs", "200", "--out", str(out), "--name", "smoke", "--quiet"]
    subprocess.run(cmd, check=True, timeout=600, env={**os.environ, "PYTHONUNBUFFERED": "1"})
    card = json.loads((out / "smoke.json").read_text())
    assert card["residual"] == {"base": "numerical", "coarse_step": 0.05}
    assert card["architecture"]["class"] == "ResidualMLP" and card["training"]["recipe"]["n"] == 2000
    for split in ("test", "test_envelope"):
        m = card["metrics"][split]
        assert m["zscored_mse"] > 0 and m["coarse_alone"]["zscored_mse"] > 0
    assert card["history"] and card["provenance"]["git_commit"]
    # A second run does not replace it.
    again = subprocess.run(cmd, capture_output=True, text=True, timeout=600)
    assert again.returncode != 0 and "--overwrite" in again.stderr


def test_the_shipped_residual_operator_matches_its_card_and_tracks():
    path = bundled_model("residual")
    op = nop.Operator(path)
    card = op.card.to_dict()
    assert os.path.samefile(ROOT / "models" / "xarm6_residual.onnx", path)
    step = op.card.coarse_step
    fresh = nop.rollouts(n=1000, seed=4242, config=nop.Config.from_dict(card["dataset"]["config"]), duration=10.0, progress=False)
    coarse = _coarse(fresh, step)
    pred = coarse + op(fresh.measurement, fresh.input_history, coarse_prediction=coarse)
    sigma = np.asarray(card["metrics"]["label_sigma"])
    z = lambda p: float(np.mean(((p - fresh.prediction) / sigma) ** 2))  # noqa: E731
    stated, coarse_alone = card["metrics"]["test"]["zscored_mse"], card["metrics"]["test"]["coarse_alone"]["zscored_mse"]
    assert z(pred) <= 3 * stated, f"z-MSE {z(pred):.3e} on fresh pairs, card states {stated:.3e}"
    assert z(pred) < 0.5 * z(coarse), f"the correction does not help: {z(pred):.3e} vs coarse alone {z(coarse):.3e}"
    assert stated < coarse_alone
    # The closed loop of the paper with the bundled residual operator tracks as the exact predictor does.
    cfg = nop.Config(duration=5.0)
    a = nop.simulate(predictor="residual", config=cfg)
    b = nop.simulate(predictor="numerical", config=cfg)
    assert a.metadata["model"]["name"] == "xarm6_residual"
    track = lambda r: r.metrics(skip=1.0)["rms_tracking_error"]  # noqa: E731
    assert abs(track(a) - track(b)) <= 0.01 * track(b), (track(a), track(b))
