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
    args = parser.parse_args(argv)
    import nop

    try:
        return args.func(args)
    except nop.NopError as e:
        print(f"nop: error: {e}", file=sys.stderr)
        return 2


if __name__ == "__main__":
    sys.exit(main())
