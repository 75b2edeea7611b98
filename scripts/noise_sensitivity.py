#!/usr/bin/env python
"""How much of the exact predictor's error is measurement noise, and how the noise is amplified:
`nop.studies.noise_sensitivity` (flags → `NoiseSensitivityOptions`).

    python scripts/noise_sensitivity.py                # the paper's run (20 s), 3 seeds, σ = 0.005
    python scripts/noise_sensitivity.py --quick        # 2 s, one seed (a few seconds)
    python scripts/noise_sensitivity.py --sigma 0.01 --seeds 5 --duration 10
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

import nop
from nop.studies.noise_sensitivity import PREDICTORS, NoiseSensitivityOptions, run


def parser() -> argparse.ArgumentParser:
    d = NoiseSensitivityOptions()
    p = argparse.ArgumentParser(description=nop.studies.noise_sensitivity.__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument(
        "--sigma", type=float, default=d.sigma, help=f"measurement noise σ on q (rad) and q̇ (rad/s), as in the paper (default {d.sigma:g})"
    )
    p.add_argument("--duration", type=float, default=d.duration, help="simulated seconds (default: nop.Config's, the paper's 20 s)")
    p.add_argument("--seeds", type=int, default=d.seeds, help=f"seeds per condition (default {d.seeds})")
    p.add_argument("--predictor", default=d.predictor, choices=PREDICTORS, help=f"a classical predictor (default {d.predictor})")
    p.add_argument("--uniform", type=float, default=d.uniform, metavar="H", help="sample every H seconds instead of the default schedule")
    p.add_argument("--quick", action="store_true", help="2 s and one seed")
    p.add_argument("--json", default=None, metavar="PATH", help="also write the results as JSON")
    return p


def main(argv: list[str] | None = None) -> int:
    a = parser().parse_args(argv)
    if a.quick:
        a.duration, a.seeds = 2.0, 1
    options = NoiseSensitivityOptions(a.sigma, a.duration, a.seeds, a.predictor, a.uniform, None if a.json is None else Path(a.json))
    try:
        result = run(options)
    except nop.NopError as e:
        print(f"noise_sensitivity.py: error: {e}", file=sys.stderr)
        return 2
    print(result.table)
    if a.json:
        print(f"wrote {a.json}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
