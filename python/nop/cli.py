"""The `nop` command line."""

from __future__ import annotations

import argparse
import sys

import numpy as np


def _info(args: argparse.Namespace) -> int:
    import nop

    robot = nop.Robot.from_urdf(args.urdf) if args.urdf else nop.Robot.xarm6()
    print(f"nop {nop.__version__}: {robot!r}")
    q = np.zeros(robot.nv)
    print("gravity torques at q = 0 (N·m):", np.array2string(robot.gravity(q), precision=4))
    print("mass matrix diagonal at q = 0 (kg·m²):", np.array2string(np.diag(robot.crba(q)), precision=4))
    return 0


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog="nop", description="Delay-compensating predictor feedback with neural operators.")
    sub = parser.add_subparsers(dest="command", required=True)
    info = sub.add_parser("info", help="print the dynamics of a robot (default: the bundled xArm6)")
    info.add_argument("--urdf", help="a URDF file instead of the bundled xArm6")
    info.set_defaults(func=_info)
    demo = sub.add_parser("demo", help="run the paper's experiment on the bundled xArm6 and write figure, results and table")
    demo.add_argument("--out", default="out/demo", help="output folder (default out/demo)")
    demo.add_argument("--duration", type=float, default=20.0, help="simulated seconds (default 20)")
    demo.add_argument("--seed", type=int, default=0)
    demo.set_defaults(func=lambda a: __import__("nop.demo", fromlist=["main"]).main(a.out, a.duration, a.seed))
    bench = sub.add_parser("bench", help="latency of dynamics, predictors and the closed loop, with ratios")
    bench.add_argument("--out", default=None, help="folder for bench.json and bench.md")
    bench.add_argument("--quick", action="store_true", help="fewer repetitions")
    bench.set_defaults(func=lambda a: __import__("nop.bench", fromlist=["main"]).main(a.out, a.quick))
    args = parser.parse_args(argv)
    import nop

    try:
        return args.func(args)
    except nop.NopError as e:
        print(f"nop: error: {e}", file=sys.stderr)
        return 2


if __name__ == "__main__":
    sys.exit(main())
