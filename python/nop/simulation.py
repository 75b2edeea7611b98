"""`nop.simulate`: the delayed closed loop of the paper, run in Rust."""

from __future__ import annotations

import json
import os
from collections.abc import Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from nop import _core
from nop.config import Config, override

Sampling = _core.Sampling
Robot = _core.Robot
PREDICTORS: tuple[str, ...] = tuple(_core.PREDICTORS)
#: The predictors of `simulate(system=...)` (the one predictor trait's, but Case 1).
SYSTEM_PREDICTORS: tuple[str, ...] = tuple(_core.SYSTEM_PREDICTORS)


@dataclass
class SimResult:
    """One closed-loop run. Arrays have K = duration/dt rows, row k at t_k = k·dt;
    states are [q, q̇] (2nv columns), inputs nv columns."""

    t: np.ndarray
    x: np.ndarray
    x_meas: np.ndarray
    z: np.ndarray
    x_des: np.ndarray
    u_cmd: np.ndarray
    u_applied: np.ndarray
    sample_times: np.ndarray
    dropped_times: np.ndarray
    predictor_seconds: np.ndarray
    tracking_error: np.ndarray
    position_prediction_error: np.ndarray
    state_prediction_error: np.ndarray
    predictor: str
    notes: list[str]
    delay_steps: int
    horizon_steps: np.ndarray
    """With a time-varying delay (`Config.delay_variation`), the prediction horizon σ_k − k
    of each row in steps: Ẑ(t_k) predicts X(t_k + horizon_steps[k]·dt); with ``delay_range``,
    the estimate's whole steps at row k (the longest per input), the horizon the prediction
    errors are taken at; empty for a constant, told delay (horizon `delay_steps`)."""
    config: Config
    sampling: Sampling
    seed: int
    metadata: dict[str, Any] = field(default_factory=dict)
    predictor_stats: dict[str, float] = field(default_factory=dict)
    """Counts and figures from the predictor, by name: for a guarded one ("case2+guard")
    guard_samples, guard_fallbacks (samples the exact numerical predictor replaced the
    neural one), guard_threshold, guard_check_steps, guard_max_disagreement,
    guard_outside_envelope (1 when the reference is outside the model card's envelope)."""
    predictor_series: dict[str, np.ndarray] = field(default_factory=dict)
    """Per-sample series from the predictor: for a guarded one guard_disagreement, the max-norm
    difference between the neural and the coarse numerical prediction (rad, rad/s)."""
    adaptation: dict[str, Any] | None = None
    """With ``adapt=``: the online estimates. ``names`` (P parameters: ``link.m``,
    ``link.mcx`` … ``link.Izz`` in Pinocchio's order, then ``joint.damping``), ``nominal``
    (P), ``t`` (S measurement times, s), ``estimates`` (S × P, nominal + change after
    each), ``standard_errors`` (P, at the end), the counts ``updates``, ``rejected``,
    ``projected``, ``skipped`` and the ``options``."""
    delay_estimate: dict[str, Any] | None = None
    """With ``delay_range=``: the delay's estimate at each measurement. ``t`` (S), ``estimates``
    and ``standard_errors`` (S, G) in s (G = 1, or one per input with ``per_input``), ``truth``
    (S, G: the plant's delay then), the counts ``updates``, ``skipped``, ``changes`` and the
    ``options``."""
    joint_names: list[str] = field(default_factory=list)
    """The robot's joints in coordinate order: column j of q, q̇ and the inputs is joint_names[j]
    (Pinocchio's order; state columns are [q in this order, q̇ in this order])."""

    def metrics(self, skip: float = 0.0, until: float | None = None) -> dict[str, float]:
        """Errors over t in [skip, until) (until: the end of the run by default), plus the
        median and p99 predictor latency in ms over the whole run:

        - tracking error |X(t) − X_d(t)| over q and q̇ (the paper's panel c);
        - position prediction error ‖Ẑ_q(t) − q(t + D)‖ over the joint positions only:
          the paper's prediction error, as its evaluation code computes panel d;
        - state prediction error ‖Ẑ(t) − X(t + D)‖ over q and q̇ (what panel d's label says).

        The prediction errors exist for t ≤ duration − D (the last D seconds have no future);
        with a time-varying delay they compare Ẑ(t_k) with X at the arrival time of the
        input commanded at t_k (`horizon_steps`)."""
        k0 = int(round(skip / self.config.dt))
        k1 = None if until is None else int(round(until / self.config.dt))
        track = self.tracking_error[k0:k1]
        pos, state = self.position_prediction_error[k0:k1], self.state_prediction_error[k0:k1]
        rms = lambda a: float(np.sqrt(np.mean(a**2))) if a.size else float("nan")  # noqa: E731
        peak = lambda a: float(a.max()) if a.size else float("nan")  # noqa: E731
        lat = self.predictor_seconds * 1e3
        return {
            "rms_tracking_error": rms(track),
            "max_tracking_error": peak(track),
            "rms_position_prediction_error": rms(pos),
            "max_position_prediction_error": peak(pos),
            "rms_state_prediction_error": rms(state),
            "max_state_prediction_error": peak(state),
            "predictor_median_ms": float(np.median(lat)) if lat.size else float("nan"),
            "predictor_p99_ms": float(np.percentile(lat, 99)) if lat.size else float("nan"),
            "samples": int(self.sample_times.size),
        }

    def __repr__(self) -> str:
        m = self.metrics()
        return (
            f"SimResult(predictor={self.predictor!r}, K={self.t.size}, samples={self.sample_times.size}, "
            f"rms_tracking_error={m['rms_tracking_error']:.4g}, rms_position_prediction_error={m['rms_position_prediction_error']:.4g})"
        )


