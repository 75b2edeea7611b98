"""The ONNX-exportable FNO: DFT layer = FFT, gradients reach every parameter, export parity."""

from __future__ import annotations

import numpy as np
import pytest

torch = pytest.importorskip("torch")
ort = pytest.importorskip("onnxruntime")

from nop import fno  # noqa: E402
from nop.export import export_onnx  # noqa: E402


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


def _small(case: int):
    cfg = fno.paper_config(case, width=8, modes=4, layers=2, grid=50, projection=16, head=16)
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
