#!/usr/bin/env python
"""The closed loop under a time-varying delay: a delay-input P̂ against the exact numerical
predictor, same delay, seeds, schedule and noise (the paper's setting otherwise:
`nop.simulate` defaults, measurement noise σ = 0.005, `Sampling.paper()`, 20 s).

    python training/eval_varying_delay.py --model out/varying/xarm6_case2_varying.onnx

The delay variation is the model card's (`delay_input.variation`) unless --amplitude and
--frequency say otherwise. Prints, and writes to --out as JSON, each seed's RMS tracking
error (t ≥ 1 s) and position prediction error for both predictors, their ratio, a
divergence if any, the card's test z-scored MSE, and the machine and commit."""

from __future__ import annotations

import argparse
import json
import sys
import time
from pathlib import Path

import nop
from nop.config import atomic_write_bytes
from nop.machine import provenance


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--model", required=True, help="a delay-input P̂ (.onnx with its card)")
    p.add_argument("--seeds", type=int, nargs="+", default=[0, 1, 2])
    p.add_argument("--amplitude", type=float, default=None, help="sinusoid amplitude a, s (default: the card's)")
    p.add_argument("--frequency", type=float, default=None, help="sinusoid frequency ω, rad/s (default: the card's)")
    p.add_argument("--noise-std", type=float, default=0.005, help="measurement noise σ (default 0.005, the published figure)")
    p.add_argument("--skip", type=float, default=1.0, help="RMS over t ≥ skip, s")
    p.add_argument("--out", default="out/varying/closed_loop.json")
    args = p.parse_args(argv)
    card = nop.ModelCard.load(args.model)
    if card.delay_input is None:
        raise SystemExit(f"eval_varying_delay.py: {args.model} is not a delay-input P̂ (its card has no delay_input)")
    variation = dict(card.delay_input["variation"])
    if args.amplitude is not None:
        variation["amplitude"] = args.amplitude
    if args.frequency is not None:
        variation["frequency"] = args.frequency
    config = nop.Config(delay=card.delay, delay_variation=variation)
    rows = []
    for seed in args.seeds:
        row: dict = {"seed": seed}
        for predictor in ("numerical", "case2"):
            t0 = time.perf_counter()
            try:
                r = nop.simulate(
                    predictor=predictor,
                    model=args.model if predictor == "case2" else None,
                    config=config,
                    sampling=nop.Sampling.paper(),
                    noise_std=args.noise_std,
                    seed=seed,
                )
                m = r.metrics(skip=args.skip)
                row[predictor] = {k: m[k] for k in ("rms_tracking_error", "rms_position_prediction_error", "predictor_median_ms")}
            except nop.DivergenceError as e:
                row[predictor] = {"diverged": str(e)}
            row[predictor]["wall_seconds"] = time.perf_counter() - t0
        if "rms_tracking_error" in row["case2"]:
            row["tracking_ratio"] = row["case2"]["rms_tracking_error"] / row["numerical"]["rms_tracking_error"]
        rows.append(row)
        print(json.dumps(row), flush=True)
    ratios = [r["tracking_ratio"] for r in rows if "tracking_ratio" in r]
    result = {
        "model": str(args.model),
        "delay": card.delay,
        "delay_variation": variation,
        "noise_std": args.noise_std,
        "sampling": "Sampling.paper()",
        "skip_s": args.skip,
        "seeds": rows,
        "tracking_ratio_max": max(ratios) if len(ratios) == len(rows) else None,
        "diverged": len(rows) - len(ratios),
        "model_metrics": card.to_dict().get("metrics"),
        "provenance": provenance(),
    }
    out = Path(args.out)
    out.parent.mkdir(parents=True, exist_ok=True)
    atomic_write_bytes(out, (json.dumps(result, indent=2) + "\n").encode())
    print(f"tracking RMS ratio P̂ / numerical: {', '.join(f'{x:.3f}' for x in ratios)}; diverged {result['diverged']}; wrote {out}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
