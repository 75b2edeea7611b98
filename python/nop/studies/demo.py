"""`nop demo`: the paper's experiment (Fig. 2) on the bundled xArm6 and models,
or on your robot (`--urdf`) with the models trained for it (`--models DIR`:
``DIR/<robot>_case{1,2}.onnx``, as train_fno.py names them).

20 s, D = 0.2 s, measurement noise σ = 0.005 on q and q̇, one seed for every
method (same initial state, same noise; numerical and Case 2 share the
schedule of gaps in [0.02, 0.1] s, Case 1 samples every h = 0.05 s):

- Numerical: RK4 over the delay line (our numerical predictor);
- Case 1: the neural M̂, trajectory over the horizon read between samples;
- Case 2: the neural P̂ at each sample, then the numerical flow;
- Picard (tol 1e-6): the paper's numerical baseline, for the speed comparison;
- Numerical, 20 ms step: the numerical predictor with RK4 steps of 20 ms
  (`predictor_step = 0.02`), the coarse classical baseline (see `nop pareto`);
- Numerical, uniform: the numerical predictor on Case 1's schedule, Case 1's
  like-for-like reference.

Writes the four-panel figure (`figure.png`, `figure.pdf`), `results.json`
(every metric, the configuration, the models' cards and hashes, the runtime
and the machine) and `table.md`, and prints the table. A neural row whose
model is missing, or whose card does not fit the robot (joint names, dynamics
hash), dt or D, is left out with a note saying why.
"""

from __future__ import annotations

import json
import time
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from nop.config import Config, atomic_write_text
from nop.errors import DivergenceError
from nop.machine import provenance
from nop.operators.export import models_that_fit
from nop.simulation import Sampling, SimResult, describe_robot, simulate
from nop.studies.report import StudyResult

# (method, predictor, schedule, config changes)
PLAN = [
    ("Numerical", "numerical", "bounded", {}),
    ("Case 1", "case1", "uniform", {}),
    ("Case 2", "case2", "bounded", {}),
    ("Picard (tol 1e-6)", "picard", "bounded", {}),
    # Case 1's own schedule with the numerical predictor: the like-for-like reference for Case 1.
    ("Numerical, uniform", "numerical", "uniform", {}),
    # The coarse classical baseline: 10 RK4 steps of 20 ms instead of 200 of 1 ms.
    ("Numerical, 20 ms step", "numerical", "bounded", {"predictor_step": 0.02}),
]
IN_FIGURE = ("Numerical", "Case 1", "Case 2")


def _sampling(kind: str) -> Sampling:
    return Sampling.uniform(0.05) if kind == "uniform" else Sampling.paper()


def _rms(a) -> float:
    import numpy as np

    return float(np.sqrt(np.mean(np.asarray(a) ** 2))) if len(a) else float("nan")


@dataclass(frozen=True)
class DemoOptions:
    """`nop demo`'s flags: the robot (``urdf``, ``lock``; default the bundled xArm6), its
    models (``models`` DIR; default the bundled ones), the run (``duration`` and ``noise_std``
    default to `Config()`'s) and the plant (None: nop's RK4; ``"mujoco"``, ``"mujoco-balanced"``)."""

    out: Path = Path("out/demo")
    duration: float | None = None
    seed: int = 0
    noise_std: float | None = None
    urdf: str | None = None
    models: str | None = None
    plant: str | None = None
    lock: dict[str, float] | None = None
    progress: bool = True
    bag: Path | None = None
    """Also write the Case 2 run (the Numerical one without a Case 2 model) as a rosbag2
    folder here (`nop.logs.write`; ``.mcap`` … a folder, MCAP storage; ``nop demo --bag``)."""


@dataclass
class DemoResult(StudyResult):
    """``data`` is results.json: one row per method (``rows``), the robot, the configuration,
    the models' cards and hashes, the runtime and the machine; ``table`` is table.md."""

    @property
    def rows(self) -> list[dict[str, Any]]:
        return list(self.data["rows"])

    @property
    def config(self) -> dict[str, Any]:
        return dict(self.data["config"])


def run(options: DemoOptions) -> DemoResult:
    """The paper's experiment as `options` say; writes figure.png/.pdf, results.json and table.md
    into ``options.out``."""
    from nop import Robot
    from nop.errors import config_error

    if options.lock and not options.urdf:
        raise config_error("lock", options.lock, "--lock with --urdf PATH (the bundled xArm6 is used as published)")
    if options.lock and options.plant:
        raise config_error("lock", options.lock, f"no --lock with --plant {options.plant} (the MuJoCo plant reads the URDF as published)")
    robot = Robot.from_urdf(options.urdf, locked_joints=options.lock) if options.urdf else Robot.xarm6()
    if options.progress:
        cfg = Config()
        duration = cfg.duration if options.duration is None else options.duration
        noise_std = cfg.noise_std_q if options.noise_std is None else options.noise_std
        print(
            f"nop demo: the paper's experiment on {robot.name} ({robot.nv} joints), {duration:g} s, D = {cfg.delay:g} s, "
            f"σ = {noise_std:g}, seed {options.seed}" + (f", plant {options.plant}" if options.plant else "")
        )
    return experiment(
        options.out, options.duration, options.seed, options.progress, options.noise_std, robot, options.models, options.plant, options.bag
    )


