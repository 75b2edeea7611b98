"""Type stubs of the compiled extension `nop._core`."""

from collections.abc import Sequence
from os import PathLike

import numpy as np
import numpy.typing as npt

__version__: str

ArrayLike = npt.ArrayLike
F64 = npt.NDArray[np.float64]

class Robot:
    """An immutable robot model with its rigid-body dynamics.

    Every dynamics method takes one state, arrays of shape ``(nv,)``, or a batch,
    arrays of shape ``(N, nv)`` computed in parallel with the GIL released.
    """

    @staticmethod
    def xarm6() -> Robot:
        """The bundled UFactory xArm6 (6 revolute joints)."""
    @staticmethod
    def from_urdf(path: str | PathLike[str]) -> Robot:
        """Load a URDF file. Raises ``UrdfError`` naming the joint or link at fault."""
    @staticmethod
    def from_urdf_string(text: str) -> Robot:
        """Load a URDF description from a string."""
    @property
    def name(self) -> str: ...
    @property
    def nq(self) -> int:
        """Number of position coordinates (equals ``nv``)."""
    @property
    def nv(self) -> int:
        """Number of velocity coordinates, one per movable joint."""
    @property
    def joint_names(self) -> list[str]:
        """Movable joint names in coordinate order (depth-first over the tree)."""
    @property
    def effort_limits(self) -> F64:
        """URDF effort limits, N·m or N, shape (nv,)."""
    @property
    def velocity_limits(self) -> F64:
        """URDF velocity limits, rad/s or m/s, shape (nv,)."""
    @property
    def position_limits(self) -> F64:
        """Position limits (lower, upper), shape (nv, 2); ±inf for continuous joints."""
    @property
    def gravity_vector(self) -> F64:
        """Gravity in the world frame, m/s², shape (3,)."""
    def rnea(self, q: ArrayLike, v: ArrayLike, a: ArrayLike) -> F64:
        """Inverse dynamics τ = M(q)q̈ + C(q, q̇)q̇ + G(q); (nv,) or (N, nv)."""
    def aba(self, q: ArrayLike, v: ArrayLike, tau: ArrayLike) -> F64:
        """Forward dynamics q̈ = M(q)⁻¹(τ − C(q, q̇)q̇ − G(q)); (nv,) or (N, nv)."""
    def crba(self, q: ArrayLike) -> F64:
        """Joint-space mass matrix M(q); (nv, nv) or (N, nv, nv)."""
    def nonlinear_effects(self, q: ArrayLike, v: ArrayLike) -> F64:
        """C(q, q̇)q̇ + G(q); (nv,) or (N, nv)."""
    def gravity(self, q: ArrayLike) -> F64:
        """Generalised gravity G(q); (nv,) or (N, nv)."""
    def forward_dynamics(self, q: ArrayLike, v: ArrayLike, tau: ArrayLike) -> F64:
        """The plant's q̈ = ABA(q, q̇, τ − τ_f(q̇)) with the joint friction of ``with_joint_friction``; ``aba`` without it."""
    def with_payload(self, mass: float, com: Sequence[float] = ..., inertia: Sequence[Sequence[float]] | None = None, link: str | None = None) -> Robot:
        """A copy with a payload (kg, centre m and inertia kg·m² in the link's URDF frame) on ``link`` (default the last body)."""
    def with_scaled_inertias(self, scale: float | Sequence[float]) -> Robot:
        """A copy with link masses and rotational inertias scaled (one factor, or one per body)."""
    def with_joint_friction(self, damping: float | Sequence[float] | None = None, friction: float | Sequence[float] | None = None, velocity: float = 0.1) -> Robot:
        """A copy whose plant ODE applies b q̇ + F_c tanh(q̇ / velocity); None takes the URDF's ``<dynamics>``."""
    def stable_substeps(self, dt: float) -> int:
        """Plant RK4 sub-steps per step that keep its joint friction stable (``Config.plant_substeps``)."""
    @property
    def modifications(self) -> list[str]:
        """Changes from the description, one JSON object each."""
    @property
    def damping(self) -> list[float]:
        """Viscous damping per joint, N·m·s/rad."""
    @property
    def friction(self) -> list[float]:
        """Coulomb friction per joint, N·m."""

