"""Neural predictors in the Rust loop: parity with onnxruntime in Python, the
closed loop with Case 1 and Case 2, and the errors for wrong models or runtimes."""

from __future__ import annotations

import json
import os
import shutil
import subprocess
import sys

import numpy as np
import pytest

import nop
from nop.operators.export import bundled_model


@pytest.fixture(scope="module")
def pairs():
    return nop.rollouts(n=64, seed=77, duration=2.0, progress=False)


def _onnxruntime_in_python(case: int):
    """The test oracle: the same file in onnxruntime's own Python session."""
    ort = pytest.importorskip("onnxruntime")
    session = ort.InferenceSession(str(bundled_model(case)), providers=["CPUExecutionProvider"])
    names = [i.name for i in session.get_inputs()]
    return lambda *inputs: session.run(None, {n: np.asarray(a, dtype=np.float32) for n, a in zip(names, inputs)})[0]


@pytest.mark.parametrize("case", [1, 2])
def test_rust_session_equals_onnxruntime_in_python(case, pairs):
    rust = nop.Operator(case=case)
    python = _onnxruntime_in_python(case)
    assert rust.case == case and rust.threads == 1
    worst = 0.0
    for i in range(0, 64, 4):
        inputs = [pairs.measurement[i], pairs.input_history[i]] + ([pairs.reference[i]] if case == 1 else [])
        a = rust(*inputs)
        b = python(*[x[None] for x in inputs])[0].astype(np.float64)
        assert a.shape == b.shape == ((51, 12) if case == 1 else (12,))
        worst = max(worst, float(np.max(np.abs(a - b))))
    assert worst <= 1e-6, f"case {case}: Rust and Python onnxruntime differ by {worst:.2e}"
    # A batch in one call equals the rows one by one.
    rows = slice(0, 16)
    inputs = [pairs.measurement[rows], pairs.input_history[rows]] + ([pairs.reference[rows]] if case == 1 else [])
    batch = rust(*inputs)
    single = np.stack([rust(*[x[i] for x in inputs]) for i in range(16)])
    assert batch.shape == single.shape and np.max(np.abs(batch - single)) <= 1e-5
    np.testing.assert_allclose(batch, python(*inputs), atol=1e-6, rtol=0)


def test_operator_checks_its_inputs():
    op = nop.Operator(case=2)
    with pytest.raises(nop.ShapeError):
        op(np.zeros(12), np.zeros((199, 6)))
    with pytest.raises(nop.ShapeError):
        op(np.zeros(12), np.zeros((200, 6)), np.zeros((51, 18)))
    with pytest.raises(nop.InputError):
        op(np.full(12, np.nan), np.zeros((200, 6)))
    with pytest.raises(nop.ShapeError):
        nop.Operator(case=1)(np.zeros(12), np.zeros((200, 6)))
    t = op.time(samples=20, warmup=5)
    assert t.shape == (20,) and np.all(t > 0)


@pytest.mark.parametrize("predictor", ["case1", "case2"])
def test_simulate_with_the_bundled_models(predictor):
    r = nop.simulate(predictor=predictor, duration=2.0)
    exact = nop.simulate(predictor="numerical", duration=2.0, sampling=r.sampling)
    assert r.predictor == predictor
    assert r.predictor_seconds.size == r.sample_times.size > 0
    assert np.all(r.predictor_seconds > 0)
    model = r.metadata["model"]
    assert model["onnx_sha256"] == json.loads(bundled_model(int(predictor[-1])).with_suffix(".json").read_text())["onnx_sha256"]
    assert r.metadata["onnxruntime"]["version"].startswith("1.")
    if predictor == "case1":
        # Default schedule for Case 1: uniform at the model's horizon.
        assert np.allclose(np.diff(r.sample_times), 0.05)
    m, e = r.metrics(skip=1.0), exact.metrics(skip=1.0)
    assert abs(m["rms_tracking_error"] - e["rms_tracking_error"]) <= 0.1 * e["rms_tracking_error"], (m, e)


def test_case1_with_dropouts_notes_the_fallback():
    sampling = nop.Sampling.dropout(nop.Sampling.uniform(0.05), 0.5)
    r = nop.simulate(predictor="case1", duration=2.0, sampling=sampling, noise_std=0.0)
    assert r.dropped_times.size > 0
    assert any("horizon exceeded" in n for n in r.notes), r.notes