def experiment(  # noqa: PLR0913 — the experiment's options one by one (DemoOptions' fields), as its callers pass them
    out: Path,
    duration: float | None = None,
    seed: int = 0,
    progress: bool = True,
    noise_std: float | None = None,
    robot=None,
    models: str | Path | None = None,
    plant: Any = None,
    bag: Path | None = None,
) -> DemoResult:
    """The paper's experiment on `robot` (default the bundled xArm6) with the models of the
    folder `models` (default the bundled ones); `duration` and `noise_std` (σ on q and q̇)
    default to `Config()`'s, the torque clip to the robot's URDF effort limits for a robot
    of your own (`Config.for_robot`). With `bag`, the Case 2 run (else the Numerical one) is
    also written there as a rosbag2 (`nop.logs.write`), named in ``data["bag"]``."""
    from nop import Robot, runtime_info
    from nop.studies import plots

    robot = robot or Robot.xarm6()
    cfg = Config().for_robot(robot)
    cfg = cfg.replace(
        duration=cfg.duration if duration is None else duration,
        noise_std_q=cfg.noise_std_q if noise_std is None else noise_std,
        noise_std_v=cfg.noise_std_v if noise_std is None else noise_std,
    ).validate(robot)
    paths, notes = models_that_fit(robot, cfg, models)
    runs: dict[str, SimResult] = {}
    rows = []
    for name, predictor, kind, changes in PLAN:
        case = {"case1": 1, "case2": 2}.get(predictor)
        if case is not None and case not in paths:
            continue
        try:
            r, row = _method(robot, cfg, name, predictor, kind, changes, paths.get(case) if case is not None else None, seed, plant)
        except DivergenceError as e:
            notes.append(f"{name} left out: {e}")
            continue
        runs[name] = r
        rows.append(row)
        if progress:
            print(f"  {name:<22} {row['wall_s']:5.2f} s", flush=True)
    _speedups(rows)
    out.mkdir(parents=True, exist_ok=True)
    fig = plots.figure({k: runs[k] for k in IN_FIGURE if k in runs}, tracking_window=min(10.0, cfg.duration))
    files = plots.save(fig, out / "figure")
    table = format_table(rows)
    result = {
        "rows": rows,
        "robot": describe_robot(robot),
        "notes": notes,
        "config": cfg.to_dict(),
        "seed": seed,
        "plant": "nop" if plant is None else str(plant),
        "metric_notes": _metric_notes(min(1.0, cfg.duration / 2), min(1.0, cfg.duration)),
        "models": _models_used(paths),
        "onnxruntime": runtime_info(),
        "provenance": provenance(),
    }
    if bag is not None:
        from nop import logs

        method = "Case 2" if "Case 2" in runs else "Numerical"
        result["bag"] = {"path": str(logs.write(runs[method], bag, robot=robot)), "method": method, "topics": dict(logs.TOPICS)}
        files = [*files, Path(bag)]
    atomic_write_text(out / "results.json", json.dumps(result, indent=2))
    atomic_write_text(out / "table.md", table + "\n")
    return DemoResult(result, table, [*files, out / "results.json", out / "table.md"])


