#!/usr/bin/env python
"""The closed loop under a time-varying delay, a delay-input P̂ against the exact numerical
predictor: `nop.studies.varying_delay` (flags → `VaryingDelayOptions`).

    python training/eval_varying_delay.py --model out/varying/xarm6_case2_varying.onnx
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

import nop
from nop.studies.varying_delay import VaryingDelayOptions, run


def main(argv: list[str] | None = None) -> int:
    d = VaryingDelayOptions(model=Path())
    p = argparse.ArgumentParser(description=nop.studies.varying_delay.__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--model", required=True, help="a delay-input P̂ (.onnx with its card)")
    p.add_argument("--seeds", type=int, nargs="+", default=list(d.seeds))
    p.add_argument("--amplitude", type=float, default=d.amplitude, help="sinusoid amplitude a, s (default: the card's)")
    p.add_argument("--frequency", type=float, default=d.frequency, help="sinusoid frequency ω, rad/s (default: the card's)")
    p.add_argument("--noise-std", type=float, default=d.noise_std, help="measurement noise σ (default 0.005, the published figure)")
    p.add_argument("--skip", type=float, default=d.skip, help="RMS over t ≥ skip, s")
    p.add_argument("--out", default=str(d.out))
    a = p.parse_args(argv)
    options = VaryingDelayOptions(Path(a.model), tuple(a.seeds), a.amplitude, a.frequency, a.noise_std, a.skip, Path(a.out))
    try:
        run(options)
    except nop.NopError as e:
        print(f"eval_varying_delay.py: error: {e}", file=sys.stderr)
        return 2
    return 0


if __name__ == "__main__":
    sys.exit(main())
