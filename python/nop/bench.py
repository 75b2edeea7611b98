"""`nop bench`: per-call latency of the dynamics and predictors, and the
closed loop, measured in Rust, printed as one table with ratios."""

from __future__ import annotations

import json
import time
from pathlib import Path
from typing import Any

import numpy as np

from nop import _core
from nop.config import Config, atomic_write_text
from nop.machine import provenance
from nop.simulation import Sampling, simulate

# Reference figures measured on this machine kind (SPEC.md §4, issues #2 and #3):
# they are the comparison points, not nop's own measurements.
REFERENCE = {
    "rnea": ("Pinocchio C++", 0.77e-6),
    "aba": ("Pinocchio C++", 1.6e-6),
    "crba": ("Pinocchio C++", 0.54e-6),
    "predictor numerical (D=0.2 s)": ("public code, tol 1e-6", 33e-3),
    "predictor picard (D=0.2 s, tol 1e-6)": ("public code, tol 1e-6", 33e-3),
    "closed loop 20 s (numerical, bounded)": ("public code", 19.4),
}
TARGET = {
    "rnea": 0.6e-6,
    "aba": 1.0e-6,
    "crba": 0.5e-6,
    "predictor numerical (D=0.2 s)": 0.5e-3,
    "predictor picard (D=0.2 s, tol 1e-6)": 2e-3,
    "closed loop 20 s (numerical, bounded)": 0.3,
}


def _fmt(seconds: float) -> str:
    if seconds < 1e-3:
        return f"{seconds * 1e6:.3g} µs"
    if seconds < 1:
        return f"{seconds * 1e3:.3g} ms"
    return f"{seconds:.3g} s"


def run(quick: bool = False) -> dict[str, Any]:
    robot = _core.Robot.xarm6()
    cfg = Config()
    rows: dict[str, np.ndarray] = {}
    samples = 30 if quick else 200
    for name in ("rnea", "aba", "crba"):
        rows[name] = _core.time_dynamics(robot, name, samples, 2000)
    rows["predictor numerical (D=0.2 s)"] = _core.time_predictor(robot, cfg.to_json(), "numerical", samples)
    rows["predictor picard (D=0.2 s, tol 1e-6)"] = _core.time_predictor(robot, cfg.to_json(), "picard", max(10, samples // 4))
    loops = []
    for seed in range(2 if quick else 7):
        start = time.perf_counter()
        simulate(config=cfg, predictor="numerical", sampling=Sampling.bounded(0.02, 0.1), seed=seed)
        loops.append(time.perf_counter() - start)
    rows["closed loop 20 s (numerical, bounded)"] = np.array(loops)
    table = []
    for name, t in rows.items():
        ref_name, ref = REFERENCE[name]
        median = float(np.median(t))
        table.append(
            {
                "name": name,
                "median_s": median,
                "p99_s": float(np.percentile(t, 99)),
                "samples": int(t.size),
                "target_s": TARGET[name],
                "meets_target": median <= TARGET[name],
                "reference": ref_name,
                "reference_s": ref,
                "speedup_vs_reference": ref / median,
            }
        )
    return {"rows": table, "quick": quick, "provenance": provenance(), "config": cfg.to_dict()}


def format_table(result: dict[str, Any]) -> str:
    lines = [
        "| benchmark | median | p99 | target | reference | speedup |",
        "| --- | --- | --- | --- | --- | --- |",
    ]
    for r in result["rows"]:
        ok = "✓" if r["meets_target"] else "✗"
        lines.append(
            f"| {r['name']} | {_fmt(r['median_s'])} | {_fmt(r['p99_s'])} | ≤ {_fmt(r['target_s'])} {ok} | "
            f"{r['reference']}: {_fmt(r['reference_s'])} | {r['speedup_vs_reference']:.3g}× |"
        )
    p = result["provenance"]
    lines.append("")
    lines.append(f"one core, {p['cpu']}, nop {p['nop_version']} ({p['git_commit'] or 'no git'})")
    return "\n".join(lines)


def main(out: str | None, quick: bool) -> int:
    result = run(quick=quick)
    text = format_table(result)
    print(text)
    if out:
        path = Path(out)
        atomic_write_text(path / "bench.json", json.dumps(result, indent=2))
        atomic_write_text(path / "bench.md", text + "\n")
        print(f"\nwrote {path / 'bench.json'} and {path / 'bench.md'}")
    return 0
