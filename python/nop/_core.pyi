"""Type stubs of the compiled extension `nop._core`."""

from collections.abc import Callable, Mapping, Sequence
from os import PathLike
from pathlib import Path
from typing import Any, ClassVar

import numpy as np
import numpy.typing as npt
from typing_extensions import Self, final

__version__: str
BUILD_PROFILE: str
"""The Cargo profile of this build: "release" (make build), "ci" (make test), "debug", ..."""

_ArrayLike = npt.ArrayLike
_F64 = npt.NDArray[np.float64]

__all__ = [
    "__version__",
    "BUILD_PROFILE",
    "Compensator",
    "VecArmEnv",
    "initial_state",
    "desired_states",
    "describe_adaptation_options",
    "describe_delay_options",
    "identify_delay",
    "identify_log",
    "DELAY_PADDING",
    "NopError",
    "UrdfError",
    "ShapeError",
    "InputError",
    "ConfigError",
    "DivergenceError",
    "NopIOError",
    "RuntimeLibraryError",
    "ModelError",
    "PREDICTORS",
    "MAX_THREADS",
    "Robot",
    "Sampling",
    "CommandRing",
    "Config",
    "RolloutOptions",
    "Unicycle",
    "SYSTEM_PREDICTORS",
    "simulate_system",
    "rollouts_system",
    "describe_system",
    "ModelCard",
    "Operator",
    "runtime_info",
    "library_path",
    "write_atomic",
    "config_error",
    "io_error",
    "shape_error",
    "simulate",
    "rollouts",
    "label_pair",
    "time_dynamics",
    "time_predictor",
    "time_predictors",
    "predict_pairs",
    "bundled_model",
    "_set_models_dir",
    "_panic_in_worker",
]

