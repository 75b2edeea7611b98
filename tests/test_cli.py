"""The `nop` command line, end to end on short horizons."""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import numpy as np

import nop


def _nop(*args: str) -> subprocess.CompletedProcess:
    return subprocess.run([sys.executable, "-m", "nop.cli", *args], capture_output=True, text=True, timeout=300)


def test_info():
    r = _nop("info")
    assert r.returncode == 0, r.stderr
    assert "xarm6" in r.stdout and "gravity torques" in r.stdout


def test_demo_short(tmp_path):
    r = _nop("demo", "--duration", "1.5", "--out", str(tmp_path))
    assert r.returncode == 0, r.stderr
    assert "Numerical" in r.stdout
    for name in ("figure.png", "figure.pdf", "results.json", "table.md"):
        assert (tmp_path / name).stat().st_size > 0, name
    result = json.loads((tmp_path / "results.json").read_text())
    assert result["config"]["duration"] == 1.5 and result["provenance"]["nop_version"]
    rows = {row["method"]: row for row in result["rows"]}
    assert set(rows) == {"Numerical", "Case 1", "Case 2", "Picard (tol 1e-6)", "Numerical, uniform", "Numerical, 20 ms step"}
    for name, reference in (("Case 1", "Numerical, uniform"), ("Case 2", "Numerical")):
        row = rows[name]
        assert row["predictor_median_ms"] > 0 and row["samples"] > 0
        # Same seed, noise and schedule: the neural loops track like the numerical one.
        assert abs(row["rms_tracking_error"] - rows[reference]["rms_tracking_error"]) < 0.2 * rows[reference]["rms_tracking_error"]
        assert 0 < row["rms_position_prediction_error_noise_free"] < 0.05
    for row in rows.values():
        # The paper's metric is over the joint positions, a part of the full state.
        assert 0 < row["rms_position_prediction_error_first_1s"] < row["rms_state_prediction_error_first_1s"]
    # The reported figure is the paper's metric over the first second, recomputed here from the
    # states of the same run (same config, seed and schedule) without SimResult.metrics.
    r = nop.simulate(config=nop.Config.from_dict(result["config"]), seed=0, sampling=nop.Sampling.bounded(0.02, 0.1))
    n, N, k1 = nop.Robot.xarm6().nv, r.delay_steps, int(round(1.0 / r.config.dt))
    err = np.linalg.norm(r.z[:k1, :n] - r.x[N : N + k1, :n], axis=1)
    expected = np.sqrt(np.mean(err**2)), err.max()
    got = rows["Numerical"]["rms_position_prediction_error_first_1s"], rows["Numerical"]["max_position_prediction_error_first_1s"]
    np.testing.assert_allclose(got, expected, rtol=1e-12)
    assert rows["Numerical"]["rms_position_prediction_error_noise_free"] < 1e-6
    assert 0 < rows["Numerical, 20 ms step"]["rms_position_prediction_error_noise_free"] < 1e-3
    assert result["models"]["case2"]["onnx_sha256"] and result["onnxruntime"]["version"]
    for name in ("Case 1", "Case 2", "Numerical"):
        assert f"| {name} |" in (tmp_path / "table.md").read_text()


def test_bad_urdf_is_a_clean_error(tmp_path):
    r = _nop("info", "--urdf", str(tmp_path / "nope.urdf"))
    assert r.returncode == 2
    assert "nop: error" in r.stderr and "Traceback" not in r.stderr


def test_pareto_quick(tmp_path):
    r = _nop("pareto", "--quick", "--out", str(tmp_path))
    assert r.returncode == 0, r.stderr
    for ext in ("md", "json", "png", "pdf"):
        assert (tmp_path / f"pareto-D200ms.{ext}").stat().st_size > 0, ext
    result = json.loads((tmp_path / "pareto-D200ms.json").read_text())
    rows = {row["label"]: row for row in result["rows"]}
    families = {row["family"] for row in rows.values()}
    assert families == {"numerical", "picard", "neural"}
    for row in rows.values():
        for key in (
            "latency_median_ms",
            "latency_p99_ms",
            "zscored_mse",
            "relative_l2",
            "position_rms_error",
            "max_abs_error",
            "rms_tracking_error",
            "prediction_error_first_1s",
            "pairs",
            "on_front",
        ):
            assert key in row, (row["label"], key)
        assert row["pairs"] > 0 and row["latency_median_ms"] > 0
    exact = rows["numerical, exact (1 ms)"]
    assert exact["zscored_mse"] == 0 and exact["dynamics_calls"] == 800 and exact["on_front"]
    # Coarser steps: fewer calls, larger errors.
    coarse = [rows[f"numerical, {ms} ms step"] for ms in (5, 20, 50)]
    assert [c["dynamics_calls"] for c in coarse] == [160, 40, 16]
    assert 0 < coarse[0]["zscored_mse"] < coarse[1]["zscored_mse"] < coarse[2]["zscored_mse"]
    assert set(result["front"]) == {label for label, row in rows.items() if row["on_front"]}
    neural = [row for row in rows.values() if row["family"] == "neural"]
    assert len(neural) == 3 and len(result["verdict"]) == 3
    residual = next(row for row in neural if row["predictor"] == "residual")
    # The residual operator: its base's 16 ABA calls, and more accurate than that base alone.
    assert residual["dynamics_calls"] == 16 and residual["zscored_mse"] < coarse[2]["zscored_mse"]
    assert result["provenance"]["nop_version"] and result["evaluation_data"]["seed"] == 1000
    assert "| numerical, exact (1 ms) | ★ |" in (tmp_path / "pareto-D200ms.md").read_text()


