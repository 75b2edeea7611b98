"""`nop bench --gym`: env-steps per second of nop's vectorised Gymnasium environment
(``nop.adapters.gym.DelayedArmVecEnv``, one Rust call per step for all N arms) against MuJoCo stepping
the same arm (the xArm6 with MuJoCo's balanced inertias, RK4 at dt, constraints off:
``nop.adapters.mujoco_plant.MujocoPlant``) through its ``mujoco.rollout`` module, with the same N, the
same number of threads and the same torques, measured in one run.

What each side does per env-step:
- MuJoCo: one RK4 step of the arm under a given torque (``qfrc_applied``), the state written
  out; all steps of all arms in ONE call (``rollout.rollout``: no Python per step), on a
  persistent thread pool. Nothing else: no delay line, no measurement, no observation.
- nop: what an RL loop gets: one RK4 step of nop's plant under the input leaving the delay
  line, the measurement on the paper's schedule with noise, the reward and the observation
  (measurement, age, desired state, the 200 inputs in flight), one ``env.step`` call from
  Python per step (the policy needs each observation); variants with Ẑ (a predict-only
  compensator per arm: the flow of Ẑ every tick and a prediction over the 200 inputs at every
  sample, the exact predictor's 200 RK4 steps or the 20 ms step's 10; a group's four arms
  advance Ẑ together in lanes, and predict together when measured on the same tick: each
  variant's ``flow_counts`` say how much ran in lanes) and without the inputs in the
  observation.
Timed with ``perf_counter`` around the calls; the best of ``repeats`` runs."""

from __future__ import annotations

import os
import time
from typing import Any

import numpy as np

from nop import _core
from nop.config import Config
from nop.machine import provenance

# name: (environment options, the predictor step of Ẑ in s: 0 is dt, the exact predictor).
VARIANTS: dict[str, tuple[dict[str, Any], float]] = {
    "nop": ({"observe_inputs": True, "observe_prediction": False}, 0.0),
    "nop, state only": ({"observe_inputs": False, "observe_prediction": False}, 0.0),
    "nop + Ẑ (20 ms predictor step)": ({"observe_inputs": True, "observe_prediction": True}, 0.02),
    "nop + Ẑ (exact predictor)": ({"observe_inputs": True, "observe_prediction": True}, 0.0),
}
GOAL_RATIO = 4.0
"""Issue 25's goal for the env with the inputs in flight observed ("nop")."""


def _torques(robot: Any, config: Config, x0: np.ndarray, steps: int) -> np.ndarray:
    """(N, steps, nv): the gravity-holding torque at each arm's X(0) plus a small sinusoid."""
    n = robot.nv
    hold = np.clip(robot.gravity(x0[:, :n]), -config.torque_limit, config.torque_limit)
    t = np.arange(steps)[None, :, None] * config.dt
    phase = np.arange(n)[None, None, :]
    return hold[:, None, :] + 0.01 * np.sin(2.0 * np.pi * t + phase)


def _mujoco(config: Config, x0: np.ndarray, torques: np.ndarray, threads: int) -> tuple[dict[str, Any], Any]:
    """MuJoCo's side: its description and a function that runs it once, returning the wall time."""
    import mujoco
    from mujoco import rollout

    from nop.adapters.mujoco_plant import MujocoPlant

    plant = MujocoPlant(robot=_core.Robot.xarm6(), balance_inertia=True, config=config)
    model, num, steps = plant.model, x0.shape[0], torques.shape[1]
    spec = int(mujoco.mjtState.mjSTATE_FULLPHYSICS)
    initial = np.empty((num, mujoco.mj_stateSize(model, spec)))
    for i in range(num):
        plant.reset(x0[i])
        mujoco.mj_getState(model, plant.data, initial[i], spec)
    control = np.zeros((num, steps, model.nv))
    control[:, :, plant._dadr] = torques
    datas = [mujoco.MjData(model) for _ in range(threads)]
    state = np.empty((num, steps, initial.shape[1]))
    kwargs = {"control_spec": int(mujoco.mjtState.mjSTATE_QFRC_APPLIED), "persistent_pool": True}
    rollout.rollout(model, datas, initial, control[:, :2], **kwargs)  # start the pool

    def once() -> float:
        start = time.perf_counter()
        rollout.rollout(model, datas, initial, control, state=state, **kwargs)
        return time.perf_counter() - start

    info = {
        "engine": "mujoco",
        "mujoco_version": mujoco.__version__,
        "integrator": "RK4",
        "timestep": float(model.opt.timestep),
        "robot": f"xArm6, balanceinertia ({', '.join(plant.balanced_links)} changed), constraints off",
        "call": "mujoco.rollout.rollout(model, [MjData] * threads, initial_state, qfrc_applied controls), persistent pool",
        "state": state,
    }
    return info, once