@final
class Robot:
    """An immutable robot model with its rigid-body dynamics.

    Every dynamics method takes one state, arrays of shape ``(nv,)``, or a batch,
    arrays of shape ``(N, nv)`` computed in parallel with the GIL released.
    """

    @staticmethod
    def xarm6() -> Robot:
        """The bundled UFactory xArm6 (6 revolute joints)."""
    @staticmethod
    def from_urdf(path: str | PathLike[str], locked_joints: Mapping[str, float] | None = None) -> Robot:
        """Load a URDF file. Raises ``UrdfError`` naming the joint or link at fault; a malformed
        visual, collision or material is ignored with a ``UserWarning`` (and kept in ``warnings``).
        ``locked_joints`` {name: value} holds joints fixed at a value (rad or m), as Pinocchio's
        ``buildReducedModel``; an unknown or fixed joint, or a value outside its limits, is a
        ``ConfigError`` naming the joint. A ``<mimic>`` joint is no coordinate (its position is
        multiplier · q_master + offset), as Pinocchio's ``buildModelFromUrdf(path, mimic=True)``;
        a mimic of a missing, fixed or mimic joint, or a multiplier of 0, is a ``UrdfError``."""
    @staticmethod
    def from_urdf_string(text: str, locked_joints: Mapping[str, float] | None = None) -> Robot:
        """Load a URDF description from a string (``locked_joints`` as ``from_urdf``)."""
    @property
    def locked_joints(self) -> dict[str, float]:
        """The joints held fixed at a value, {name: value}; empty when none."""
    @property
    def mimic_joints(self) -> dict[str, dict[str, Any]]:
        """The mimic joints, {name: {"joint": master, "multiplier": m, "offset": o}}, in body order; empty when none."""
    @property
    def name(self) -> str: ...
    @property
    def nq(self) -> int:
        """Number of position coordinates (equals ``nv``)."""
    @property
    def nv(self) -> int:
        """Number of velocity coordinates, one per independent movable joint (mimic joints are none)."""
    @property
    def joint_names(self) -> list[str]:
        """Independent movable joint names in coordinate order: Pinocchio's (depth-first from the root, the child
        joints of each link by name, byte order)."""
    @property
    def warnings(self) -> list[str]:
        """What the reader ignored or kept with a caveat, one sentence each naming the link or
        material: malformed appearance elements; inertias that break the triangle inequality of a
        rigid body's principal moments (the xArm6's link2 and link3), with the margin A + B − C."""
    @property
    def source(self) -> str:
        """Where the description came from: the URDF's absolute path, ``<string>`` or ``bundled:xarm6``."""
    @property
    def dynamics_hash(self) -> str:
        """sha256 of the dynamics parameters (tree, placements, inertias, gravity); model cards record it."""
    def to_wire(self) -> str:
        """This robot as text (every field, exactly), for ``Robot.from_wire`` in another process; pickling sends it."""
    @staticmethod
    def from_wire(text: str) -> Robot:
        """The robot of a ``to_wire`` text, bit for bit; a rebuilt ``dynamics_hash`` that differs is a ``ConfigError``."""
    def __reduce__(self) -> tuple[Any, tuple[str]]: ...
    @property
    def effort_limits(self) -> _F64:
        """URDF effort limits, N·m or N, shape (nv,)."""
    @property
    def velocity_limits(self) -> _F64:
        """URDF velocity limits, rad/s or m/s, shape (nv,)."""
    @property
    def position_limits(self) -> _F64:
        """Position limits (lower, upper), shape (nv, 2); ±inf for continuous joints."""
    @property
    def gravity_vector(self) -> _F64:
        """Gravity in the world frame, m/s², shape (3,)."""
    def rnea(self, q: _ArrayLike, v: _ArrayLike, a: _ArrayLike) -> _F64:
        """Inverse dynamics τ = M(q)q̈ + C(q, q̇)q̇ + G(q); (nv,) or (N, nv)."""
    def aba(self, q: _ArrayLike, v: _ArrayLike, tau: _ArrayLike) -> _F64:
        """Forward dynamics q̈ = M(q)⁻¹(τ − C(q, q̇)q̇ − G(q)); (nv,) or (N, nv)."""
    def crba(self, q: _ArrayLike) -> _F64:
        """Joint-space mass matrix M(q); (nv, nv) or (N, nv, nv)."""
    def nonlinear_effects(self, q: _ArrayLike, v: _ArrayLike) -> _F64:
        """C(q, q̇)q̇ + G(q); (nv,) or (N, nv)."""
    def gravity(self, q: _ArrayLike) -> _F64:
        """Generalised gravity G(q); (nv,) or (N, nv)."""
    def rk4_step(self, x: Sequence[float] | np.ndarray, tau: Sequence[float] | np.ndarray, dt: float) -> _F64:
        """One RK4 step of length `dt` of nop's plant from x = [q, q̇] (2nv,) with `tau` (nv,) held."""
    def forward_dynamics(self, q: _ArrayLike, v: _ArrayLike, tau: _ArrayLike) -> _F64:
        """The plant's q̈ = ABA(q, q̇, τ − τ_f(q̇)) with the joint friction of ``with_joint_friction``; ``aba`` without it."""
    def torque_limits(self, config: Config) -> _F64:
        """τ_max (nv,) N·m of ``config``'s loop: the URDF's effort limits with
        ``use_urdf_effort_limits``, else ``torque_limit`` for every joint."""
    def holding_torque(self, config: Config, q: Sequence[float] | np.ndarray) -> _F64:
        """G(q) (nv,) clipped at ``torque_limits(config)``: what nop's delay lines hold before t = 0."""
    def computed_torque(self, config: Config, z: Sequence[float] | np.ndarray, desired: Sequence[float] | np.ndarray) -> _F64:
        """nop's controller κ on z = [q, q̇] (2nv,) against desired = [q_d, q̇_d, q̈_d] (3nv,), clipped."""
    def with_payload(
        self, mass: float, com: Sequence[float] | None = None, inertia: Sequence[Sequence[float]] | None = None, link: str | None = None
    ) -> Robot:
        """A copy with a payload (kg, centre m and inertia kg·m² in the link's URDF frame) on ``link`` (default the last body)."""
    @property
    def link_names(self) -> list[str]:
        """Body i's link (the child link of joint i); one per movable joint, mimic joints included."""
    def inertial_parameters(self) -> np.ndarray:
        """θ (10 per body of ``link_names``): per body [m, m c, I_xx, I_xy, I_yy, I_xz, I_yz, I_zz] about its
        origin, URDF link frame (Pinocchio's)."""
    def with_inertial_parameters(self, theta: Any, require_physical: bool = True) -> Robot:
        """A copy with θ; a body that is not a physical rigid body is refused (or, without require_physical, warned)."""
    def joint_torque_regressor(self, q: Any, v: Any, a: Any) -> np.ndarray:
        """Y (nv, 10nb) with ``Y @ inertial_parameters() == rnea(q, v, a)``; (N, nv, 10nb) for batches."""
    def with_scaled_inertias(self, scale: float | Sequence[float] | dict[str, float]) -> Robot:
        """A copy with link masses and rotational inertias scaled (one factor, one per body, or a mapping by link name)."""
    def with_joint_friction(
        self,
        damping: float | Sequence[float] | dict[str, float] | None = None,
        friction: float | Sequence[float] | dict[str, float] | None = None,
        velocity: float = 0.1,
    ) -> Robot:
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

