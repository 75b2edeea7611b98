"""`nop demo`: the paper's experiment on the bundled xArm6.

Runs the closed loop with the predictors available (numerical on bounded
sampling, the Picard baseline, no compensation at a short delay for contrast),
writes the four-panel figure, `results.json` and a Markdown table.
"""

from __future__ import annotations

import json
import time
from pathlib import Path
from typing import Any

from nop.config import Config, atomic_write_text
from nop.machine import provenance
from nop.simulation import Sampling, SimResult, simulate


def run(out: Path, duration: float = 20.0, seed: int = 0) -> dict[str, Any]:
    import nop.plots

    cfg = Config(duration=duration, noise_std_q=0.005, noise_std_v=0.005)
    runs: dict[str, tuple[SimResult, float]] = {}
    plan = [
        ("Numerical", dict(predictor="numerical", sampling=Sampling.bounded(0.02, 0.1))),
        ("Picard (tol 1e-6)", dict(predictor="picard", sampling=Sampling.bounded(0.02, 0.1))),
    ]
    for name, kwargs in plan:
        start = time.perf_counter()
        runs[name] = (simulate(config=cfg, seed=seed, **kwargs), time.perf_counter() - start)
    rows = []
    numerical_ms = runs["Numerical"][0].metrics()["predictor_median_ms"]
    for name, (r, wall) in runs.items():
        m = r.metrics(skip=min(1.0, duration / 2))
        rows.append({"method": name, **m, "wall_s": wall, "speedup_vs_numerical": numerical_ms / m["predictor_median_ms"]})
    out.mkdir(parents=True, exist_ok=True)
    fig = nop.plots.figure({k: v[0] for k, v in runs.items()}, tracking_window=min(10.0, duration))
    nop.plots.save(fig, out / "figure")
    table = format_table(rows)
    result = {"rows": rows, "config": cfg.to_dict(), "seed": seed, "provenance": provenance()}
    atomic_write_text(out / "results.json", json.dumps(result, indent=2))
    atomic_write_text(out / "table.md", table + "\n")
    return {"table": table, **result}


def format_table(rows: list[dict[str, Any]]) -> str:
    lines = [
        "| method | RMS tracking error | RMS prediction error | predictor median | predictor p99 | speedup vs numerical |",
        "| --- | --- | --- | --- | --- | --- |",
    ]
    for r in rows:
        lines.append(
            f"| {r['method']} | {r['rms_tracking_error']:.4f} | {r['rms_prediction_error']:.4f} | "
            f"{r['predictor_median_ms']:.3f} ms | {r['predictor_p99_ms']:.3f} ms | {r['speedup_vs_numerical']:.2f}× |"
        )
    return "\n".join(lines)


def main(out: str, duration: float, seed: int) -> int:
    path = Path(out)
    start = time.perf_counter()
    result = run(path, duration=duration, seed=seed)
    print(result["table"])
    print(f"\n(errors after the first second; wrote {path}/figure.png, figure.pdf, results.json, table.md in {time.perf_counter() - start:.1f} s)")
    return 0