def simulate(  # noqa: PLR0913 — the documented keyword API of nop.simulate (README, docs/reference)
    robot: Robot | None = None,
    config: Config | None = None,
    predictor: str = "numerical",
    sampling: Sampling | None = None,
    noise_std: float | Sequence[float] | None = None,
    duration: float | None = None,
    seed: int = 0,
    reference: tuple[np.ndarray, ...] | np.ndarray | None = None,
    delay: float | None = None,
    model: str | os.PathLike[str] | None = None,
    threads: int = 1,
    model_robot: Robot | None = None,
    system: _core.Unicycle | None = None,
    plant: Any = None,
    adapt: bool | dict[str, Any] | None = None,
    delay_range: tuple[float, float] | None = None,
    per_input: bool = False,
    delay_options: dict[str, Any] | None = None,
    plant_delay: Any = None,
) -> SimResult:
    """Simulate the delayed closed loop (paper §II; SPEC §1).

    Args:
        robot: the plant; default the bundled xArm6.
        config: parameters (`nop.Config`); default the paper's experiment.
        predictor: one of `nop.PREDICTORS`: "numerical" (RK4 over the delay
            line, exact for exact measurements), "picard" (the paper's
            trapezoid Picard baseline), "case2" (the neural P̂ at each sample,
            then the numerical flow), "case1" (the neural M̂: the predicted
            trajectory over the horizon h, read between samples; the RK4 flow
            from its end when a sample is late or lost), "residual" (the
            numerical predictor at the coarse RK4 step of a residual
            operator's card plus that operator's correction, `nop.residual`)
            or "none" (no compensation). "case1+guard" and "case2+guard" check each
            neural prediction against the coarse numerical predictor with steps
            of ``config.guard_step`` and use the exact numerical predictor when
            they differ by more than ``config.guard_threshold`` (max norm over q
            and q̇); the fallbacks are in ``predictor_stats`` and ``notes``.
        sampling: measurement schedule; default `Sampling.paper()` (gaps in
            [0.02, 0.1] s), for "case1" `Sampling.uniform(h)` with h from the
            model card.
        noise_std: measurement noise σ on q and q̇ (one number, or a pair
            (σ_q, σ_q̇)); overrides the config.
        duration: simulated seconds; overrides the config.
        seed: selects initial state, schedule and noise.
        reference: desired joint positions on the step grid, (R, nv) rad, or a
            tuple (q_d, q̇_d, q̈_d); derivatives are taken numerically when
            missing. Rows must cover [0, duration + delay) (plus the horizon h for
            "case1"), else `ShapeError`.
        delay: input delay D in seconds; overrides the config.
        model: the exported operator (.onnx with its card .json beside it) for
            "case1"/"case2"/"residual"; default the bundled xArm6 model. Its card must
            match the robot, dt and D (else `ConfigError`).
        threads: ONNX Runtime intra-op threads of the neural predictor.
        model_robot: the robot the controller and the classical predictors
            believe in, when the plant `robot` differs from it (a payload,
            scaled inertias, joint friction: `Robot.with_payload`, ...); default
            `robot` itself. Both must have the same joints.
        system: a system other than a robot: `nop.Unicycle(...)` (states
            x, y, θ; inputs v, ω; Kanayama's tracking controller on a figure
            eight). Predictors `nop.SYSTEM_PREDICTORS`: "numerical", "none",
            "picard", "case2", "case2+guard" and "residual" (the neural ones
            with `model=`, a unicycle operator from `training/train_fno.py`;
            "case1" reads a robot's joint reference and is refused); no robot,
            model_robot or reference. States have 3 columns, inputs 2; the
            position errors are over (x, y).
        plant: the plant that moves: None or "nop" (nop's RK4 of `robot`), "mujoco"
            (MuJoCo integrating `robot`'s URDF, `nop.mujoco_plant`; the bundled xArm6
            needs "mujoco-balanced", which lets MuJoCo fix two link inertias and so
            makes a plant that differs from the model), or a `MujocoPlant`. The
            controller is then `nop.Compensator` on `model_robot` (default `robot`),
            neural predictors unguarded unless named "+guard" as here; the schedule
            and the initial state are nop's for `seed`, the noise numpy's.

        adapt: online adaptation of the model robot (`nop_core::sim::adaptation`): True
            for the defaults (the last body's ten inertial parameters, where a payload
            sits), or a dict of options (``nop.describe_adaptation_options()``: ``links``,
            ``damping``, ``forgetting``, priors). The estimates feed the controller and the
            predictor as they arrive; their trajectory is in ``adaptation``.
        delay_range: the plant's input delay is unknown within (lo, hi) s: the
            compensator estimates it online (``config.delay`` is the first guess) and
            compensates the estimate; its trajectory is in ``delay_estimate``. None:
            the delay is ``config.delay``, known.
        per_input: with ``delay_range``, one delay per input (estimated and compensated
            each on its own).
        delay_options: with ``delay_range``, a dict of the estimation's options
            (``nop.describe_delay_options()``: ``memory``, ``step``, ...).
        plant_delay: the plant's own input delay when it is not the told one, never
            seen by the compensator: a delay in s (any value, not only whole steps),
            one per input, or a trace D(t) as an (S, 2) array of (t, D) rows (linear
            in between, held beyond the ends). None: ``config.delay``. With a MuJoCo
            plant: one value or one per input, applied by MuJoCo's own actuator delay
            (``nop.mujoco_plant``; no trace).

    The wall time of every predictor evaluation is in `predictor_seconds`.
    """
    if not isinstance(predictor, str):
        from nop.errors import config_error

        raise config_error("predictor", predictor, f"one of {list(PREDICTORS)}")
    config = override(config or Config(), noise_std=noise_std, duration=duration, delay=delay)
    if adapt not in (None, False) and ((plant is not None and plant != "nop") or system is not None):
        from nop.errors import config_error

        raise config_error("adapt", adapt, "None with plant= or system= (adaptation runs in nop's own robot loop and in nop.Compensator)")
    delays_given = delay_range is not None or plant_delay is not None or per_input or delay_options is not None
    if delays_given and system is not None:
        from nop.errors import config_error

        raise config_error(
            "delay_range" if delay_range is not None else "plant_delay",
            delay_range if delay_range is not None else plant_delay,
            "None with system= (the delay's estimation and the plant's own delay run in the robot loops and in nop.Compensator)",
        )
    if plant is not None and plant != "nop":
        delays = {"delay_range": delay_range, "per_input": per_input, "delay_options": delay_options, "plant_delay": plant_delay}
        return _simulate_mujoco(plant, robot, config, predictor, sampling, seed, reference, model, threads, model_robot, system, delays)
    if system is not None:
        return _simulate_system(system, config, predictor, sampling, seed, model, threads, robot, model_robot, reference)
    robot = robot or Robot.xarm6()
    ref = _reference_arrays(reference, config.dt) if reference is not None else None
    out = _core.simulate(
        robot,
        config,
        predictor,
        sampling,
        seed,
        ref,
        model=None if model is None else Path(model),
        threads=threads,
        model_robot=model_robot,
        adapt=adapt,
        delay_range=delay_range,
        per_input=per_input,
        delay_options=delay_options,
        plant_delay=plant_delay,
    )
    metadata: dict[str, Any] = {
        "nop_version": _core.__version__,
        "robot": robot.name,
        "plant": describe_robot(robot),
        "model_robot": describe_robot(model_robot or robot),
        "sampling": out["sampling"].to_dict(),
    }
    for key in ("model", "onnxruntime"):
        if key in out:
            metadata[key] = out.pop(key)
    return SimResult(config=config, metadata=metadata, joint_names=list(robot.joint_names), **out)