@final
class Compensator:
    """Delay compensation for your own loop (a real robot, MuJoCo, ROS 2, an RL
    environment): the delay line of the inputs sent, the predictor, the flow of Ẑ
    between measurements and the computed-torque controller. Times are seconds on
    the control grid t_k = k·dt from 0 (rounded to the nearest tick)."""

    def __new__(
        cls,
        robot: Robot | None = None,
        config: Config | None = None,
        predictor: str | None = None,
        model: str | PathLike[str] | None = None,
        threads: int = 1,
        reference: tuple[Any, Any, Any] | None = None,
        guard: bool | None = None,
        max_measurement_age: float | None = None,
        time_calls: bool | None = None,
        initial_input: Any = None,
        adapt: bool | dict[str, Any] | None = None,
        delay_range: tuple[float, float] | None = None,
        per_input: bool = False,
        delay_options: dict[str, Any] | None = None,
        inference: str | None = None,
    ) -> Self:
        """`predictor`: one of ``nop.PREDICTORS``; "case1" and "case2" are guarded
        unless ``guard=False``. `reference`: (q_d, q̇_d, q̈_d) arrays on the step grid,
        default the config's sinusoid. `initial_input`: the input held before t = 0
        (default gravity compensation at the first measurement). `adapt`: online
        adaptation of the model (True, or a dict of ``describe_adaptation_options()``).
        `delay_range`: the plant's input delay is unknown within (lo, hi) s and is
        estimated online (``config.delay`` the first guess); `per_input`: one delay
        per input; `delay_options`: a dict of ``describe_delay_options()``."""
    @property
    def delay_estimate(self) -> float | np.ndarray | None:
        """The delay estimate now, s (one per input with ``per_input``); None without ``delay_range``."""
    MAX_FLOWED_GAP_STEPS: ClassVar[int]
    """Most ticks with no command over which Ẑ is flowed open loop; over a longer gap the last
    input is held and Ẑ dropped (the next command needs a measurement first)."""
    def measure(self, t: float, x: Any) -> bool:
        """A measurement x = [q, q̇] (2nv) taken at time t arrived; False when it was ignored
        (older than the newest used, or than ``max_measurement_age``). Taken after the current
        tick by at most ``max_measurement_age``: kept and used when the loop reaches its tick
        (True; the command clock does not move); further ahead: InputError naming t and the
        current tick, nothing changes. Before the first command it sets the current tick."""
    def command(self, t: float) -> np.ndarray:
        """The input to send at time t (nv), once per tick: u = κ(Ẑ, t + D). A tabulated
        reference that does not cover t + D is an InputError; after more than
        ``MAX_FLOWED_GAP_STEPS`` ticks with no command, Ẑ is dropped (InputError: measure at t
        first)."""
    def command_to(self, t: float, desired: Any) -> np.ndarray:
        """The input at time t against the setpoint [q_d, q̇_d, q̈_d] (3nv) at t + D."""
    def predict(self, t: float) -> np.ndarray:
        """Predict-only mode: Ẑ(t) ≈ X(t + D) (2nv), before ``record`` of the tick."""
    def record(self, t: float, u: Any) -> None:
        """Predict-only mode: the input u (nv) your controller sent at time t."""
    def reset(self) -> None:
        """Back to the state after construction."""
    @property
    def adaptation(self) -> dict[str, Any] | None:
        """The online estimates now (names, nominal, estimate, standard_errors, counts)."""
    @property
    def predicted_state(self) -> np.ndarray | None: ...
    @property
    def predicted_time(self) -> float: ...
    @property
    def next_time(self) -> float: ...
    @property
    def delay_line(self) -> np.ndarray: ...
    @property
    def stats(self) -> dict[str, Any]:
        """Counts (measurements, late_measurements, stale_measurements,
        expired_measurements, early_measurements, commands, held_ticks), call timings (measure_time,
        command_time, predict_time: calls, mean_s, max_s, last_s) and the
        predictor's own counts under "predictor" (guard_fallbacks, ...)."""
    @property
    def predictor(self) -> str: ...
    @property
    def model_card(self) -> dict[str, Any] | None: ...
    @property
    def joint_names(self) -> list[str]: ...
    @property
    def config(self) -> Config: ...
    @property
    def options(self) -> dict[str, Any]: ...
    @staticmethod
    def describe_options() -> str: ...