def test_a_model_for_another_experiment_is_refused():
    with pytest.raises(nop.ConfigError) as e:
        nop.simulate(predictor="case2", model=bundled_model(1), duration=0.1)
    assert e.value.field == "model.case"
    with pytest.raises(nop.ConfigError) as e:
        nop.simulate(predictor="case2", delay=0.1, duration=0.3)
    assert e.value.field == "model.delay"
    with pytest.raises(nop.NopIOError):
        nop.simulate(predictor="case2", model="/nonexistent/model.onnx", duration=0.1)
    with pytest.raises(nop.ConfigError):
        nop.simulate(predictor="case3")


def test_a_replaced_model_file_is_refused(tmp_path):
    shutil.copy(bundled_model(1), tmp_path / "m.onnx")
    shutil.copy(bundled_model(2).with_suffix(".json"), tmp_path / "m.json")
    with pytest.raises(nop.ModelError) as e:
        nop.Operator(tmp_path / "m.onnx")
    assert "sha256" in str(e.value)


def test_a_missing_runtime_is_a_clear_error():
    env = dict(os.environ, ORT_DYLIB_PATH="/nonexistent/libonnxruntime.so.1.32.0")
    code = (
        "import nop\ntry:\n    nop.simulate(predictor='case2', duration=0.1)\n"
        "except nop.RuntimeLibraryError as e:\n    print('RuntimeLibraryError', e)\n"
    )
    out = subprocess.run([sys.executable, "-c", code], env=env, capture_output=True, text=True, timeout=60)
    assert out.returncode == 0, out.stderr
    assert "RuntimeLibraryError" in out.stdout and "ORT_DYLIB_PATH" in out.stdout


def test_crossover_interpolates_between_measured_delays():
    from nop.studies.bench import _crossover

    assert _crossover([0.1, 0.2, 0.4], [1.0, 2.0, 4.0], [3.0, 3.0, 3.0]) == pytest.approx(0.3)
    assert _crossover([0.1, 0.2], [1.0, 2.0], [0.5, 0.5]) == 0.1
    assert _crossover([0.1, 0.2], [1.0, 2.0], [5.0, 5.0]) is None


def test_bench_speedups_are_found_by_row_keys_not_labels():
    from nop.studies.bench import summarise

    def row(kind, subject, seconds, timer="Rust"):
        return {"kind": kind, "subject": subject, "name": f"any label {subject}", "timer": timer, "seconds": np.array(seconds)}

    rows = summarise(
        [
            row("predictor", "case2", [1.0, 1.0, 4.0]),
            row("predictor", "numerical", [2.0]),
            row("predictor", "picard", [8.0]),
            row("closed_loop", "numerical", [0.25], timer="Python wall time"),
        ]
    )
    by = {(r["kind"], r["subject"]): r for r in rows}
    assert by[("predictor", "case2")]["speedup_vs_numerical"] == 2.0 and by[("predictor", "case2")]["speedup_vs_picard"] == 8.0
    assert by[("predictor", "picard")]["speedup_vs_numerical"] == 0.25
    loop = by[("closed_loop", "numerical")]
    assert loop["speedup_vs_numerical"] is None and loop["timer"] == "Python wall time" and loop["meets_target"] is True
    assert loop["speedup_vs_reference"] == pytest.approx(19.4 / 0.25)
    # A figure recorded on another machine says so, and its ratio is flagged cross-machine.
    assert loop["speedup_cross_machine"] and not loop["reference_measured"] and "recorded, not this machine" in loop["reference"]


def test_scaling_study_times_untrained_twins_at_other_delays(tmp_path):
    pytest.importorskip("torch")
    pytest.importorskip("onnxscript")  # torch's ONNX exporter
    from nop.studies.bench import _untrained_twin, scaling_study

    twin = nop.Operator(_untrained_twin(2, 0.1, tmp_path))
    assert twin.delay_steps == 100 and twin.case == 2
    assert twin(np.zeros(12), np.zeros((100, 6))).shape == (12,)
    sc = scaling_study(quick=True, delays=(0.05, 0.1), out=tmp_path)
    for key, values in sc["median_s"].items():
        assert len(values) == 2 and all(v is not None and v > 0 for v in values), key
    assert (tmp_path / "scaling.png").exists()
