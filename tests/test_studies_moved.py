"""The studies that were scripts (`nop.studies.varying_delay`, `adaptation`, `noise_sensitivity`,
`mujoco_delays`, `mujoco_report`): their refusals and tables, and the old script paths as thin
wrappers over them."""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import pytest

import nop
from nop.studies import adaptation, mujoco_delays, mujoco_report, noise_sensitivity, varying_delay

ROOT = Path(__file__).resolve().parents[1]
BUNDLED_P = Path(nop.__file__).parent / "models" / "xarm6_case2.onnx"


def test_varying_delay_refuses_a_model_without_a_delay_input(tmp_path):
    with pytest.raises(nop.ConfigError, match="delay-input"):
        varying_delay.run(varying_delay.VaryingDelayOptions(model=BUNDLED_P, out=tmp_path / "r.json", progress=False))
    assert not (tmp_path / "r.json").exists()
    # The old script path: the same refusal as one line and exit status 2.
    done = subprocess.run(
        [sys.executable, str(ROOT / "training" / "eval_varying_delay.py"), "--model", str(BUNDLED_P), "--out", str(tmp_path / "r.json")],
        capture_output=True,
        text=True,
    )
    assert done.returncode == 2 and done.stderr.startswith("eval_varying_delay.py: error:") and "delay-input" in done.stderr


def test_adaptation_table_takes_the_worst_seed_and_names_a_divergence():
    rows = [
        {"kind": "payload", "size": 1.0, "seed": s, **{r: {"rms_tracking_error": 0.01 * (s + 1)} for r in adaptation.RUNS}} for s in (0, 1)
    ]
    rows.append({"kind": "damping", "size": 2.0, "seed": 0, **{r: {"rms_tracking_error": 0.5} for r in adaptation.RUNS}})
    rows[-1]["nominal"] = {"diverged_at": 3.2}
    table = adaptation._table(rows).splitlines()
    assert table[0] == "| mismatch | size | nominal | known | adaptive | adaptive_all |"
    assert table[2] == "| payload | 1 | 0.02 | 0.02 | 0.02 | 0.02 |"
    assert table[3] == "| damping | 2 | diverged | 0.5 | 0.5 | 0.5 |"


def test_noise_sensitivity_measures_every_condition_and_the_script_refuses_in_one_line(tmp_path):
    out = tmp_path / "noise.json"
    options = noise_sensitivity.NoiseSensitivityOptions(duration=0.5, seeds=1, out=out)
    result = noise_sensitivity.run(options)
    assert [r["condition"] for r in result.rows] == [name for name, _ in noise_sensitivity.conditions(options.sigma)]
    assert result.rows[0]["state_error_per_sigma"] is None and result.rows[3]["state_error_per_sigma"] > 0
    assert 1.5 < result["linearity_2sigma_over_sigma"] < 2.5  # linear at this scale: about 2
    assert result.files == [out] and json.loads(out.read_text()) == json.loads(result.to_json())
    assert result.table.splitlines()[2].startswith("| noise | σ_q, σ_q̇ |")
    with pytest.raises(nop.ConfigError, match="sigma"):
        noise_sensitivity.run(noise_sensitivity.NoiseSensitivityOptions(sigma=0.0))
    done = subprocess.run([sys.executable, str(ROOT / "scripts" / "noise_sensitivity.py"), "--seeds", "0"], capture_output=True, text=True)
    assert done.returncode == 2 and done.stderr.startswith("noise_sensitivity.py: error:") and "seeds" in done.stderr


def test_mujoco_delays_cases_and_table():
    quick = mujoco_delays.MujocoDelaysOptions(**mujoco_delays.QUICK)
    cases = mujoco_delays.cases(quick)
    # Two delays × one seed and one per-input truth, each estimated and told.
    assert len(cases) == (2 * 1 + 1) * 2 and [c["mode"] for c in cases[:2]] == ["estimated", "told"]
    assert len(mujoco_delays.cases(mujoco_delays.MujocoDelaysOptions())) == (7 * 3 + 2) * 2
    with pytest.raises(nop.ConfigError, match="per_input"):
        mujoco_delays.cases(mujoco_delays.MujocoDelaysOptions(per_input=3))
    done = {"diverged": False, "per_input": False, "seed": 0, "truth": 0.15}
    results = [
        {**done, "mode": "estimated", "rms": 0.02, "max_error_after_3s": 0.0031},
        {**done, "mode": "told", "rms": 0.01},
        {**done, "truth": 0.25, "mode": "estimated", "diverged": True, "rms": None, "max_error_after_3s": None},
        {**done, "truth": 0.25, "mode": "told", "rms": 0.01},
    ]
    rows, table = mujoco_delays._rows(results)
    assert [r["ratio"] for r in rows] == [2.0, None]
    assert table.splitlines()[2] == "| 0.15 | 0 | no | 3.10 ms | 0.0200 | 0.0100 | 2.000 |"
    assert table.splitlines()[3] == "| 0.25 | 0 | yes | – | diverged | 0.0100 | – |"


def test_the_mujoco_studies_run_small(tmp_path):
    pytest.importorskip("mujoco")
    from nop.studies.example_robots import UR5, example_robot

    try:
        example_robot(UR5)
    except nop.NopIOError as e:
        pytest.skip(str(e))
    small = mujoco_delays.MujocoDelaysOptions(
        tmp_path / "d.json", delays=(0.15,), seeds=(0,), per_input=0, duration=0.5, jobs=1, progress=False
    )
    delays = mujoco_delays.run(small)
    assert len(delays.rows) == 1 and delays.rows[0]["told"]["truth"] == 0.15 and delays.files == [small.out]
    assert delays.rows[0]["estimated"]["max_error_after_3s"] is None  # a 0.5 s loop has no sample after 3 s
    options = mujoco_report.MujocoReportOptions(tmp_path / "r.json", states=3, duration=0.3, num_envs=4, steps=5, repeats=1, progress=False)
    report = mujoco_report.run(options)
    assert report["ur5"]["qdd_relative_difference"]["max"] < 1e-6, report["ur5"]
    assert "| UR5 q̈, 3 states" in report.table and json.loads(options.out.read_text())["throughput"]["num_envs"] == 4
