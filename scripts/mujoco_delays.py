"""An unknown delay on the MuJoCo plant (issue 39 item 4): `nop.studies.mujoco_delays` (flags →
`MujocoDelaysOptions`; its docstring says what is measured).

    python scripts/mujoco_delays.py [--out mujoco_delays.json] [--quick] [--jobs 2]
"""

from __future__ import annotations

import argparse
import dataclasses
import sys
from pathlib import Path

import nop
from nop.studies.mujoco_delays import QUICK, MujocoDelaysOptions, run


def main(argv: list[str] | None = None) -> int:
    d = MujocoDelaysOptions()
    parser = argparse.ArgumentParser(description=nop.studies.mujoco_delays.__doc__.splitlines()[0])
    parser.add_argument("--out", type=Path, default=d.out)
    parser.add_argument("--quick", action="store_true", help="two delays, one seed, 6 s")
    parser.add_argument("--jobs", type=int, default=d.jobs)
    a = parser.parse_args(argv)
    options = dataclasses.replace(d, out=a.out, jobs=a.jobs, **(QUICK if a.quick else {}))
    try:
        run(options)
    except nop.NopError as e:
        print(f"mujoco_delays.py: error: {e}", file=sys.stderr)
        return 2
    return 0


if __name__ == "__main__":
    sys.exit(main())
