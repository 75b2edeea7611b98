#!/usr/bin/env python
"""Write the Franka Panda of the `example-robot-data` package (PyPI) with its two finger
joints fixed at 0, as Pinocchio's ``buildReducedModel`` locks joints: the 7-DoF arm that
the README's "Your own robot" measurement runs on. The description is read from the
installed package at run time and written where you ask, never into the repository.

    python scripts/panda_fixed_fingers.py /tmp/panda7.urdf

It stays a script: not a study but a file converter (it writes one URDF and measures nothing).
"""

from __future__ import annotations

import importlib.metadata
import sys
import xml.etree.ElementTree as ET
from pathlib import Path


def panda_urdf() -> Path:
    dist = importlib.metadata.distribution("example-robot-data")
    return next(Path(str(dist.locate_file(f))) for f in dist.files or [] if str(f).endswith("panda_description/urdf/panda.urdf"))


def fixed_fingers(text: str) -> str:
    """The finger joints (prismatic, one mimicking the other) become fixed joints at q = 0."""
    root = ET.fromstring(text)
    for joint in root.findall("joint"):
        if "finger_joint" in joint.get("name", ""):
            joint.set("type", "fixed")
            for tag in ("mimic", "limit", "axis", "dynamics"):
                for e in joint.findall(tag):
                    joint.remove(e)
    return ET.tostring(root, encoding="unicode")


def main(argv: list[str]) -> int:
    if len(argv) != 1:
        print(__doc__, file=sys.stderr)
        return 2
    Path(argv[0]).write_text(fixed_fingers(panda_urdf().read_text()))
    print(f"wrote {argv[0]} (Panda of example-robot-data {importlib.metadata.version('example-robot-data')}, fingers fixed)")
    return 0


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
