"""MuJoCo against nop, all in one run (issue 25's closing figures): the UR5's agreement (q̈,
RK4 steps, the closed loop), the balanced xArm6's mismatch (q̈, tracking, the exact predictor's
error), and the vector env's throughput against MuJoCo's rollout (`nop bench --gym`).

    python scripts/mujoco_report.py [--out mujoco_report.json] [--quick]

Needs the test extra (mujoco, example-robot-data for the UR5). The table, and the record (JSON,
written atomically) with the configuration, versions and git commit."""

from __future__ import annotations

import json
import time
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from nop import _core
from nop.config import Config, atomic_write_text
from nop.machine import provenance
from nop.studies.example_robots import UR5, example_robot
from nop.studies.report import StudyResult


@dataclass(frozen=True)
class MujocoReportOptions:
    """What `run` measures."""

    out: Path = Path("mujoco_report.json")
    """The JSON record written."""
    states: int = 200
    """Random states at which q̈ is compared."""
    duration: float = 3.0
    """Simulated seconds of the noise-free closed loops."""
    num_envs: int = 64
    """Arms of the throughput run."""
    steps: int = 1000
    """Steps of the throughput run."""
    repeats: int = 5
    """Timed repeats of the throughput run."""
    progress: bool = True
    """Print the table and the file written."""


QUICK = {"states": 20, "duration": 2.0, "num_envs": 16, "steps": 300, "repeats": 2}
"""The options of ``--quick``: fewer states, shorter runs, 16 arms × 300 steps."""


@dataclass
class MujocoReportResult(StudyResult):
    """``data`` is the JSON record: ``ur5`` (q̈ and RK4 relative differences, the noise-free
    loop), ``xarm6_balanced`` (q̈, the noise-free loop's tracking and prediction errors),
    ``throughput`` (env-steps/s of both and their ratio), versions, provenance and wall time."""


def _relative(a: np.ndarray, b: np.ndarray) -> float:
    return float(np.linalg.norm(a - b) / max(float(np.linalg.norm(b)), 1e-300))


def _qdd(plant: Any, states: int, seed: int, q_range: float, v_range: float, tau_range: float) -> dict[str, Any]:
    """MuJoCo's q̈ against nop's ABA at random states: the relative differences' max and median."""
    rng, robot, n = np.random.default_rng(seed), plant.robot, plant.nv
    out = []
    for _ in range(states):
        q, v, tau = rng.uniform(-q_range, q_range, n), rng.uniform(-v_range, v_range, n), rng.uniform(-tau_range, tau_range, n)
        out.append(_relative(plant.forward_dynamics(q, v, tau), robot.aba(q, v, tau)))
    return {"states": states, "max": max(out), "median": float(np.median(out))}


def _rk4(path: Path, steps: int) -> dict[str, float]:
    from nop.adapters.mujoco_plant import MujocoPlant

    rng, plant = np.random.default_rng(1), MujocoPlant(path)
    robot, n = plant.robot, plant.nv
    x = np.concatenate([rng.uniform(-1, 1, n), rng.uniform(-1, 1, n)])
    y = plant.reset(x)
    first = None
    for k in range(steps):
        tau = robot.gravity(x[:n]) + rng.uniform(-5, 5, n)
        x, y = robot.rk4_step(x, tau, plant.config.dt), plant.step(tau)
        if k == 0:
            first = _relative(y, x)
    return {"after_1_step": float(first or 0.0), f"after_{steps}_steps": _relative(y, x)}


def _loops(plant: Any, robot: _core.Robot, config: Config) -> dict[str, float]:
    from nop.adapters.mujoco_plant import simulate_mujoco
    from nop.simulation import simulate

    r, ref = simulate_mujoco(plant, config=config, seed=0), simulate(robot, config, seed=0)
    m, m_ref = r.metrics(skip=1.0), ref.metrics(skip=1.0)
    return {
        "max_abs_state_difference": float(np.abs(r.x - ref.x).max()),
        "rms_tracking_after_1s_mujoco": m["rms_tracking_error"],
        "rms_tracking_after_1s_nop": m_ref["rms_tracking_error"],
        "rms_position_prediction_error_mujoco": m["rms_position_prediction_error"],
        "rms_position_prediction_error_nop": m_ref["rms_position_prediction_error"],
    }


