"""The two inference paths of an exported operator: ONNX Runtime and nop's native evaluator.

The native path against onnxruntime in Python on the shipped residual operator and P̂, the
choice by argument and by card, and the residual predictor in the loop on both paths. (Every
shipped model against the Rust session: crates/nop-core/tests/native_inference.rs.)"""

from __future__ import annotations

import numpy as np
import pytest

import nop
from nop import _core
from nop.errors import ConfigError
from nop.operators.export import bundled_model

ort = pytest.importorskip("onnxruntime")


@pytest.fixture(scope="module")
def pairs():
    return nop.rollouts(n=32, seed=5, duration=2.0, progress=False)


def _python(path):
    session = ort.InferenceSession(str(path), providers=["CPUExecutionProvider"])
    names = [i.name for i in session.get_inputs()]
    return lambda *inputs: session.run(None, {n: np.asarray(a, dtype=np.float32) for n, a in zip(names, inputs)})[0]


@pytest.mark.parametrize("key", ["residual", 2])
def test_native_path_equals_onnxruntime_in_python(key, pairs):
    path = bundled_model(key)
    native = nop.Operator(path, inference="native")
    python = _python(path)
    assert native.inference == "native"
    worst, scale = 0.0, 0.0
    for i in range(0, 32, 2):
        inputs = [pairs.measurement[i], pairs.input_history[i]]
        if key == "residual":
            inputs.append(pairs.measurement[i] + 0.01)  # a coarse prediction near the state
        a = native(*inputs[:2], coarse_prediction=inputs[2]) if key == "residual" else native(*inputs)
        b = python(*[x[None] for x in inputs])[0].astype(np.float64)
        worst, scale = max(worst, float(np.abs(a - b).max())), max(scale, float(np.abs(b).max()))
    # float32 sums in another order, and the native path's own tanh/erf: ~1e-6 of the scale.
    assert worst <= 2e-5 * scale, f"{key}: native and onnxruntime differ by {worst:.2e} (scale {scale:.2e})"


def test_the_card_chooses_the_path_and_an_argument_overrides_it():
    residual, p_hat = bundled_model("residual"), bundled_model(2)
    # The shipped residual operator's card asks for the native path (measured faster at batch 1), the FNOs' for ONNX Runtime.
    assert nop.ModelCard.load(residual).inference == "native" and nop.ModelCard.load(p_hat).inference == "onnxruntime"
    assert nop.Operator(residual).inference == "native"
    assert nop.Operator(residual, inference="onnxruntime").inference == "onnxruntime"
    assert nop.Operator(p_hat).inference == "onnxruntime"
    with pytest.raises(ConfigError, match="inference"):
        nop.Operator(p_hat, inference="tensorrt")
    with pytest.raises(ConfigError, match="inference"):
        nop.simulate(predictor="residual", inference="gpu", duration=0.2)


def test_the_residual_predictor_tracks_alike_on_both_paths():
    """The same closed loop with R̂ on either path: float32 differences of ~1e-6 in each
    correction, so the tracking is the same to well below the model's own error."""
    runs = {p: nop.simulate(predictor="residual", inference=p, duration=2.0, seed=3) for p in ("onnxruntime", "native")}
    a, b = runs["onnxruntime"], runs["native"]
    assert a.metadata["model"]["name"] == b.metadata["model"]["name"] == "xarm6_residual"
    assert any("native inference" in n for n in b.notes) and any("ONNX Runtime" in n for n in a.notes)
    assert np.abs(a.x - b.x).max() <= 1e-6, np.abs(a.x - b.x).max()
    assert np.abs(a.z - b.z).max() <= 1e-5, np.abs(a.z - b.z).max()


def test_time_predictors_interleaves_and_returns_each_ones_samples():
    robot, cfg = nop.Robot.xarm6(), nop.Config()
    times = _core.time_predictors(robot, cfg, [("numerical", None, None), ("residual", None, "native")], 40, rounds=4)
    assert [t.shape for t in times] == [(40,), (40,)]
    assert all(np.isfinite(t).all() and (t > 0).all() for t in times)


def test_bench_times_both_paths_interleaved_with_their_fleet_rows():
    from nop.studies.bench import PATHS, format_inference, inference_paths

    r = inference_paths(quick=True, rounds=1, fleet=4, deeponet=False)
    keys = {(row["model"], row["inference"]) for row in r["rows"]}
    assert keys == {(m, p) for m in ("residual", "case2", "case1") for p in PATHS}
    assert r["card_default"] == {"residual": "native", "case2": "onnxruntime", "case1": "onnxruntime"}
    for row in r["rows"]:
        assert 0 < row["call_median_s"] <= row["call_p99_s"] and 0 < row["prediction_median_s"] <= row["prediction_p99_s"]
        assert row["fleet_rows"] == 4 and row["fleet_per_row_median_s"] * 4 == pytest.approx(row["fleet_call_median_s"])
        if row["inference"] == "onnxruntime":
            assert row["call_speedup_vs_onnxruntime"] == 1.0
    assert "DeepONet left out" in r["notes"][0] and "| residual" in format_inference(r)