class Sampling:
    """When measurements arrive; the first one is always at t = 0."""

    @staticmethod
    def uniform(h: float) -> Sampling:
        """A measurement every ``h`` seconds (a whole multiple of dt)."""
    @staticmethod
    def bounded(h_min: float, h_max: float) -> Sampling:
        """Gaps drawn uniformly among the whole steps in [h_min, h_max] seconds."""
    @staticmethod
    def dropout(base: Sampling, p: float) -> Sampling:
        """``base`` with each measurement after t = 0 lost with probability ``p`` ∈ [0, 1)."""
    @staticmethod
    def at(times: list[float]) -> Sampling:
        """Measurements at explicit, increasing times in seconds (t = 0 is added)."""
    def to_json(self) -> str: ...
    def __eq__(self, other: object) -> bool: ...

def default_config_json() -> str:
    """The Rust core's default closed-loop configuration, as JSON."""

def validate_config(robot: Robot, config_json: str) -> str:
    """Validate a configuration for ``robot``; raises ``ConfigError`` naming the field."""

def simulate(
    robot: Robot,
    config_json: str,
    predictor: str,
    sampling: Sampling,
    seed: int,
    reference: tuple[ArrayLike, ArrayLike, ArrayLike] | None = None,
    onnx: str | None = None,
    threads: int = 1,
    library: str | None = None,
    model_robot: Robot | None = None,
) -> dict[str, object]:
    """One closed loop; use ``nop.simulate`` instead. ``onnx`` (the model file),
    ``threads`` and ``library`` (libonnxruntime.so) serve "case1"/"case2"."""

def time_dynamics(robot: Robot, name: str, samples: int, inner: int) -> F64:
    """Seconds per call of ``rnea``/``aba``/``crba``/... (``samples`` means over ``inner`` calls)."""

def time_predictor(
    robot: Robot,
    config_json: str,
    predictor: str,
    samples: int,
    onnx: str | None = None,
    threads: int = 1,
    library: str | None = None,
) -> F64:
    """Seconds per predictor evaluation at a realistic operating point."""

def predict_pairs(
    robot: Robot,
    config_json: str,
    predictor: str,
    measurement: npt.ArrayLike,
    input_history: npt.ArrayLike,
    onnx: str | None = None,
    threads: int = 1,
    library: str | None = None,
    max_seconds: float | None = None,
) -> dict[str, F64]:
    """Run a predictor (not case 1) on pairs, one at a time: measurement (B, 2nv),
    input_history (B·N, nv) → {"prediction" (B', 2nv), "seconds" (B',),
    "dynamics_calls" (B',)}; stops after ``max_seconds`` of evaluation (B' ≤ B)."""

def runtime_info(library: str | None = None) -> dict[str, str]:
    """Load ONNX Runtime once per process (``library``, else ORT_DYLIB_PATH, else
    found automatically); returns ``{"library": path, "version": "1.x.y"}``.
    Raises ``RuntimeLibraryError`` when it is missing or older than 1.22."""

class Operator:
    """An exported operator in nop-core's own ONNX Runtime session (as in the loop).

    Loading checks the card beside the file (format, sha256 of the .onnx, and
    the graph's input/output names and shapes); raises ``ModelError``.
    """

    def __init__(self, model: str, threads: int = 1, library: str | None = None) -> None: ...
    @property
    def case(self) -> int:
        """1 (M̂, trajectory) or 2 (P̂, prediction)."""
    @property
    def path(self) -> str: ...
    @property
    def threads(self) -> int: ...
    @property
    def delay_steps(self) -> int:
        """N, rows of the input history."""
    @property
    def horizon_points(self) -> int:
        """H + 1, points of the case-1 trajectory."""
    def evaluate(self, measurement: ArrayLike, input_history: ArrayLike, reference: ArrayLike | None = None) -> F64:
        """measurement (2nv,), input_history (N, nv), reference (H+1, 3nv) for case 1 →
        (2nv,) for case 2, (H+1, 2nv) for case 1."""
    def time(self, samples: int = 1000, warmup: int = 100) -> F64:
        """Seconds per evaluation, ``samples`` timings after ``warmup`` calls."""

def default_rollout_options_json() -> str:
    """The Rust core's default dataset options, as JSON."""

def rollouts(
    robot: Robot,
    config_json: str,
    options_json: str,
    seed: int,
    threads: int | None = None,
    float32: bool = False,
    progress: object | None = None,
    plant: Robot | None = None,
) -> dict[str, object]:
    """Generate training pairs; use ``nop.rollouts`` instead."""

def _panic_in_worker() -> None:
    """Test probe: a panic in a worker thread, raised as ``NopError``."""

def label_pair(robot: Robot, config_json: str, measurement: ArrayLike, input_history: ArrayLike, reference: ArrayLike) -> tuple[F64, F64]:
    """Recompute (prediction (2nv,), horizon (H+1, 2nv)) for one pair."""