def _method(robot, cfg: Config, name: str, predictor: str, kind: str, changes: dict, model, seed: int, plant) -> tuple[SimResult, dict]:  # noqa: PLR0913 — one PLAN entry and the run it belongs to
    """One method's run, with the same run without measurement noise, and its row."""
    run_cfg = cfg.replace(**changes)
    skip, window = min(1.0, cfg.duration / 2), min(1.0, cfg.duration)
    start = time.perf_counter()
    r = simulate(robot=robot, config=run_cfg, seed=seed, predictor=predictor, sampling=_sampling(kind), model=model, plant=plant)
    wall = time.perf_counter() - start
    # The same run without measurement noise isolates the predictor's own error.
    clean = simulate(
        robot=robot,
        config=run_cfg.replace(noise_std_q=0.0, noise_std_v=0.0),
        seed=seed,
        predictor=predictor,
        sampling=_sampling(kind),
        model=model,
        plant=plant,
    )
    m, first = r.metrics(skip=skip), r.metrics(until=window)
    row = {
        "method": name,
        "predictor": predictor,
        "sampling": r.sampling.to_dict(),
        "config_changes": changes,
        "rms_tracking_error": m["rms_tracking_error"],
        "rms_position_prediction_error_first_1s": first["rms_position_prediction_error"],
        "max_position_prediction_error_first_1s": first["max_position_prediction_error"],
        "rms_state_prediction_error_first_1s": first["rms_state_prediction_error"],
        "rms_position_prediction_error": m["rms_position_prediction_error"],
        "rms_state_prediction_error": m["rms_state_prediction_error"],
        "rms_position_prediction_error_noise_free": clean.metrics(skip=skip)["rms_position_prediction_error"],
        "predictor_median_ms": m["predictor_median_ms"],
        "predictor_p99_ms": m["predictor_p99_ms"],
        "samples": m["samples"],
        "wall_s": wall,
        "notes": r.notes,
    }
    return r, row


def _speedups(rows: list[dict[str, Any]]) -> None:
    """Each row's speed-ups against the exact predictors on the paper's schedule (found by what
    they run, not by label; NaN when that baseline diverged)."""

    def baseline(predictor: str) -> float:
        found = [r for r in rows if r["predictor"] == predictor and r["sampling"]["kind"] == "bounded" and not r["config_changes"]]
        return found[0]["predictor_median_ms"] if found else float("nan")

    numerical, picard = baseline("numerical"), baseline("picard")
    for row in rows:
        row["speedup_vs_numerical"] = numerical / row["predictor_median_ms"]
        row["speedup_vs_picard"] = picard / row["predictor_median_ms"]


def _models_used(paths: dict[int, Path]) -> dict[str, Any]:
    from nop import ModelCard

    used = {}
    for case, path in paths.items():
        card = ModelCard.load(path).to_dict()
        used[f"case{case}"] = {
            "path": str(path),
            "onnx_sha256": card["onnx_sha256"],
            "architecture": card["architecture"],
            "metrics": card["metrics"],
        }
    return used


def _metric_notes(skip: float, window: float) -> dict[str, str]:
    return {
        "rms_tracking_error": f"RMS of |X − X_d| over q and q̇ after the first {skip:g} s (the paper's panel c)",
        "rms_position_prediction_error_first_1s": f"RMS of ‖Ẑ_q(t) − q(t + D)‖ over the joint positions for t in [0, {window:g}) s: "
        "the paper's prediction error, as its evaluation code computes panel d",
        "max_position_prediction_error_first_1s": "the largest of the same",
        "rms_state_prediction_error_first_1s": "RMS of ‖Ẑ(t) − X(t + D)‖ over q and q̇, same window (panel d's label)",
        "rms_position_prediction_error": f"the paper's prediction error after the first {skip:g} s",
        "rms_state_prediction_error": f"the full-state prediction error after the first {skip:g} s",
        "rms_position_prediction_error_noise_free": "the paper's prediction error after the first second in the same run "
        "without measurement noise: the predictor's own error",
        "predictor_median_ms": "wall time of one predictor evaluation inside the loop (one core)",
        "noise": "Gaussian, independent per sample and component: σ_q on each q_j (rad), σ_q̇ on each q̇_j (rad/s)",
    }


def format_table(rows: list[dict[str, Any]]) -> str:
    lines = [
        "| method | sampling | RMS tracking error | RMS prediction error, first 1 s (paper's panel d) | max, first 1 s | "
        "RMS full-state prediction error, first 1 s | RMS prediction error | same, no noise | "
        "predictor median | predictor p99 | speedup vs numerical | speedup vs Picard |",
        "| --- | --- | --- | --- | --- | --- | --- | --- | --- | --- | --- | --- |",
    ]
    for r in rows:
        s = r["sampling"]
        sampling = f"uniform {s['h']:g} s" if "h" in s else f"gaps {s.get('h_min', 0):g}–{s.get('h_max', 0):g} s"
        lines.append(
            f"| {r['method']} | {sampling} | {r['rms_tracking_error']:.4f} | {r['rms_position_prediction_error_first_1s']:.4f} | "
            f"{r['max_position_prediction_error_first_1s']:.4f} | {r['rms_state_prediction_error_first_1s']:.4f} | "
            f"{r['rms_position_prediction_error']:.4f} | {r['rms_position_prediction_error_noise_free']:.1e} | "
            f"{r['predictor_median_ms']:.3f} ms | {r['predictor_p99_ms']:.3f} ms | "
            f"{r['speedup_vs_numerical']:.2f}× | {r['speedup_vs_picard']:.2f}× |"
        )
    return "\n".join(lines)
