"""The ONNX-exportable FNO: DFT layer = FFT, gradients reach every parameter, the folded
inference form equals the training module, the exported graph is MatMuls and one conv per
layer with no shape plumbing, its cost is what `nop.operators.cost` counts, and torch, onnxruntime in
Python and the Rust session agree on it."""

from __future__ import annotations

import numpy as np
import pytest

torch = pytest.importorskip("torch")
ort = pytest.importorskip("onnxruntime")

import nop  # noqa: E402
from nop.operators import fno  # noqa: E402
from nop.operators.cost import operator_cost  # noqa: E402
from nop.operators.export import export_onnx, write_card  # noqa: E402
from nop.operators.fno_inference import fold  # noqa: E402


@pytest.mark.parametrize("grid,modes", [(200, 16), (200, 32), (50, 16), (51, 26), (64, 33)])
def test_dft_layer_equals_fft(grid, modes):
    torch.manual_seed(0)
    layer = fno.SpectralConv1d(width=8, modes=modes, grid=grid).double()
    with torch.no_grad():
        layer.weight_real.normal_()
        layer.weight_imag.normal_()
        x = torch.randn(5, grid, 8, dtype=torch.float64)
        dft, fft = layer(x).numpy(), layer.forward_fft(x).numpy()
    assert np.abs(fft).max() > 1.0
    np.testing.assert_allclose(dft, fft, atol=1e-6, rtol=0)


def test_dft_layer_rejects_too_many_modes():
    with pytest.raises(ValueError, match="modes"):
        fno.SpectralConv1d(4, 30, 50)


def _small(case: int, **sizes):
    cfg = fno.paper_config(case, **{"width": 8, "modes": 4, "layers": 2, "grid": 50, "projection": 16, "head": 16, **sizes})
    model = fno.build(cfg)
    n = 64
    x = torch.randn(n, 12)
    u = torch.randn(n, 200, 6) * 5
    inputs = [x, u]
    if case == 1:
        inputs.append(torch.randn(n, 51, 18))
        target = x[:, None, :] + 0.1 * torch.randn(n, 51, 12)
    else:
        target = x + 0.1 * torch.randn(n, 12)
    model.fit_normalization(*inputs, target)
    return model, inputs, target


@pytest.mark.parametrize("case", [1, 2])
def test_every_parameter_gets_a_gradient(case):
    model, inputs, target = _small(case)
    out = model(*inputs)
    assert out.shape == target.shape
    ((out - target) ** 2).mean().backward()
    for name, p in model.named_parameters():
        assert p.grad is not None and float(p.grad.abs().sum()) > 0, name


@pytest.mark.parametrize("case", [1, 2])
def test_onnx_export_matches_torch(case, tmp_path):
    pytest.importorskip("onnxscript")  # torch's ONNX exporter
    model, inputs, _ = _small(case)
    model.eval()
    path = export_onnx(model, tmp_path / "m.onnx")
    sess = ort.InferenceSession(str(path), providers=["CPUExecutionProvider"])
    names = [i.name for i in sess.get_inputs()]
    assert names == (["measurement", "input_history", "reference"] if case == 1 else ["measurement", "input_history"])
    assert sess.get_inputs()[0].shape[0] == "batch"
    with torch.no_grad():
        ref = model(*inputs).numpy()
    got = sess.run(None, {n: t.numpy() for n, t in zip(names, inputs)})[0]
    np.testing.assert_allclose(got, ref, rtol=1e-5, atol=1e-5)
    one = sess.run(None, {n: t[:1].numpy() for n, t in zip(names, inputs)})[0]
    np.testing.assert_allclose(one, ref[:1], rtol=1e-5, atol=1e-5)


def _trained_like(case: int, **sizes):
    """A small model whose weights are not the initial ones (so no folded term can vanish)."""
    torch.manual_seed(case)
    model, inputs, target = _small(case, **sizes)
    with torch.no_grad():
        for p in model.parameters():
            p.add_(0.2 * torch.randn_like(p) * p.abs().mean())
    return model.eval(), inputs


@pytest.mark.parametrize("case,sizes", [(1, {}), (2, {}), (2, {"grid": 200, "modes": 7, "layers": 3}), (1, {"grid": 25})])
def test_folded_form_equals_the_training_module(case, sizes):
    model, inputs = _trained_like(case, **sizes)
    with torch.no_grad():
        ref = model.double()(*[x.double() for x in inputs]).numpy()
        got = fold(model.float())(*inputs).double().numpy()
    assert got.shape == ref.shape
    scale = np.abs(ref).max()
    assert np.abs(got - ref).max() <= 2e-6 * scale, f"folded differs by {np.abs(got - ref).max():.2e} (scale {scale:.2e})"


