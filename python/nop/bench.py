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
    rollouts = _rollouts_bench(quick)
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
    return {"rows": table, "rollouts": rollouts, "quick": quick, "provenance": provenance(), "config": cfg.to_dict()}


# The public implementation on this machine kind, 2 worker processes (issue #4):
# 16.5 pairs/s for predictor labels and 15.4 pairs/s for trajectory labels, one
# kind per run; both kinds for one pair take 1/16.5 + 1/15.4 seconds.
PUBLIC_BOTH_LABELS_PAIRS_PER_S = 1.0 / (1.0 / 16.5 + 1.0 / 15.4)
ROLLOUTS_TARGET_S = 10.0


def _rollouts_bench(quick: bool) -> dict[str, Any]:
    """Wall time of nop.rollouts(n) on 1 and all threads, in a fresh process each
    (so that peak memory is the run's own), both label kinds at once."""
    import os
    import subprocess
    import sys

    n = 2000 if quick else 20000
    code = (
        "import json, resource, time, nop\n"
        "t = time.perf_counter(); ds = nop.rollouts(n={n}, threads={threads}, progress=False); wall = time.perf_counter() - t\n"
        "size = sum(getattr(ds, a).nbytes for a in ('measurement', 'input_history', 'prediction', 'horizon', 'reference', 'time', 'rollout'))\n"
        "print(json.dumps({{'wall_s': wall, 'array_bytes': size, 'max_rss_bytes': resource.getrusage(resource.RUSAGE_SELF).ru_maxrss * 1024}}))\n"
    )
    base_rss = json.loads(subprocess.run([sys.executable, "-c", "import json, resource, nop; print(json.dumps(resource.getrusage(resource.RUSAGE_SELF).ru_maxrss * 1024))"], capture_output=True, text=True, check=True).stdout)
    runs = {}
    for threads in sorted({1, os.cpu_count() or 1}):
        out = subprocess.run([sys.executable, "-c", code.format(n=n, threads=threads)], capture_output=True, text=True, check=True)
        runs[threads] = json.loads(out.stdout.strip().splitlines()[-1])
    best = runs[max(runs)]
    return {
        "n": n,
        "runs": {str(k): v for k, v in runs.items()},
        "pairs_per_s": n / best["wall_s"],
        "scaling": runs[min(runs)]["wall_s"] / best["wall_s"],
        "memory_ratio": (best["max_rss_bytes"] - base_rss) / best["array_bytes"],
        "speedup_vs_public": n / best["wall_s"] / PUBLIC_BOTH_LABELS_PAIRS_PER_S,
        "target_s": ROLLOUTS_TARGET_S if n == 20000 else None,
    }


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
    ro = result.get("rollouts")
    if ro:
        lines.append("")
        lines.append(f"rollouts n={ro['n']} (both label kinds):")
        for threads, r in ro["runs"].items():
            lines.append(f"  {threads} thread(s): {r['wall_s']:.2f} s, {ro['n'] / r['wall_s']:,.0f} pairs/s")
        target = f" (target ≤ {ro['target_s']:.0f} s)" if ro["target_s"] else ""
        lines.append(
            f"  scaling 1 → {max(int(k) for k in ro['runs'])} threads: {ro['scaling']:.2f}×; peak memory above an idle interpreter "
            f"{ro['memory_ratio']:.2f}× the arrays; {ro['speedup_vs_public']:.0f}× the public code's throughput{target}"
        )
    p = result["provenance"]
    lines.append("")
    lines.append(f"dynamics, predictors and closed loop on one core; {p['cpu']}, nop {p['nop_version']} ({p['git_commit'] or 'no git'})")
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