def _nop(config: Config, torques: np.ndarray, threads: int, options: dict[str, Any]) -> tuple[dict[str, Any], Any]:
    """nop's side for one variant: its description and a function that runs it once."""
    num, steps = torques.shape[0], torques.shape[1]
    env = _core.VecArmEnv(_core.Robot.xarm6(), config, _core.Sampling.paper(), num_envs=num, threads=threads, **options)
    actions = np.ascontiguousarray(np.swapaxes(torques, 0, 1))  # (steps, N, nv)
    info: dict[str, Any] = {
        "engine": "nop",
        "options": {**env.options},
        "predictor_step": config.predictor_step,
        "obs_dim": env.obs_dim,
        "call": "nop._core.VecArmEnv.step(actions (N, nv)) once per env step from Python",
        "episodes_ended": 0,
    }

    def once() -> float:
        env.reset(0)
        ended = 0
        before = env.flow_counts
        start = time.perf_counter()
        for k in range(steps):
            _, _, terminated, truncated = env.step(actions[k])
            ended += int(terminated.sum() + truncated.sum())
        wall = time.perf_counter() - start
        info["episodes_ended"] = ended
        info["flow_counts"] = _counted(before, env.flow_counts)
        return wall

    once()  # warm up
    return info, once


DEFAULT_ENV = "gym.make_vec default (Ẑ, defaults)"
"""The env exactly as a user gets it: ``gymnasium.make_vec("nop/DelayedArm-v0", num_envs=N,
vectorization_mode="vector_entry_point")``, every option its default (threads included), stepped
through its Python ``step``."""


GOALS = {DEFAULT_ENV: 3.0, "nop + Ẑ (exact predictor)": 1.0}
"""Issue 42's goals, × MuJoCo's env-steps/s in the same run: the default env (Ẑ observed) and Ẑ
from the exact predictor."""


def _counted(before: dict[str, int], after: dict[str, int]) -> dict[str, int]:
    """The flow counts of one run: how many of Ẑ's advances and predictions ran in lanes."""
    return {key: after[key] - before[key] for key in after}


def _default_env(steps: int, torques: np.ndarray) -> tuple[dict[str, Any], Any]:
    """The default env's description and a function that runs it once (its own config: the
    episode is its default 20 s, longer than the run)."""
    import gymnasium

    import nop.adapters.gym  # noqa: F401 — registers nop/DelayedArm-v0

    num = torques.shape[0]
    env = gymnasium.make_vec("nop/DelayedArm-v0", num_envs=num, vectorization_mode="vector_entry_point")
    actions = np.ascontiguousarray(np.swapaxes(torques, 0, 1))
    base = env.unwrapped if hasattr(env, "unwrapped") else env
    info: dict[str, Any] = {
        "engine": "nop",
        "call": 'gymnasium.make_vec("nop/DelayedArm-v0", num_envs=N, vectorization_mode="vector_entry_point").step(actions)',
        "threads": base.core.threads,
        "predictor_step": base.config.predictor_step,
        "obs_dim": base.core.obs_dim,
        "episodes_ended": 0,
    }

    def once() -> float:
        env.reset(seed=0)
        ended = 0
        before = base.core.flow_counts
        start = time.perf_counter()
        for k in range(steps):
            _, _, terminated, truncated, _ = env.step(actions[k])
            ended += int(terminated.sum() + truncated.sum())
        wall = time.perf_counter() - start
        info["episodes_ended"] = ended
        info["flow_counts"] = _counted(before, base.core.flow_counts)
        return wall

    once()
    return info, once


