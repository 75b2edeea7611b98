"""MuJoCo against nop, all in one run (issue 25's closing figures): the UR5's agreement (q̈,
RK4 steps, the closed loop), the balanced xArm6's mismatch (q̈, tracking, the exact predictor's
error), and the vector env's throughput against MuJoCo's rollout (`nop bench --gym`).

    python scripts/mujoco_report.py [--out mujoco_report.json] [--quick]

Needs the test extra (mujoco, example-robot-data for the UR5). Prints a table and writes the
figures with the configuration, versions and git commit (atomically)."""

from __future__ import annotations

import argparse
import importlib.metadata
import json
import sys
import time
from pathlib import Path
from typing import Any

import numpy as np

import nop
from nop.adapters.mujoco_plant import MujocoPlant, simulate_mujoco
from nop.config import atomic_write_text
from nop.machine import provenance
from nop.studies import gym_bench


def _ur5() -> Path:
    try:
        dist = importlib.metadata.distribution("example-robot-data")
    except importlib.metadata.PackageNotFoundError:
        sys.exit("example-robot-data is not installed (pip install example-robot-data; the test extra has it)")
    found = [Path(str(dist.locate_file(f))) for f in dist.files or [] if str(f).endswith("ur_description/urdf/ur5_robot.urdf")]
    if not found:
        sys.exit("example-robot-data has no ur_description/urdf/ur5_robot.urdf")
    return found[0]


def _relative(a: np.ndarray, b: np.ndarray) -> float:
    return float(np.linalg.norm(a - b) / max(float(np.linalg.norm(b)), 1e-300))


def _qdd(plant: MujocoPlant, states: int, seed: int, q_range: float, v_range: float, tau_range: float) -> list[float]:
    rng, robot, n = np.random.default_rng(seed), plant.robot, plant.nv
    out = []
    for _ in range(states):
        q, v, tau = rng.uniform(-q_range, q_range, n), rng.uniform(-v_range, v_range, n), rng.uniform(-tau_range, tau_range, n)
        out.append(_relative(plant.forward_dynamics(q, v, tau), robot.aba(q, v, tau)))
    return out


def _rk4(path: Path, steps: int) -> dict[str, float]:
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


def _loops(plant: MujocoPlant, robot: nop.Robot, config: nop.Config) -> dict[str, float]:
    r, ref = simulate_mujoco(plant, config=config, seed=0), nop.simulate(robot, config, seed=0)
    m, m_ref = r.metrics(skip=1.0), ref.metrics(skip=1.0)
    return {
        "max_abs_state_difference": float(np.abs(r.x - ref.x).max()),
        "rms_tracking_after_1s_mujoco": m["rms_tracking_error"],
        "rms_tracking_after_1s_nop": m_ref["rms_tracking_error"],
        "rms_position_prediction_error_mujoco": m["rms_position_prediction_error"],
        "rms_position_prediction_error_nop": m_ref["rms_position_prediction_error"],
    }


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--out", type=Path, default=Path("mujoco_report.json"))
    parser.add_argument("--quick", action="store_true", help="fewer states, shorter runs, 16 arms × 300 steps")
    a = parser.parse_args()
    import mujoco

    start = time.perf_counter()
    states, duration = (20, 2.0) if a.quick else (200, 3.0)
    quiet = nop.Config(duration=duration, noise_std_q=0.0, noise_std_v=0.0)
    ur5_path = _ur5()
    ur5 = MujocoPlant(ur5_path)
    xarm = MujocoPlant(robot=nop.Robot.xarm6(), balance_inertia=True)
    ur5_qdd = _qdd(ur5, states, 0, np.pi, 3.0, 50.0)
    xarm_qdd = _qdd(xarm, states, 0, 3.0, 3.0, 3.0)
    report: dict[str, Any] = {
        "mujoco_version": mujoco.__version__,
        "provenance": provenance(),
        "ur5": {
            "urdf": str(ur5_path),
            "qdd_relative_difference": {"states": states, "max": max(ur5_qdd), "median": float(np.median(ur5_qdd))},
            "rk4_relative_difference": _rk4(ur5_path, 1000),
            "closed_loop_noise_free": {"duration_s": duration, **_loops(ur5, ur5.robot, quiet)},
        },
        "xarm6_balanced": {
            "balanced_links": xarm.balanced_links,
            "qdd_relative_difference": {"states": states, "max": max(xarm_qdd), "median": float(np.median(xarm_qdd))},
            "closed_loop_noise_free": {"duration_s": duration, **_loops(xarm, nop.Robot.xarm6(), quiet)},
        },
    }
    steps, envs, repeats = (300, 16, 2) if a.quick else (1000, 64, 5)
    gym = gym_bench.run(num_envs=envs, steps=steps, repeats=repeats)
    report["throughput"] = {
        "num_envs": envs,
        "steps": steps,
        "threads": gym["threads"],
        "mujoco_env_steps_per_s": gym["mujoco"]["env_steps_per_s"],
        "nop_env_steps_per_s": {k: v["env_steps_per_s"] for k, v in gym["nop"].items()},
        "ratio_vs_mujoco": gym["ratio_vs_mujoco"],
        "goal_ratio": gym["goal_ratio"],
    }
    report["wall_s"] = time.perf_counter() - start
    atomic_write_text(a.out, json.dumps(report, indent=2) + "\n")

    u, x, t = report["ur5"], report["xarm6_balanced"], report["throughput"]
    uq, ur, ul = u["qdd_relative_difference"], u["rk4_relative_difference"], u["closed_loop_noise_free"]
    xq, xl = x["qdd_relative_difference"], x["closed_loop_noise_free"]
    p = report["provenance"]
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
        lines.append(f"| throughput, {name} ({envs} arms, {t['threads']} threads) | {ratio:.2f}× MuJoCo |")
    print("\n".join(lines) + f"\n\nwrote {a.out} ({report['wall_s']:.0f} s)")


if __name__ == "__main__":
    main()