def test_fold_refuses_other_modules_and_export_takes_them_as_they_are(tmp_path):
    with pytest.raises(nop.ConfigError, match="model"):
        fold(torch.nn.Linear(2, 2))

    class Plain(torch.nn.Module):  # another family with the Case 2 contract and no folded form
        cfg = fno.paper_config(2)

        def __init__(self):
            super().__init__()
            self.gain = torch.nn.Parameter(torch.tensor(2.0))

        def forward(self, measurement, history):
            return self.gain * measurement + history.mean(dim=1).repeat(1, 2)

    pytest.importorskip("onnxscript")
    model = Plain().eval()
    path = export_onnx(model, tmp_path / "plain.onnx")
    x, u = np.random.default_rng(0).normal(size=(3, 12)).astype(np.float32), np.ones((3, 200, 6), np.float32)
    got = ort.InferenceSession(str(path), providers=["CPUExecutionProvider"]).run(None, {"measurement": x, "input_history": u})[0]
    np.testing.assert_allclose(got, 2 * x + 1, rtol=1e-6)


def _graph_at_batch_one(path):
    onnx = pytest.importorskip("onnx")
    m = onnx.load(str(path))
    for inp in m.graph.input:
        inp.type.tensor_type.shape.dim[0].dim_value = 1
    return onnx, onnx.shape_inference.infer_shapes(m)


@pytest.mark.parametrize("case,sizes", [(1, {}), (2, {}), (2, {"grid": 200, "modes": 7, "layers": 3})])
def test_exported_graph_is_matmuls_without_shape_plumbing(case, sizes, tmp_path):
    pytest.importorskip("onnxscript")
    model, _ = _trained_like(case, **sizes)
    onnx, m = _graph_at_batch_one(export_onnx(model, tmp_path / "m.onnx"))
    ops = [n.op_type for n in m.graph.node]
    layers = model.cfg.layers
    # Per layer: 3 MatMuls (forward DFT, inverse DFT, pointwise) and a grouped Conv (the mixing),
    # 2 reshapes and 2 transposes (ORT folds both into the conv's layout reorders), bias adds and
    # an erf GELU in the order ORT fuses. Besides: lift 2 (+2 for the reference), projection 1,
    # attention and pooling 2 (case 2) or grid → horizon 1 (case 1), head 2.
    assert set(ops) <= {"MatMul", "Conv", "Reshape", "Transpose", "Add", "Unsqueeze", "Softmax", "Div", "Erf", "Mul"}
    assert ops.count("Conv") == layers and ops.count("Transpose") == 2 * layers
    assert ops.count("MatMul") == 3 * layers + (8 if case == 1 else 7)
    assert len(ops) <= 15 * layers + 25, len(ops)


@pytest.mark.parametrize("case,sizes", [(1, {}), (2, {}), (2, {"grid": 200, "modes": 7, "layers": 3})])
def test_cost_counts_what_the_exported_graph_computes(case, sizes, tmp_path):
    """nop.operators.cost's FLOPs and bytes, from the architecture, equal those of the graph's MatMul and
    Conv shapes (batch 1) and float32 initializers."""
    pytest.importorskip("onnxscript")
    model, _ = _trained_like(case, **sizes)
    onnx, m = _graph_at_batch_one(export_onnx(model, tmp_path / "m.onnx"))
    from onnx import numpy_helper

    inits = {i.name: numpy_helper.to_array(i) for i in m.graph.initializer}
    shapes = {v.name: [d.dim_value for d in v.type.tensor_type.shape.dim] for v in [*m.graph.value_info, *m.graph.input, *m.graph.output]}
    shapes.update({k: list(v.shape) for k, v in inits.items()})
    flops = 0
    for node in m.graph.node:
        out = shapes[node.output[0]] if node.op_type in ("MatMul", "Conv") else None
        if node.op_type == "MatMul":
            flops += 2 * int(np.prod(out)) * shapes[node.input[0]][-1]
        elif node.op_type == "Conv":
            flops += 2 * int(np.prod(out)) * int(np.prod(shapes[node.input[1]][1:]))
    weight_bytes = sum(4 * v.size for v in inits.values() if v.dtype == np.float32 and v.size > 1)
    cost = operator_cost(model.cfg)
    assert cost["flops"] == flops and cost["weight_bytes"] == weight_bytes
    assert cost["flops"] == sum(p["flops"] for p in cost["parts"].values())


@pytest.mark.parametrize("case", [1, 2])
def test_torch_onnxruntime_and_the_rust_session_agree(case, tmp_path):
    """The exported graph in onnxruntime's Python session and in nop's Rust session equals the
    torch module to 1e-6 (relative to the output's scale)."""
    pytest.importorskip("onnxscript")
    model, inputs = _trained_like(case)
    path = export_onnx(model, tmp_path / "m.onnx")
    write_card(
        path,
        {
            "name": "m",
            "case": case,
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
    with torch.no_grad():
        ref = model(*inputs).double().numpy()
    sess = ort.InferenceSession(str(path), providers=["CPUExecutionProvider"])
    python = sess.run(None, {i.name: t.numpy() for i, t in zip(sess.get_inputs(), inputs)})[0]
    rust = nop.Operator(path)(*[t.double().numpy() for t in inputs])
    scale = np.abs(ref).max()
    assert rust.shape == python.shape == ref.shape
    assert np.abs(python - ref).max() <= 1e-6 * scale
    assert np.abs(rust - ref).max() <= 1e-6 * scale