def _simulate_mujoco(  # noqa: PLR0913 — nop.simulate's keywords passed on to simulate_mujoco
    plant: Any,
    robot: Robot | None,
    config: Config,
    predictor: str,
    sampling: Sampling | None,
    seed: int,
    reference: Any,
    model: Any,
    threads: int,
    model_robot: Robot | None,
    system: Any,
    delays: dict[str, Any],
) -> SimResult:
    """`simulate` with MuJoCo as the plant (`nop.mujoco_plant.simulate_mujoco`); ``delays``:
    delay_range, per_input, delay_options and plant_delay (MuJoCo's actuator delay)."""
    from nop.errors import config_error
    from nop.mujoco_plant import MujocoPlant, simulate_mujoco

    if system is not None:
        raise config_error("plant", plant, "None or 'nop' with system= (MuJoCo integrates a URDF robot)")
    if isinstance(plant, MujocoPlant):
        mj = plant
    elif plant in ("mujoco", "mujoco-balanced"):
        mj = MujocoPlant(robot=robot or Robot.xarm6(), balance_inertia=plant == "mujoco-balanced")
    else:
        raise config_error("plant", plant, "None, 'nop', 'mujoco', 'mujoco-balanced' or a nop.mujoco_plant.MujocoPlant")
    return simulate_mujoco(
        mj,
        robot=model_robot or mj.robot,
        config=config,
        predictor=predictor,
        sampling=sampling,
        seed=seed,
        model=model,
        threads=threads,
        reference=reference,
        guard=None if predictor.endswith("+guard") else False,
        **delays,
    )