@final
class VecArmEnv:
    """N delayed arms stepped in one call, in parallel (the core of ``nop.gym``): nop's RK4
    plant, the delay line, measurements on nop's schedule with nop's noise, Ẑ from a
    predict-only compensator per arm. Arm i of episode e draws the streams of
    (seed, first_index + i + e·2**32)."""

    def __new__(
        cls,
        robot: Robot | None = None,
        config: Config | None = None,
        sampling: Sampling | None = None,
        num_envs: int = 1,
        threads: int = 1,
        residual: bool | None = None,
        action_repeat: int | None = None,
        observe_inputs: bool | None = None,
        observe_prediction: bool | None = None,
        termination_cost: float | None = None,
        plant: Robot | None = None,
        first_index: int = 0,
        delay_range: tuple[float, float] | None = None,
    ) -> Self:
        """The options (None: their defaults) are ``EnvOptions``' fields: ``describe_options()``.
        ``num_envs`` times the bytes of one arm (estimated from the sizes) above
        ``MAX_ENV_BYTES`` is a ConfigError before anything is allocated."""
    MAX_ENV_BYTES: ClassVar[int]
    """Most bytes a vector env's arms may hold (64 GiB), estimated before allocation."""
    def close(self) -> None:
        """Stop and join the worker threads; the env then steps in the caller's thread alone."""
    @property
    def threads(self) -> int:
        """Threads per step: the caller and its workers (1 after ``close``)."""
    def reset(self, seed: int, episode: int = 0) -> np.ndarray:
        """Every arm to episode `episode` of `seed`; the first observations (N, obs_dim)."""
    def step(self, actions: Any) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
        """One step under `actions` (N, nv): (observations, rewards, terminated, truncated);
        an arm whose episode ended at the previous step is reset instead."""
    def states(self) -> np.ndarray:
        """The true plant states (N, 2nv), not observed."""
    def divergence(self, env: int) -> str | None:
        """Why arm `env`'s episode ended early when its plant diverged; None otherwise (until it resets)."""
    def plant_delay(self, env: int) -> float:
        """Arm `env`'s plant input delay this episode, s (drawn with ``delay_range``; never observed)."""
    def delay_estimate(self, env: int) -> float | None:
        """Arm `env`'s delay estimate now, s (with ``delay_range`` and Ẑ or the residual; else None)."""
    def times(self) -> np.ndarray:
        """Each arm's current time, s (N,)."""
    def commands(self, env: int) -> np.ndarray:
        """Arm `env`'s inputs commanded in its latest step (ticks, nv)."""
    def initial_input(self, env: int) -> np.ndarray:
        """Arm `env`'s input held before t = 0 (nv)."""
    def tracking_error(self, env: int) -> float:
        """Arm `env`'s |X − X_d| now."""
    def episode(self, env: int) -> int:
        """Arm `env`'s episode number."""
    @property
    def flow_counts(self) -> dict[str, int]:
        """How the arms' Ẑ was flowed since the env was built: advances and predictions, in lanes or alone."""
    @property
    def num_envs(self) -> int: ...
    @property
    def nv(self) -> int: ...
    @property
    def obs_dim(self) -> int: ...
    @property
    def layout(self) -> dict[str, tuple[int, int]]: ...
    @property
    def torque_limits(self) -> np.ndarray: ...
    @property
    def episode_steps(self) -> int: ...
    @property
    def joint_names(self) -> list[str]: ...
    @property
    def config(self) -> Config: ...
    @property
    def options(self) -> dict[str, Any]: ...
    @staticmethod
    def describe_options() -> str: ...

@final
class CommandRing:
    """The input channel of a constant delay of ``steps`` ticks (the core's delay line):
    ``send(u)`` at tick k returns the command sent at tick k − steps, or ``hold`` while k < steps."""

    def __new__(cls, steps: int, hold: Sequence[float] | np.ndarray) -> Self: ...
    @property
    def steps(self) -> int:
        """The delay in ticks."""
    @property
    def hold(self) -> _F64:
        """The input held before t = 0 (a copy)."""
    def reset(self) -> None:
        """Every slot holds ``hold`` again."""
    def send(self, u: Sequence[float] | np.ndarray) -> _F64:
        """The command sent now in, the one sent ``steps`` ticks ago out (a copy)."""

@final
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
    @staticmethod
    def paper() -> Sampling:
        """The paper's schedule, ``bounded(0.02, 0.1)``: the default of ``simulate``."""
    def draw(self, dt: float, steps: int, seed: int | None = None, index: int = 0) -> tuple[np.ndarray, np.ndarray]:
        """(sample steps, dropped steps) of a run of ``steps`` steps, as ``simulate`` draws them for ``seed``."""
    def to_dict(self) -> dict[str, Any]: ...
    @staticmethod
    def from_dict(values: dict[str, Any]) -> Sampling: ...
    def to_json(self) -> str: ...
    def __eq__(self, value: object, /) -> bool: ...
    def __reduce__(self) -> tuple[Any, ...]: ...

DELAY_PADDING: str
"""How a varying delay's input history is padded to N_max rows (datasets, delay-input cards)."""

