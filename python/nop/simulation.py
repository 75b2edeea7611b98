"""`nop.simulate`: the delayed closed loop of the paper, run in Rust."""

from __future__ import annotations

import os
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import numpy as np

from nop import _core
from nop.config import Config, override
from nop.sim_result import SimResult as SimResult
from nop.sim_result import describe_robot as describe_robot
from nop.sim_result import reference_arrays

Sampling = _core.Sampling
Robot = _core.Robot
PREDICTORS: tuple[str, ...] = tuple(_core.PREDICTORS)
#: The predictors of `simulate(system=...)` (the one predictor trait's, but Case 1).
SYSTEM_PREDICTORS: tuple[str, ...] = tuple(_core.SYSTEM_PREDICTORS)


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
    inference: str | None = None,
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
            operator's card plus that operator's correction, `nop.operators.residual`)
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
        inference: how a neural predictor's operator runs: "onnxruntime" or "native" (nop's
            own evaluator of the ONNX graph, no fixed cost per call: docs/guide/inference.md);
            None: the model card's choice (its field ``inference``, ONNX Runtime when absent).
            Nop's own robot loop only (``ConfigError`` with ``plant=`` or ``system=``).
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
            (MuJoCo integrating `robot`'s URDF, `nop.adapters.mujoco_plant`; the bundled xArm6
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
            (``nop.adapters.mujoco_plant``; no trace).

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
    if inference is not None and ((plant is not None and plant != "nop") or system is not None):
        from nop.errors import config_error

        raise config_error("inference", inference, "None with plant= or system= (the choice of inference path is nop's own robot loop's)")
    if plant is not None and plant != "nop":
        delays = {"delay_range": delay_range, "per_input": per_input, "delay_options": delay_options, "plant_delay": plant_delay}
        return _simulate_mujoco(plant, robot, config, predictor, sampling, seed, reference, model, threads, model_robot, system, delays)
    if system is not None:
        return _simulate_system(system, config, predictor, sampling, seed, model, threads, robot, model_robot, reference)
    robot = robot or Robot.xarm6()
    ref = reference_arrays(reference, config.dt) if reference is not None else None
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
        inference=inference,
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
    """`simulate` with MuJoCo as the plant (`nop.adapters.mujoco_plant.simulate_mujoco`); ``delays``:
    delay_range, per_input, delay_options and plant_delay (MuJoCo's actuator delay)."""
    from nop.adapters.mujoco_plant import MujocoPlant, simulate_mujoco
    from nop.errors import config_error

    if system is not None:
        raise config_error("plant", plant, "None or 'nop' with system= (MuJoCo integrates a URDF robot)")
    if isinstance(plant, MujocoPlant):
        if robot is not None and robot.dynamics_hash != plant.robot.dynamics_hash:
            raise config_error(
                "robot",
                robot.name,
                f"the plant's own robot ({plant.robot.name}) or None with plant=MujocoPlant(...): MuJoCo moves the plant's robot; "
                "a model that differs from it is model_robot=",
            )
        mj = plant
    elif plant in ("mujoco", "mujoco-balanced"):
        mj = MujocoPlant(robot=robot or Robot.xarm6(), balance_inertia=plant == "mujoco-balanced")
    else:
        raise config_error("plant", plant, "None, 'nop', 'mujoco', 'mujoco-balanced' or a nop.adapters.mujoco_plant.MujocoPlant")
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
