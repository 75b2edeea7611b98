"""MuJoCo against nop, all in one run (issue 25's closing figures): `nop.studies.mujoco_report`
(flags → `MujocoReportOptions`; its docstring says what is measured).

    python scripts/mujoco_report.py [--out mujoco_report.json] [--quick]
"""

from __future__ import annotations

import argparse
import dataclasses
import sys
from pathlib import Path

import nop
from nop.studies.mujoco_report import QUICK, MujocoReportOptions, run


def main(argv: list[str] | None = None) -> int:
    d = MujocoReportOptions()
    parser = argparse.ArgumentParser(description=nop.studies.mujoco_report.__doc__.splitlines()[0])
    parser.add_argument("--out", type=Path, default=d.out)
    parser.add_argument("--quick", action="store_true", help="fewer states, shorter runs, 16 arms × 300 steps")
    a = parser.parse_args(argv)
    try:
        run(dataclasses.replace(d, out=a.out, **(QUICK if a.quick else {})))
    except nop.NopError as e:
        print(f"mujoco_report.py: error: {e}", file=sys.stderr)
        return 2
    return 0


if __name__ == "__main__":
    sys.exit(main())
