"""The `nop` command line, end to end on short horizons."""

from __future__ import annotations

import json
import subprocess
import sys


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
        assert row["rms_position_prediction_error_first_1s"] <= row["max_position_prediction_error_first_1s"]
    assert rows["Numerical"]["rms_position_prediction_error_noise_free"] < 1e-6
    assert 0 < rows["Numerical, 20 ms step"]["rms_position_prediction_error_noise_free"] < 1e-3
    assert result["models"]["case2"]["onnx_sha256"] and result["onnxruntime"]["version"]
    for name in ("Case 1", "Case 2", "Numerical"):
        assert f"| {name} |" in (tmp_path / "table.md").read_text()


def test_bad_urdf_is_a_clean_error(tmp_path):
    r = _nop("info", "--urdf", str(tmp_path / "nope.urdf"))
    assert r.returncode == 2
    assert "nop: error" in r.stderr and "Traceback" not in r.stderr
