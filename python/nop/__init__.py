"""nop: delay-compensating predictor feedback with neural operators.

Quick start::

    import nop
    robot = nop.Robot.xarm6()
    tau = robot.rnea(q, v, a)        # inverse dynamics, (nv,) or (N, nv)
    ddq = robot.aba(q, v, tau)       # forward dynamics
    M = robot.crba(q)                # mass matrix

Every error nop raises derives from :class:`nop.NopError`.
"""

from __future__ import annotations

import os as _os

from nop import _core
from nop._core import (
    DELAY_PADDING,
    Compensator,
    ModelCard,
    Operator,
    Robot,
    Sampling,
    Unicycle,
    __version__,
    describe_adaptation_options,
    describe_delay_options,
    library_path,
    runtime_info,
)
from nop.config import Config
from nop.dataset import Dataset, RolloutOptions, ShardedDataset, rollouts
from nop.errors import (
    ConfigError,
    DivergenceError,
    InputError,
    ModelError,
    NopError,
    NopIOError,
    RuntimeLibraryError,
    ShapeError,
    UrdfError,
)
from nop.simulation import PREDICTORS, SYSTEM_PREDICTORS, SimResult, simulate

# The bundled models ship in the package (python/nop/models): the core's predictor registry finds them there.
_core._set_models_dir(_os.path.join(_os.path.dirname(__file__), "models"))

__all__ = [
    "Robot",
    "Unicycle",
    "Sampling",
    "Config",
    "RolloutOptions",
    "SimResult",
    "simulate",
    "describe_adaptation_options",
    "describe_delay_options",
    "Compensator",
    "PREDICTORS",
    "SYSTEM_PREDICTORS",
    "Dataset",
    "ShardedDataset",
    "rollouts",
    "Operator",
    "ModelCard",
    "runtime_info",
    "library_path",
    "DELAY_PADDING",
    "__version__",
    "NopError",
    "UrdfError",
    "ShapeError",
    "InputError",
    "ConfigError",
    "DivergenceError",
    "NopIOError",
    "RuntimeLibraryError",
    "ModelError",
]