@final
class Config:
    """The closed-loop parameters (nop-core's ``SimConfig``); defaults are the
    paper's experiment. ``Config.describe()`` lists every field with its unit."""

    def __new__(cls, **fields: Any) -> Self:
        """The defaults with the given fields; ``ConfigError`` names an unknown or ill-typed one."""
    def replace(self, **changes: Any) -> Config:
        """A copy with some fields changed."""
    def to_dict(self) -> dict[str, Any]: ...
    @staticmethod
    def from_dict(values: dict[str, Any]) -> Config: ...
    def to_json(self) -> str: ...
    @staticmethod
    def from_json(text: str) -> Config: ...
    def to_toml(self) -> str: ...
    @staticmethod
    def from_toml(text: str) -> Config: ...
    def to_yaml(self) -> str: ...
    @staticmethod
    def from_yaml(text: str) -> Config: ...
    @staticmethod
    def load(path: str | PathLike[str]) -> Config:
        """Read a .toml, .yaml or .yml file."""
    def save(self, path: str | PathLike[str]) -> Path:
        """Write TOML (YAML for .yaml/.yml) atomically."""
    @staticmethod
    def fields() -> list[dict[str, Any]]:
        """Every field: name, unit, doc, default."""
    @staticmethod
    def describe() -> str:
        """A table of every field with its default, unit and meaning."""
    def __eq__(self, value: object, /) -> bool: ...
    def __reduce__(self) -> tuple[Any, ...]: ...
    @property
    def dt(self) -> float: ...
    @property
    def delay(self) -> float: ...
    @property
    def delay_variation(self) -> dict[str, Any]: ...
    @property
    def duration(self) -> float: ...
    @property
    def kp(self) -> float: ...
    @property
    def kd(self) -> float: ...
    @property
    def torque_limit(self) -> float: ...
    @property
    def use_urdf_effort_limits(self) -> bool: ...
    @property
    def reference_amplitude(self) -> float: ...
    @property
    def reference_frequency(self) -> float: ...
    @property
    def reference_phases(self) -> list[float]: ...
    @property
    def reference_offset(self) -> list[float]: ...
    @property
    def initial_state_range(self) -> float: ...
    @property
    def noise_std_q(self) -> float: ...
    @property
    def noise_std_v(self) -> float: ...
    @property
    def torque_noise_std(self) -> float: ...
    @property
    def max_velocity(self) -> float: ...
    @property
    def predictor_step(self) -> float: ...
    @property
    def plant_substeps(self) -> int: ...
    @property
    def picard_substeps(self) -> int: ...
    @property
    def picard_tolerance(self) -> float: ...
    @property
    def picard_max_iterations(self) -> int: ...
    @property
    def guard_step(self) -> float: ...
    @property
    def guard_threshold(self) -> float: ...
    @property
    def delay_steps(self) -> int:
        """N = delay / dt."""
    @property
    def max_delay_steps(self) -> int:
        """N_max = max_t D(t) / dt (N for a constant delay)."""
    @property
    def steps(self) -> int:
        """K = duration / dt."""
    @staticmethod
    def paper_data() -> Config:
        """The paper's data rollouts: its experiment with measurement noise σ = 0.01."""
    def validate(self, robot: Robot | None = None) -> Config:
        """Check every field for ``robot`` (default the xArm6); ``ConfigError`` names the field."""
    def for_robot(self, robot: Robot) -> Config:
        """For a robot of its own URDF: the torque clip at its effort limits when every joint has a finite one > 0."""

@final
class RolloutOptions:
    """How a dataset is drawn (nop-core's ``RolloutOptions``)."""

    def __new__(cls, **fields: Any) -> Self:
        """The defaults with the given fields; ``ConfigError`` names an unknown or ill-typed one."""
    def replace(self, **changes: Any) -> RolloutOptions:
        """A copy with some fields changed."""
    def to_dict(self) -> dict[str, Any]: ...
    @staticmethod
    def from_dict(values: dict[str, Any]) -> RolloutOptions: ...
    def to_json(self) -> str: ...
    @staticmethod
    def from_json(text: str) -> RolloutOptions: ...
    def to_toml(self) -> str: ...
    @staticmethod
    def from_toml(text: str) -> RolloutOptions: ...
    def to_yaml(self) -> str: ...
    @staticmethod
    def from_yaml(text: str) -> RolloutOptions: ...
    @staticmethod
    def load(path: str | PathLike[str]) -> RolloutOptions:
        """Read a .toml, .yaml or .yml file."""
    def save(self, path: str | PathLike[str]) -> Path:
        """Write TOML (YAML for .yaml/.yml) atomically."""
    @staticmethod
    def fields() -> list[dict[str, Any]]:
        """Every field: name, unit, doc, default."""
    @staticmethod
    def describe() -> str:
        """A table of every field with its default, unit and meaning."""
    def __eq__(self, value: object, /) -> bool: ...
    def __reduce__(self) -> tuple[Any, ...]: ...
    @property
    def n_pairs(self) -> int: ...
    @property
    def stride(self) -> int: ...
    @property
    def horizon(self) -> float: ...
    @property
    def sampling(self) -> Sampling: ...
    @property
    def amplitude_range(self) -> tuple[float, float]: ...
    @property
    def frequency_range(self) -> tuple[float, float]: ...
    @property
    def random_phases(self) -> bool: ...
    def validate(self, config: Config, nv: int) -> RolloutOptions: ...
    def pairs_per_rollout(self, config: Config) -> int:
        """Pairs one rollout of ``config`` yields."""
    def rollout_count(self, config: Config) -> int:
        """Rollouts a run of ``n_pairs`` needs under ``config``."""
    def range_pairs(self, config: Config, start: int, end: int) -> int:
        """Pairs of rollouts ``start..end`` of the run (the last cut at ``n_pairs``)."""

