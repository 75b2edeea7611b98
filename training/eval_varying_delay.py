#!/usr/bin/env python
"""The closed loop under a time-varying delay, a delay-input P̂ against the exact numerical
predictor: `nop.studies.varying_delay` (flags → `VaryingDelayOptions`). With ``--estimated``,
constant true delays the loop is not told, the P̂ and the numerical predictor each driven by
the online estimate (flags → `EstimatedDelayOptions`).

    python training/eval_varying_delay.py --model out/varying/xarm6_case2_varying.onnx
    python training/eval_varying_delay.py --model out/varying/xarm6_case2_varying.onnx --estimated
"""

from __future__ import annotations

import argparse
import dataclasses
import sys
from pathlib import Path

import nop
from nop.studies.varying_delay import EstimatedDelayOptions, VaryingDelayOptions, run, run_estimated


def main(argv: list[str] | None = None) -> int:
    d, e = VaryingDelayOptions(model=Path()), EstimatedDelayOptions(model=Path())
    p = argparse.ArgumentParser(description=nop.studies.varying_delay.__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--model", required=True, help="a delay-input P̂ (.onnx with its card)")
    p.add_argument("--seeds", type=int, nargs="+", default=list(d.seeds))
    p.add_argument("--amplitude", type=float, default=d.amplitude, help="sinusoid amplitude a, s (default: the card's)")
    p.add_argument("--frequency", type=float, default=d.frequency, help="sinusoid frequency ω, rad/s (default: the card's)")
    p.add_argument("--noise-std", type=float, default=d.noise_std, help="measurement noise σ (default 0.005, the published figure)")
    p.add_argument("--skip", type=float, default=None, help=f"RMS over t ≥ skip, s (default {d.skip}, with --estimated {e.skip})")
    p.add_argument("--out", default=None, help=f"the JSON record (default {d.out}, with --estimated {e.out})")
    p.add_argument("--estimated", action="store_true", help="constant true delays, not told: P̂ and the numerical predictor on the estimate")
    p.add_argument("--truths", type=float, nargs="+", default=list(e.truths), help="with --estimated: the true delays, s")
    a = p.parse_args(argv)
    try:
        if a.estimated:
            skip = e.skip if a.skip is None else a.skip
            estimated = EstimatedDelayOptions(Path(a.model), tuple(a.truths), tuple(a.seeds), noise_std=a.noise_std, skip=skip)
            run_estimated(dataclasses.replace(estimated, out=Path(a.out or e.out)))
            return 0
        options = VaryingDelayOptions(
            Path(a.model), tuple(a.seeds), a.amplitude, a.frequency, a.noise_std, d.skip if a.skip is None else a.skip, Path(a.out or d.out)
        )
        run(options)
    except nop.NopError as e:
        print(f"eval_varying_delay.py: error: {e}", file=sys.stderr)
        return 2
    return 0


if __name__ == "__main__":
    sys.exit(main())