def _throughput(options: MujocoReportOptions) -> dict[str, Any]:
    from nop.studies import gym_bench

    gym = gym_bench.run(num_envs=options.num_envs, steps=options.steps, repeats=options.repeats)
    return {
        "num_envs": options.num_envs,
        "steps": options.steps,
        "threads": gym["threads"],
        "mujoco_env_steps_per_s": gym["mujoco"]["env_steps_per_s"],
        "nop_env_steps_per_s": {k: v["env_steps_per_s"] for k, v in gym["nop"].items()},
        "ratio_vs_mujoco": gym["ratio_vs_mujoco"],
        "goal_ratio": gym["goal_ratio"],
    }


def format_table(report: dict[str, Any]) -> str:
    """The record's figures as a Markdown table, with the versions above it."""
    u, x, t = report["ur5"], report["xarm6_balanced"], report["throughput"]
    uq, ur, ul = u["qdd_relative_difference"], u["rk4_relative_difference"], u["closed_loop_noise_free"]
    xq, xl = x["qdd_relative_difference"], x["closed_loop_noise_free"]
    p, states, duration = report["provenance"], uq["states"], ul["duration_s"]
    lines = [
        f"MuJoCo {report['mujoco_version']} against nop {p['nop_version']} ({p['git_commit']}), one run",
        "",
        "| check | result |",
        "| --- | --- |",
        f"| UR5 q̈, {states} states: relative difference max / median | {uq['max']:.1e} / {uq['median']:.1e} |",
        f"| UR5 RK4 steps: after 1 / 1000 | {ur['after_1_step']:.1e} / {ur['after_1000_steps']:.1e} |",
        f"| UR5 closed loop {duration:g} s noise-free: max abs state difference | {ul['max_abs_state_difference']:.1e} |",
        f"| balanced xArm6 q̈, {states} states: max / median | {xq['max']:.1e} / {xq['median']:.1e} |",
        f"| balanced xArm6 {duration:g} s: rms tracking after 1 s, MuJoCo / nop | "
        f"{xl['rms_tracking_after_1s_mujoco']:.4f} / {xl['rms_tracking_after_1s_nop']:.4f} |",
        f"| balanced xArm6: exact predictor's rms position error, MuJoCo / nop | "
        f"{xl['rms_position_prediction_error_mujoco']:.1e} / {xl['rms_position_prediction_error_nop']:.1e} |",
    ]
    for name, ratio in t["ratio_vs_mujoco"].items():
        lines.append(f"| throughput, {name} ({t['num_envs']} arms, {t['threads']} threads) | {ratio:.2f}× MuJoCo |")
    return "\n".join(lines)


def run(options: MujocoReportOptions) -> MujocoReportResult:
    """Every figure, in this one process; writes the record to ``options.out``."""
    import mujoco

    from nop.adapters.mujoco_plant import MujocoPlant

    start = time.perf_counter()
    quiet = Config(duration=options.duration, noise_std_q=0.0, noise_std_v=0.0)
    ur5_path = example_robot(UR5)
    ur5 = MujocoPlant(ur5_path)
    xarm = MujocoPlant(robot=_core.Robot.xarm6(), balance_inertia=True)
    loop = {"duration_s": options.duration}
    report: dict[str, Any] = {
        "mujoco_version": mujoco.__version__,
        "provenance": provenance(),
        "ur5": {
            "urdf": str(ur5_path),
            "qdd_relative_difference": _qdd(ur5, options.states, 0, np.pi, 3.0, 50.0),
            "rk4_relative_difference": _rk4(ur5_path, 1000),
            "closed_loop_noise_free": {**loop, **_loops(ur5, ur5.robot, quiet)},
        },
        "xarm6_balanced": {
            "balanced_links": xarm.balanced_links,
            "qdd_relative_difference": _qdd(xarm, options.states, 0, 3.0, 3.0, 3.0),
            "closed_loop_noise_free": {**loop, **_loops(xarm, _core.Robot.xarm6(), quiet)},
        },
    }
    report["throughput"] = _throughput(options)
    report["wall_s"] = time.perf_counter() - start
    out = Path(options.out)
    atomic_write_text(out, json.dumps(report, indent=2) + "\n")
    table = format_table(report)
    if options.progress:
        print(table + f"\n\nwrote {out} ({report['wall_s']:.0f} s)")
    return MujocoReportResult(report, table, [out])