@final
class Unicycle:
    """A unicycle (states x, y, θ; inputs v, ω) tracking a figure eight with
    Kanayama's controller (nop-core's ``system::Unicycle``)."""

    def __new__(cls, **fields: Any) -> Self:
        """The defaults with the given fields; ``ConfigError`` names an unknown or ill-typed one."""
    def replace(self, **changes: Any) -> Unicycle:
        """A copy with some fields changed."""
    def to_dict(self) -> dict[str, Any]: ...
    @staticmethod
    def from_dict(values: dict[str, Any]) -> Unicycle: ...
    def to_json(self) -> str: ...
    @staticmethod
    def from_json(text: str) -> Unicycle: ...
    def to_toml(self) -> str: ...
    @staticmethod
    def from_toml(text: str) -> Unicycle: ...
    def to_yaml(self) -> str: ...
    @staticmethod
    def from_yaml(text: str) -> Unicycle: ...
    @staticmethod
    def load(path: str | PathLike[str]) -> Unicycle:
        """Read a .toml, .yaml or .yml file."""
    def save(self, path: str | PathLike[str]) -> Path:
        """Write TOML (YAML for .yaml/.yml) atomically."""
    @staticmethod
    def fields() -> list[dict[str, Any]]:
        """Every field: name, unit, doc, default."""
    @staticmethod
    def describe() -> str:
        """A table of every field with its default, unit and meaning."""
    def __eq__(self, value: object, /) -> bool: ...
    def __reduce__(self) -> tuple[Any, ...]: ...
    @property
    def amplitude(self) -> float: ...
    @property
    def frequency(self) -> float: ...
    @property
    def k_x(self) -> float: ...
    @property
    def k_y(self) -> float: ...
    @property
    def k_theta(self) -> float: ...
    @property
    def max_speed(self) -> float: ...
    @property
    def max_turn_rate(self) -> float: ...
    @property
    def max_distance(self) -> float: ...
    @property
    def name(self) -> str: ...
    @property
    def state_names(self) -> list[str]: ...
    @property
    def input_names(self) -> list[str]: ...
    def reference(self, t: float) -> tuple[float, float, float, float, float]:
        """(x_r, y_r, θ_r, v_r, ω_r) at time ``t``."""
    def validate(self, config: Config) -> Unicycle: ...

PREDICTORS: list[str]
#: The most worker threads (and ONNX Runtime intra-op threads) any call takes: nop-core's limit.
MAX_THREADS: int
SYSTEM_PREDICTORS: list[str]

def simulate_system(
    system: Unicycle,
    config: Config,
    predictor: str,
    sampling: Sampling | None = None,
    seed: int | None = None,
    model: str | PathLike[str] | None = None,
    threads: int = 1,
) -> dict[str, Any]:
    """One closed loop of a system; use ``nop.simulate(system=...)`` instead."""

def rollouts_system(
    system: Unicycle,
    config: Config,
    options: RolloutOptions,
    seed: int,
    threads: int | None = None,
    float32: bool = False,
    progress: object | None = None,
    rollout_range: tuple[int, int] | None = None,
) -> dict[str, Any]:
    """Training pairs of a system; use ``nop.rollouts(system=...)`` instead."""

def describe_system(system: Unicycle) -> dict[str, Any]:
    """The system as datasets and model cards record it (kind, name, state and input names, parameters)."""

def initial_state(robot: Robot, config: Config, seed: int | None = None, index: int = 0) -> np.ndarray:
    """X(0) = [q, q̇] as ``simulate`` draws it for ``seed``."""

def desired_states(robot: Robot, config: Config, t: Sequence[float]) -> np.ndarray:
    """X_d(t) = [q_d, q̇_d] of the config's reference at each time, (len(t), 2nv)."""

def simulate(
    robot: Robot,
    config: Config,
    predictor: str,
    sampling: Sampling | None = None,
    seed: int | None = None,
    reference: tuple[_ArrayLike, _ArrayLike, _ArrayLike] | None = None,
    model: str | PathLike[str] | None = None,
    threads: int = 1,
    model_robot: Robot | None = None,
    adapt: bool | dict[str, Any] | None = None,
    delay_range: tuple[float, float] | None = None,
    per_input: bool = False,
    delay_options: dict[str, Any] | None = None,
    plant_delay: Any = None,
    plant_step: Callable[[_F64, int], _ArrayLike] | None = None,
    x0: _ArrayLike | None = None,
    guard: bool | None = None,
    inference: str | None = None,
) -> dict[str, Any]:
    """One closed loop; use ``nop.simulate`` instead. ``plant_step(applied, k) -> X(t_{k+1})``
    (2nv, the model's joint order): a plant moved outside nop (MuJoCo), called once a tick from
    X(0) = ``x0``, with the predictor a ``Compensator`` would run (``guard``)."""

def describe_adaptation_options() -> str:
    """Every online-adaptation option (``adapt=``) with its unit, default and meaning."""

def identify_delay(
    robot: Robot,
    config: Config,
    sample_times: Sequence[float],
    measurements: Any,
    commanded: Any,
    delay_range: tuple[float, float],
    per_input: bool = False,
    delay_options: dict[str, Any] | None = None,
    initial: Sequence[float] | None = None,
) -> dict[str, Any]:
    """The input delay of a log; use ``nop.identify.identify_delay``."""

def describe_delay_options() -> str:
    """Every option of the delay's online estimation (``delay_options=``) with its unit, default and meaning."""

def identify_log(
    robot: Robot,
    config: Config,
    sample_times: list[float],
    measurements: _ArrayLike,
    applied: _ArrayLike,
    adapt: bool | dict[str, Any] | None = None,
    max_prior_fraction: float | None = None,
    momentum_window: float | None = None,
) -> dict[str, Any]:
    """Offline identification from a log; use ``nop.identify.identify_log``."""

