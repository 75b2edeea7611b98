"""The studies that were scripts (`nop.studies.varying_delay`, `nop.studies.adaptation`): their
refusals and tables, and the old script paths as thin wrappers over them."""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

import pytest

import nop
from nop.studies import adaptation, varying_delay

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
