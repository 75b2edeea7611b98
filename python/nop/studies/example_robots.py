"""The robots of the `example-robot-data` package (PyPI) that the MuJoCo studies run on, found
in the installed package (the test extra has it), never copied into the repository."""

from __future__ import annotations

import importlib.metadata
from pathlib import Path

from nop.errors import io_error

UR5 = "ur_description/urdf/ur5_robot.urdf"
"""The UR5's description inside example-robot-data."""


def example_robot(suffix: str) -> Path:
    """The file of example-robot-data whose path ends with `suffix`; a ``NopIOError`` saying what
    is missing when the package is not installed or has no such file."""
    try:
        dist = importlib.metadata.distribution("example-robot-data")
    except importlib.metadata.PackageNotFoundError:
        raise io_error(suffix, "example-robot-data is not installed (pip install example-robot-data; the test extra has it)") from None
    found = [Path(str(dist.locate_file(f))) for f in dist.files or [] if str(f).endswith(suffix)]
    if not found:
        raise io_error(suffix, f"example-robot-data {dist.version} has no such file")
    return found[0]