def time_dynamics(robot: Robot, name: str, samples: int, inner: int) -> _F64:
    """Seconds per call of ``rnea``/``aba``/``crba``/... (``samples`` means over ``inner`` calls)."""

def time_predictor(
    robot: Robot,
    config: Config,
    predictor: str,
    samples: int,
    model: str | PathLike[str] | None = None,
    threads: int = 1,
    inference: str | None = None,
) -> _F64:
    """Seconds per predictor evaluation at a realistic operating point, measured in Rust."""

def time_predictors(
    robot: Robot,
    config: Config,
    predictors: Sequence[tuple[str, str | PathLike[str] | None, str | None]],
    samples: int,
    rounds: int = 10,
) -> list[_F64]:
    """``time_predictor`` for several (name, model, inference) at once, interleaved in
    ``rounds`` rounds; each one's ``samples`` seconds, in order."""

def predict_pairs(
    robot: Robot,
    config: Config,
    predictor: str,
    measurement: npt.ArrayLike,
    input_history: npt.ArrayLike,
    model: str | PathLike[str] | None = None,
    threads: int = 1,
    max_seconds: float | None = None,
    inference: str | None = None,
) -> dict[str, _F64]:
    """Run a predictor (not case 1) on pairs, one at a time: measurement (B, 2nv),
    input_history (B·N, nv) → {"prediction" (B', 2nv), "seconds" (B',),
    "dynamics_calls" (B',)}; stops after ``max_seconds`` of evaluation (B' ≤ B)."""

def runtime_info(library: str | PathLike[str] | None = None) -> dict[str, str]:
    """Load ONNX Runtime once per process (``library``, else found as ``library_path``);
    returns ``{"library": path, "version": "1.x.y"}``. Raises ``RuntimeLibraryError``
    when it is missing or older than 1.22."""

def library_path() -> str:
    """The ONNX Runtime library nop would load: ``ORT_DYLIB_PATH``, else the
    onnxruntime package on ``sys.path``, else a ``.venv`` or ``python3``'s."""

def bundled_model(case: int | str) -> str:
    """The path of the bundled model ``case``: 1 (M̂), 2 (P̂), ``"case1_envelope"``,
    ``"case2_envelope"`` or ``"residual"`` (the core's table). ``ConfigError`` for another
    key, ``NopIOError`` when the file is missing (with the command that trains it)."""

def _set_models_dir(path: str | PathLike[str]) -> None:
    """Where the package's bundled models are (``nop`` tells it on import)."""

def write_atomic(path: str | PathLike[str], data: bytes) -> None:
    """Write ``data`` to ``path`` atomically; ``NopIOError`` names the path."""

def config_error(field: str, value: object, expected: str) -> ConfigError:
    """A ``ConfigError`` (not raised) worded as the core's."""

def shape_error(what: str, expected: str, got: str) -> ShapeError:
    """A ``ShapeError`` (not raised) on argument ``what``, worded as the core's."""

def io_error(path: object, detail: str) -> NopIOError:
    """A ``NopIOError`` (not raised) on ``path``, worded as the core's."""

@final
class ModelCard:
    """The model card beside an exported operator, read and checked by nop-core."""

    @staticmethod
    def load(model: str | PathLike[str]) -> ModelCard:
        """The card of ``model`` (.onnx → .json), checked against its sha256 (``ModelError``)."""
    @staticmethod
    def write(model: str | PathLike[str], fields: dict[str, Any]) -> ModelCard:
        """Write the card of ``model``: ``fields`` plus format, I/O contract, sha256 and the card's seal."""
    @staticmethod
    def reseal(path: str | PathLike[str]) -> ModelCard:
        """Set the card's ``card_sha256`` to the digest of its contents as they are now (an edited
        card; ``.onnx`` names its card); the fields are checked, then it is written atomically."""
    @staticmethod
    def seal_text(text: str) -> str:
        """A card's JSON text with its ``card_sha256`` set (pretty JSON); only the JSON is checked."""
    @staticmethod
    def io_contract(
        case: int,
        nv: int,
        delay_steps: int,
        horizon_points: int,
        state_dim: int | None = None,
        residual: bool = False,
        delay_input: bool = False,
    ) -> dict[str, Any]:
        """{"inputs": [(name, shape)], "output": (name, shape)}; -1 is the batch axis.
        States have 2nv components unless ``state_dim`` says otherwise (a system's).
        ``residual``: a residual operator (case 2 of a robot), which also takes
        ``coarse_prediction`` and returns ``correction``. ``delay_input``: a P̂ that
        also takes ``delay`` (B, 1), s, with a history of ``delay_steps`` = N_max rows."""
    def check(self, robot: Robot | None = None, config: Config | None = None, case: int | None = None) -> None:
        """``ConfigError`` naming the field when the model does not fit the simulation."""
    def to_dict(self) -> dict[str, Any]: ...
    @property
    def path(self) -> str: ...
    @property
    def name(self) -> str: ...
    @property
    def case(self) -> int: ...
    @property
    def dt(self) -> float: ...
    @property
    def delay(self) -> float: ...
    @property
    def delay_steps(self) -> int: ...
    @property
    def horizon(self) -> float: ...
    @property
    def horizon_points(self) -> int: ...
    @property
    def robot(self) -> str: ...
    @property
    def nv(self) -> int: ...
    @property
    def joint_names(self) -> list[str]: ...
    @property
    def dynamics_hash(self) -> str | None:
        """``Robot.dynamics_hash`` of the robot it was trained for; None on cards written before it."""
    @property
    def onnx_sha256(self) -> str: ...
    @property
    def inference(self) -> str:
        """The inference path the card asks for: "onnxruntime" (also without the field) or "native"."""
    @property
    def coarse_step(self) -> float | None:
        """A residual operator's base predictor step, s (None for P̂ and M̂)."""
    @property
    def delay_input(self) -> dict[str, Any] | None:
        """A delay-input P̂'s {"max_delay_steps": N_max, "variation": {...}}; None otherwise."""
    @property
    def envelope(self) -> dict[str, list[float]] | None:
        """{"amplitude": [lo, hi] rad, "frequency": [lo, hi] rad/s} it was trained for (the card's
        ``envelope``, else its dataset's rollout ranges); None when the card records neither."""

