#!/usr/bin/env python
"""How much of the exact predictor's error is measurement noise, and how the noise is amplified.

    python scripts/noise_sensitivity.py                # the paper's run (20 s), 3 seeds, σ = 0.005
    python scripts/noise_sensitivity.py --quick        # 2 s, one seed (a few seconds)
    python scripts/noise_sensitivity.py --sigma 0.01 --seeds 5 --duration 10

The numerical predictor is exact for exact measurements (its noise-free error
is round-off), so in a closed loop with measurement noise σ on q and q̇ its
prediction error Ẑ(t) − X(t + D) is the noise carried over the delay D by the
open-loop dynamics. For a noise n ~ N(0, σ²I) and the predictor's Jacobian J
with respect to the measurement, E‖J n‖² = σ²‖J‖_F²: the RMS state prediction
error divided by σ measures ‖J‖_F (RMS over the run). This script runs the
same loop (same seed, schedule and reference) with no noise, noise on q only,
on q̇ only, on both, and on both at 2σ (the error should double: the map is
linear at this scale), all through `nop.simulate`, and prints per condition
the RMS position (the paper's panel d) and full-state prediction errors and
their ratio to σ.

The measurement schedule is `nop.simulate`'s default (the paper's gaps), or
uniform with --uniform H.
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

import numpy as np

import nop


def parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument(
        "--sigma",
        type=float,
        default=nop.Config().noise_std_q,
        help=f"measurement noise σ on q (rad) and q̇ (rad/s), as in the paper (default {nop.Config().noise_std_q:g})",
    )
    p.add_argument("--duration", type=float, default=None, help="simulated seconds (default: nop.Config's, the paper's 20 s)")
    p.add_argument("--seeds", type=int, default=3, help="seeds per condition (default 3)")
    p.add_argument("--predictor", default="numerical", choices=("numerical", "picard"), help="a classical predictor (default numerical)")
    p.add_argument("--uniform", type=float, default=None, metavar="H", help="sample every H seconds instead of the default schedule")
    p.add_argument("--quick", action="store_true", help="2 s and one seed")
    p.add_argument("--json", default=None, metavar="PATH", help="also write the results as JSON")
    return p


def conditions(sigma: float) -> list[tuple[str, tuple[float, float]]]:
    """(name, (σ_q, σ_q̇)) of every run."""
    return [
        ("no noise", (0.0, 0.0)),
        ("q only", (sigma, 0.0)),
        ("q̇ only", (0.0, sigma)),
        ("q and q̇", (sigma, sigma)),
        ("q and q̇, 2σ", (2 * sigma, 2 * sigma)),
    ]


def measure(args: argparse.Namespace) -> dict:
    config = nop.Config() if args.duration is None else nop.Config(duration=args.duration)
    sampling = None if args.uniform is None else nop.Sampling.uniform(args.uniform)
    rows = []
    schedule = None
    for name, noise in conditions(args.sigma):
        runs = [
            nop.simulate(config=config, predictor=args.predictor, sampling=sampling, noise_std=noise, seed=seed)
            for seed in range(args.seeds)
        ]
        schedule = runs[0].sampling.to_dict()
        # RMS over all runs: the mean of the squared errors, pooled.
        pos = float(np.sqrt(np.mean(np.concatenate([r.position_prediction_error for r in runs]) ** 2)))
        state = float(np.sqrt(np.mean(np.concatenate([r.state_prediction_error for r in runs]) ** 2)))
        track = float(np.sqrt(np.mean([r.metrics()["rms_tracking_error"] ** 2 for r in runs])))
        scale = max(noise)
        rows.append(
            {
                "condition": name,
                "noise_std": list(noise),
                "rms_position_prediction_error": pos,
                "rms_state_prediction_error": state,
                "rms_tracking_error": track,
                "state_error_per_sigma": state / scale if scale else None,
            }
        )
    by = {r["condition"]: r for r in rows}
    linearity = by["q and q̇, 2σ"]["rms_state_prediction_error"] / by["q and q̇"]["rms_state_prediction_error"]
    return {
        "predictor": args.predictor,
        "sigma": args.sigma,
        "seeds": args.seeds,
        "config": config.to_dict(),
        "sampling": schedule,
        "rows": rows,
        "linearity_2sigma_over_sigma": linearity,
    }


def format_table(result: dict) -> str:
    lines = [
        f"{result['predictor']} predictor, D = {result['config']['delay']:g} s, "
        f"{result['config']['duration']:g} s × {result['seeds']} seed(s), "
        f"sampling {json.dumps(result['sampling'])}",
        "",
        "| noise | σ_q, σ_q̇ | RMS position prediction error | RMS state prediction error "
        "| state error / σ (≈ ‖J‖_F) | RMS tracking error |",
        "| --- | --- | --- | --- | --- | --- |",
    ]
    for r in result["rows"]:
        per = "" if r["state_error_per_sigma"] is None else f"{r['state_error_per_sigma']:.1f}"
        lines.append(
            f"| {r['condition']} | {r['noise_std'][0]:g}, {r['noise_std'][1]:g} | {r['rms_position_prediction_error']:.3g} | "
            f"{r['rms_state_prediction_error']:.3g} | {per} | {r['rms_tracking_error']:.4g} |"
        )
    lines.append("")
    lines.append(
        f"doubling σ multiplies the state prediction error by {result['linearity_2sigma_over_sigma']:.3f} (2 for a linear response)"
    )
    return "\n".join(lines)


def main(argv: list[str] | None = None) -> int:
    args = parser().parse_args(argv)
    if args.quick:
        args.duration, args.seeds = 2.0, 1
    if not args.sigma > 0 or args.seeds < 1:
        raise SystemExit("noise_sensitivity.py: --sigma must be > 0 and --seeds ≥ 1")
    result = measure(args)
    print(format_table(result))
    if args.json:
        Path(args.json).write_text(json.dumps(result, indent=2) + "\n")
        print(f"wrote {args.json}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