def _simulate_system(  # noqa: PLR0913 — nop.simulate's keywords for a system other than a robot
    system: _core.Unicycle,
    config: Config,
    predictor: str,
    sampling: Sampling | None,
    seed: int,
    model: Any,
    threads: int,
    robot: Any,
    model_robot: Any,
    reference: Any,
) -> SimResult:
    """`simulate(system=...)`: the generic core loop (`nop_core::system::run_system`)."""
    from nop.errors import config_error

    if not isinstance(system, _core.Unicycle):
        raise config_error("system", system, "a nop.Unicycle")
    for name, value in (("robot", robot), ("model_robot", model_robot), ("reference", reference)):
        if value is not None:
            raise config_error(name, type(value).__name__, f"None with system= (the {system.name} brings its own)")
    out = _core.simulate_system(system, config, predictor, sampling, seed, model=None if model is None else Path(model), threads=threads)
    metadata: dict[str, Any] = {
        "nop_version": _core.__version__,
        "system": out.pop("system"),
        "sampling": out["sampling"].to_dict(),
    }
    if model is not None:
        metadata["model"] = {"path": str(model)}
    return SimResult(config=config, metadata=metadata, **out)


def describe_robot(robot: Robot) -> dict[str, Any]:
    """Name, joints in coordinate order, the hash of its dynamics parameters, where its
    description came from and the changes from it (recorded in artefacts)."""
    return {
        "name": robot.name,
        "nv": robot.nv,
        "joint_names": list(robot.joint_names),
        "dynamics_hash": robot.dynamics_hash,
        "source": robot.source,
        "modifications": [json.loads(m) for m in robot.modifications],
        # The joints held fixed (Robot.from_urdf(locked_joints=)), only where there are any.
        **({"locked_joints": dict(robot.locked_joints)} if robot.locked_joints else {}),
        # The joints that follow another (URDF <mimic>), no coordinates, only where there are any.
        **({"mimic_joints": robot.mimic_joints} if robot.mimic_joints else {}),
    }


def _reference_arrays(reference: Any, dt: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    from nop.errors import shape_error

    parts = list(reference) if isinstance(reference, tuple) else [reference]
    if not 1 <= len(parts) <= 3:
        raise shape_error("reference", "q_d, or (q_d, q̇_d) or (q_d, q̇_d, q̈_d)", f"a tuple of {len(parts)} arrays")
    try:
        parts = [np.asarray(r, dtype=np.float64) for r in parts]
    except (TypeError, ValueError) as e:
        raise shape_error("reference", "real arrays", f"{e}") from e
    for name, part in zip(("q_d", "q̇_d", "q̈_d"), parts):
        if part.ndim != 2 or part.shape[0] < 2:
            raise shape_error(f"reference {name}", "(rows, nv): one row per step dt", str(part.shape))
    q = parts[0]
    v = parts[1] if len(parts) > 1 else np.gradient(q, dt, axis=0)
    a = parts[2] if len(parts) > 2 else np.gradient(v, dt, axis=0)
    return q, v, a
