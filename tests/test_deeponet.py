"""The Case 2 DeepONet: shapes and gradients, its folded export equals the module, torch,
onnxruntime and the Rust session agree, its card passes the loop's checks and
`simulate(predictor="case2", model=...)` runs it, and train_fno.py --family deeponet trains it."""

from __future__ import annotations

import importlib
import importlib.util
from pathlib import Path

import numpy as np
import pytest

torch = pytest.importorskip("torch")
ort = pytest.importorskip("onnxruntime")

import nop  # noqa: E402
from nop.operators import deeponet  # noqa: E402
from nop.operators.export import export_onnx, write_card  # noqa: E402
from nop.operators.fno_inference import fold  # noqa: E402

ROOT = Path(__file__).resolve().parents[1]


def _model(**sizes):
    torch.manual_seed(0)
    model = deeponet.build(deeponet.DeepONetConfig(**{"width": 32, "layers": 2, **sizes}))
    n = 64
    x, u = 0.1 * torch.randn(n, 12), 5 * torch.randn(n, 200, 6)
    target = x + 0.1 * torch.randn(n, 12)
    model.fit_normalization(x, u, target)
    with torch.no_grad():  # away from the initial weights, so no folded term can vanish
        for p in model.parameters():
            p.add_(0.2 * torch.randn_like(p) * p.abs().mean())
    return model.eval(), [x, u], target


def test_shapes_and_every_parameter_gets_a_gradient():
    model, inputs, target = _model()
    model.train()
    out = model(*inputs)
    assert out.shape == (64, 12)
    ((out - target) ** 2).mean().backward()
    for name, p in model.named_parameters():
        assert p.grad is not None and float(p.grad.abs().sum()) > 0, name


@pytest.mark.parametrize("sizes", [{}, {"grid": 200, "layers": 1}, {"grid": 8}])
def test_folded_form_equals_the_module(sizes):
    model, inputs, _ = _model(**sizes)
    with torch.no_grad():
        ref = model.double()(*[x.double() for x in inputs]).numpy()
        got = fold(model.float())(*inputs).double().numpy()
    assert np.abs(got - ref).max() <= 2e-6 * np.abs(ref).max()


@pytest.mark.parametrize("bad", [{"case": 1}, {"grid": 7}, {"layers": 0}])
def test_bad_sizes_are_config_errors(bad):
    with pytest.raises(nop.ConfigError):
        deeponet.build(deeponet.DeepONetConfig(**bad))


def _card(path: Path, model) -> None:
    write_card(
        path,
        {
            "name": path.stem,
            "case": 2,
            "robot": {
                "name": "xarm6",
                "nv": 6,
                "joint_names": [f"joint{i}" for i in range(1, 7)],
                "dynamics_hash": nop.Robot.xarm6().dynamics_hash,
            },
            "dt": 0.001,
            "delay": 0.2,
            "delay_steps": 200,
            "horizon": 0.05,
            "horizon_points": 51,
            "architecture": {"class": type(model).__name__, **model.cfg.to_dict()},
        },
    )


def test_export_parity_card_and_the_loop(tmp_path):
    pytest.importorskip("onnxscript")
    model, inputs, _ = _model()
    path = export_onnx(model, tmp_path / "don.onnx")
    _card(path, model)
    with torch.no_grad():
        ref = model.double()(*[x.double() for x in inputs]).numpy()
    sess = ort.InferenceSession(str(path), providers=["CPUExecutionProvider"])
    assert [i.name for i in sess.get_inputs()] == ["measurement", "input_history"]
    assert sess.get_inputs()[0].shape[0] == "batch"
    python = sess.run(None, {"measurement": inputs[0].numpy(), "input_history": inputs[1].numpy()})[0]
    op = nop.Operator(path)
    rust = op(inputs[0].double().numpy(), inputs[1].double().numpy())
    scale = np.abs(ref).max()
    assert python.shape == rust.shape == ref.shape == (64, 12)
    assert np.abs(python - ref).max() <= 1e-6 * scale and np.abs(rust - ref).max() <= 1e-6 * scale
    # nop's native inference path evaluates the same graph (its GELU's erf is its own: 1e-5).
    native = nop.Operator(path, inference="native")
    assert native.inference == "native" and op.inference == "onnxruntime"
    assert np.abs(native(inputs[0].double().numpy(), inputs[1].double().numpy()) - python).max() <= 1e-5 * scale
    assert op.case == 2
    op.check(config=nop.Config())  # the loop's card checks: case, robot, dt, D
    result = nop.simulate(predictor="case2", model=path, duration=0.5)
    assert np.isfinite(result.x).all() and len(result.predictor_seconds) > 0


def _train_module():
    """`nop.train.fno`, what training/train_fno.py runs."""
    return importlib.import_module("nop.train.fno")


def test_training_smoke(tmp_path):
    pytest.importorskip("onnxscript")
    data = tmp_path / "tiny.npz"
    nop.rollouts(n=300, duration=1.0, seed=0, progress=False).save(data)
    train = _train_module()
    tiny = ["--width", "16", "--layers", "1", "--grid", "20", "--test-n", "100", "--quiet", "--threads", "1"]
    args = ["--case", "2", "--family", "deeponet", "--data", str(data), "--out", str(tmp_path), "--epochs", "3", *tiny]
    assert train.main(args) == 0
    path = tmp_path / "xarm6_case2_deeponet.onnx"
    card = nop.ModelCard.load(path).to_dict()
    assert card["architecture"]["class"] == "PredictorDeepONet" and card["architecture"]["grid"] == 20
    assert card["training"]["epochs_run"] == 3 and set(card["metrics"]) == {"sigma", "validation", "test"}
    ckpt = torch.load(tmp_path / "xarm6_case2_deeponet.ckpt", weights_only=False)
    model = deeponet.build(deeponet.DeepONetConfig(**ckpt["operator"]))
    model.load_state_dict(ckpt["best_state"])
    ds = nop.Dataset.load(data)
    with torch.no_grad():
        ref = model.eval()(
            torch.as_tensor(ds.measurement[:32], dtype=torch.float32), torch.as_tensor(ds.input_history[:32], dtype=torch.float32)
        )
    np.testing.assert_allclose(nop.Operator(path)(ds.measurement[:32], ds.input_history[:32]), ref.numpy(), rtol=1e-5, atol=1e-5)
    # A DeepONet is a Case 2 operator only.
    with pytest.raises(SystemExit, match="Case 2"):
        train.main(["--case", "1", "--family", "deeponet", "--data", str(data), "--out", str(tmp_path / "c1"), "--epochs", "1", *tiny])