def test_pareto_front_and_verdict():
    from nop.studies.pareto import pareto_front, verdict

    def row(label, family, latency, mse):
        return {"label": label, "family": family, "latency_median_ms": latency, "zscored_mse": mse}

    rows = [
        row("a", "numerical", 1.0, 0.0),
        row("b", "numerical", 0.1, 1e-6),
        row("c", "picard", 2.0, 1e-8),
        row("nn", "neural", 0.2, 1e-4),
        row("nn2", "neural", 0.05, 1e-3),
        row("d", "numerical", float("nan"), 1.0),
    ]
    assert pareto_front(rows) == ["nn2", "b", "a"]
    lines = verdict(rows)
    assert lines[0].startswith("nn: dominated. b is 2× faster") and "100× lower z-scored MSE" in lines[0]
    assert lines[1].startswith("nn2: on the front")


def test_mismatch_quick(tmp_path):
    r = _nop("mismatch", "--quick", "--out", str(tmp_path), "--minutes", "0.1")
    assert r.returncode == 0, r.stderr
    for ext in ("md", "json", "png", "pdf"):
        assert (tmp_path / f"mismatch.{ext}").stat().st_size > 0, ext
    result = json.loads((tmp_path / "mismatch.json").read_text())
    rows = {(row["kind"], row["size"]): row for row in result["rows"]}
    assert set(rows) == {("none", 0.0), ("payload", 3.0)}
    for row in rows.values():
        for key in ("numerical", "numerical_20ms", "plant_case2", "plant_residual", "shipped_case2"):
            assert "rms_tracking_error" in row[key] and "prediction_error_first_1s" in row[key], key
        for key in ("plant_case2", "plant_residual"):
            assert (tmp_path / "models" / Path(row[key]["model"]["path"]).name).exists()
    # The mismatch is recorded, and it hurts the nominal predictor.
    payload = rows[("payload", 3.0)]
    assert payload["plant"]["modifications"][0]["payload"]["mass"] == 3.0
    assert payload["numerical"]["prediction_error"] > 5 * rows[("none", 0.0)]["numerical"]["prediction_error"]
    assert len(result["answer"]) == 13 and all(a.startswith("payload:") for a in result["answer"])
    # DAgger: one retraining of each plant operator on its own loop (two guarded loops for P̂).
    for key in ("dagger_case2", "dagger_residual"):
        (it,) = payload[key]["iterations"]
        assert it["pairs_total"] == 2000 + it["pairs_added"] and (tmp_path / "models" / Path(it["model"]).name).exists(), key
        assert [c["seed"] for c in it["collection"]] == [100, 101]
    assert all(c["predictor"] == "case2+guard" for c in payload["dagger_case2"]["iterations"][0]["collection"])
    # Online adaptation finds the payload and tracks nearly as the loop on the true model does
    # (measured 0.222 vs 0.183 over [1, 4] s of the quick loop, 1.022 vs 1.021 over [1, 20] s).
    assert payload["adaptive"]["rms_tracking_error"] < 1.3 * payload["known_model"]["rms_tracking_error"]
    assert payload["adaptive"]["rms_tracking_error"] < 0.2 * payload["numerical"]["rms_tracking_error"]
    assert abs(payload["adaptive"]["adaptation"]["estimate_end"]["link6.payload.m"] - 3.0) < 0.06
    for key in ("plant_case2", "plant_residual", "numerical", "identified"):
        assert payload[key]["zscored_mse_vs_true_future"] > 0, key
    # Identified offline from another run's 4 s log, the payload is found and the loop on that
    # model tracks as the loop on the true model does.
    found = payload["identified"]["identification"]
    assert found["log_seconds"] == 4.0 and abs(found["estimate"]["link6.payload.m"] - 3.0) < 0.06, found
    assert payload["identified"]["rms_tracking_error"] < 1.3 * payload["known_model"]["rms_tracking_error"]


def test_rollouts_of_the_unicycle(tmp_path):
    out = tmp_path / "uni.npz"
    r = _nop("rollouts", "--system", "unicycle", "--n", "200", "--out", str(out), "--no-progress", "--threads", "1")
    assert r.returncode == 0, r.stderr
    ds = nop.Dataset.load(out)
    assert ds.metadata["system"]["name"] == "unicycle" and ds.measurement.shape == (200, 3) and ds.input_history.shape[2] == 2
    # The same pairs as the Python API's.
    ref = nop.rollouts(n=200, system=nop.Unicycle(), progress=False, threads=1)
    np.testing.assert_array_equal(ds.prediction, ref.prediction)
    # A robot's options are refused, cleanly.
    bad = _nop("rollouts", "--system", "unicycle", "--n", "10", "--out", str(tmp_path / "shards"))
    assert bad.returncode == 2 and "nop: error" in bad.stderr and "Traceback" not in bad.stderr