def run(num_envs: int = 64, steps: int = 1000, threads: int | None = None, repeats: int = 5, seed: int = 0) -> dict[str, Any]:
    """Both engines, same N, threads and torques, in this one process; see the module doc."""
    threads = threads or min(2, os.cpu_count() or 1)
    robot = _core.Robot.xarm6()
    # The episode is longer than the run: no reset inside the timed loop.
    config = Config(duration=(steps + 1) * Config().dt)
    x0 = np.stack([_core.initial_state(robot, config, seed, i) for i in range(num_envs)])
    torques = _torques(robot, config, x0, steps)
    result: dict[str, Any] = {
        "num_envs": num_envs,
        "steps": steps,
        "threads": threads,
        "repeats": repeats,
        "robot": robot.name,
        "torques": "gravity-holding torque at X(0) + 0.01 sin(2π t + j) N·m, the same for both engines",
        "timer": "perf_counter around the calls; the runs of the engines interleaved, the best of each",
        "config": config.to_dict(),
        "provenance": provenance(),
    }
    mujoco_info, mujoco_once = _mujoco(config, x0, torques, threads)
    runs = {"mujoco": mujoco_once}
    infos: dict[str, dict[str, Any]] = {}
    for name, (options, step) in VARIANTS.items():
        infos[name], runs[name] = _nop(config.replace(predictor_step=step), torques, threads, options)
    infos[DEFAULT_ENV], runs[DEFAULT_ENV] = _default_env(steps, torques)
    names = [*VARIANTS, DEFAULT_ENV]
    load_before = os.getloadavg() if hasattr(os, "getloadavg") else None
    walls: dict[str, list[float]] = {name: [] for name in runs}
    for _ in range(repeats):
        for name, once in runs.items():
            walls[name].append(once())
    state = mujoco_info.pop("state")
    mujoco_info["finite"] = bool(np.all(np.isfinite(state)))
    result["load_average"] = {"before": load_before, "after": os.getloadavg() if hasattr(os, "getloadavg") else None}
    rate = {name: num_envs * steps / min(w) for name, w in walls.items()}
    result["mujoco"] = {**mujoco_info, "wall_s": walls["mujoco"], "env_steps_per_s": rate["mujoco"]}
    result["nop"] = {name: {**infos[name], "wall_s": walls[name], "env_steps_per_s": rate[name]} for name in names}
    result["ratio_vs_mujoco"] = {name: rate[name] / rate["mujoco"] for name in names}
    result["goal_ratio"] = GOAL_RATIO
    result["goals"] = dict(GOALS)
    return result


def format_gym(result: dict[str, Any]) -> str:
    lines = [
        f"env-steps/s, {result['num_envs']} arms × {result['steps']} steps of 1 ms, {result['threads']} threads "
        f"(best of {result['repeats']}; goal: nop ≥ {result['goal_ratio']:g}× MuJoCo)",
        "",
        "| engine | env-steps/s | vs MuJoCo |",
        "| --- | --- | --- |",
        f"| MuJoCo {result['mujoco']['mujoco_version']} rollout (RK4 step only) | {result['mujoco']['env_steps_per_s']:,.0f} | 1× |",
    ]
    goals = result.get("goals", {})
    for name, r in result["nop"].items():
        ratio = result["ratio_vs_mujoco"][name]
        goal = f" (goal ≥ {goals[name]:g}×)" if name in goals else ""
        lines.append(f"| {name} (obs {r['obs_dim']}) | {r['env_steps_per_s']:,.0f} | {ratio:.2f}×{goal} |")
    p, load = result["provenance"], result.get("load_average", {})
    lines += [
        "",
        f"{p['cpu']}, nop {p['nop_version']} ({p['git_commit'] or 'no git'}); load average before/after {load.get('before')} / "
        f"{load.get('after')}",
    ]
    return "\n".join(lines)