@final
class Operator:
    """An exported operator as the loop runs it: in an ONNX Runtime session, or on
    nop's native inference path (``inference="native"``).

    Loading checks the card beside the file (format, sha256 of the .onnx, and
    the graph's input/output names and shapes; on the native path every node's op
    and attributes); raises ``ModelError``.
    """

    def __new__(
        cls,
        path: str | PathLike[str] | None = None,
        case: int | None = None,
        threads: int = 1,
        library: str | PathLike[str] | None = None,
        inference: str | None = None,
    ) -> Operator:
        """``path``, or the bundled xArm6 model of ``case`` (1: M̂, 2: P̂); ``inference``
        "onnxruntime" or "native" (None: the card's field ``inference``)."""
    @property
    def card(self) -> ModelCard: ...
    @property
    def case(self) -> int:
        """1 (M̂, trajectory) or 2 (P̂, prediction)."""
    @property
    def path(self) -> str: ...
    @property
    def threads(self) -> int: ...
    @property
    def inference(self) -> str:
        """The path that runs it: "onnxruntime" or "native"."""
    @property
    def delay_steps(self) -> int:
        """N, rows of the input history."""
    @property
    def horizon_points(self) -> int:
        """H + 1, points of the case-1 trajectory."""
    def check(self, robot: Robot | None = None, config: Config | None = None) -> Operator:
        """``ConfigError`` when the model does not fit the simulation; returns self."""
    def __call__(
        self,
        measurement: _ArrayLike,
        input_history: _ArrayLike,
        reference: _ArrayLike | None = None,
        coarse_prediction: _ArrayLike | None = None,
        delay: _ArrayLike | None = None,
    ) -> _F64:
        """One input — measurement (2nv,), input_history (N, nv), reference (H+1, 3nv)
        for case 1, coarse_prediction (2nv,) for a residual operator, delay (1,) in s
        for a delay-input P̂ (input_history then N_max padded rows) — or a batch with a
        leading axis B; returns (2nv,) / (B, 2nv) for case 2 (a residual operator: the
        correction), (H+1, 2nv) / (B, H+1, 2nv) for case 1."""
    def time(self, samples: int = 1000, warmup: int = 100, rows: int = 1) -> _F64:
        """Wall times in seconds of ``samples`` single evaluations after ``warmup``; with
        ``rows`` > 1, of calls on ``rows`` rows at once (a fleet's batched call)."""

def rollouts(
    robot: Robot,
    config: Config,
    options: RolloutOptions,
    seed: int,
    threads: int | None = None,
    float32: bool = False,
    progress: object | None = None,
    plant: Robot | None = None,
    rollout_range: tuple[int, int] | None = None,
) -> dict[str, Any]:
    """Generate training pairs (rollouts ``start..end`` of the run with ``rollout_range``); use ``nop.rollouts`` instead."""

def _panic_in_worker() -> None:
    """Test probe: a panic in a worker thread, raised as ``NopError``."""

def label_pair(
    robot: Robot, config: Config, measurement: _ArrayLike, input_history: _ArrayLike, reference: _ArrayLike
) -> tuple[_F64, _F64]:
    """Recompute (prediction (2nv,), horizon (H+1, 2nv)) for one pair."""

class NopError(Exception):
    """Base class of every error nop raises."""

class UrdfError(NopError, ValueError): ...
class ShapeError(NopError, ValueError): ...
class InputError(NopError, ValueError): ...
class ConfigError(NopError, ValueError): ...

class DivergenceError(NopError, RuntimeError):
    """A simulation that diverged: at ``time`` (s), ``step``, and why (``detail``)."""

    time: float
    step: int
    detail: str

class NopIOError(NopError, OSError): ...
class RuntimeLibraryError(NopError, ImportError): ...
class ModelError(NopError, ValueError): ...
