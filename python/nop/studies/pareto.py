"""`nop pareto`: accuracy against latency for every predictor, in one run on one core.

The question a reviewer asks first: at equal accuracy, which predictor is
fastest, and at equal latency, which is most accurate? For each variant:

- ``numerical`` at every whole number of RK4 steps over the horizon that a
  step of whole ticks gives (`Config.predictor_step` k ticks: ⌈N/k⌉ steps;
  for each count the smallest such k, so the steps are as even as they can
  be): at D = 0.2 s and dt = 1 ms, 1 (the exact predictor) to 200 ms steps,
  28 counts from 200 down to 1;
- ``picard`` (the paper's baseline) at every tolerance 1e-2 … 1e-8 on every
  grid of 1 (the plant's), 2, 5, 10, 20 and 50 ms, so that its best setting at
  each accuracy is on the plot;
- every shipped neural operator whose card matches the delay, and every
  ``--model`` file given;

it measures, on this machine, one thread:

- **accuracy on fresh pairs** of the paper's data distribution
  (`nop.rollouts`, seed 1000, σ = 0.01): the prediction P̂(0) against the
  exact label P(0), as the z-scored MSE (per channel, σ of the evaluation
  labels; the paper's figure), the relative L2 error ‖P̂ − P‖/‖P‖, the RMS
  position error √mean‖P̂_q − P_q‖² (rad) and the largest error of any
  component; plus the forward-dynamics (ABA) calls per evaluation;
- **the closed loop of the paper's experiment** (seed 0, σ = 0.005, gaps in
  [0.02, 0.1] s, for Case 1 uniform h): the RMS tracking error after 1 s,
  the paper's prediction error (RMS of ‖Ẑ_q(t) − q(t + D)‖ over the first
  second) and the latency of every predictor evaluation inside the compiled
  loop (median, p99).

A variant is on the Pareto front when no other variant is both at most as
slow (median latency in the loop) and at most as wrong (z-scored MSE), and
strictly better in one. Writes ``pareto-D<delay in ms>ms.{md,json,png,pdf}``.
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from nop import _core
from nop.config import Config, atomic_write_text
from nop.errors import DivergenceError, NopError
from nop.metrics import SIGMA_EVALUATION, accuracy, label_sigma
from nop.studies.report import StudyResult

PICARD_TOLERANCES = (1e-2, 1e-3, 1e-4, 1e-5, 1e-6, 1e-7, 1e-8)
PICARD_STEPS_MS = (1, 2, 5, 10, 20, 50)
QUICK_STEPS_MS = (1, 5, 20, 50)
QUICK_TOLERANCES = (1e-2, 1e-4, 1e-6)


@dataclass
class Variant:
    """One predictor setting: a name for the table and how to run it."""

    label: str
    family: str  # "numerical", "picard" or "neural"
    predictor: str
    config_changes: dict[str, Any] = field(default_factory=dict)
    model: str | None = None
    case: int | None = None


def numerical_steps(n_steps: int) -> list[int]:
    """Predictor steps k (ticks) giving every distinct RK4 step count ⌈N/k⌉ over a horizon of
    `n_steps` = N ticks, the smallest k for each count (the evenest split), finest first."""
    by_count: dict[int, int] = {}
    for k in range(1, max(n_steps, 1) + 1):
        by_count.setdefault(-(-max(n_steps, 1) // k), k)
    return sorted(by_count.values())


def variants(
    delay: float, quick: bool, models: list[str], robot: Any = None, config: Config | None = None, models_dir: str | None = None
) -> tuple[list[Variant], list[str]]:
    """The variants to measure at `delay`, and notes on neural models left out: the bundled
    models (or those of `robot` in `models_dir`) and the files `models`, each kept only when
    its card fits `robot` (default the xArm6) and `config` at `delay`."""
    from nop import ConfigError, ModelCard
    from nop.operators.export import bundled_optional, model_for

    out: list[Variant] = []
    dt = Config().dt
    n_steps = int(round(delay / dt))
    for ms in QUICK_STEPS_MS if quick else numerical_steps(n_steps):
        if ms > 1 and ms > n_steps:
            continue
        label = "numerical, exact (1 ms)" if ms == 1 else f"numerical, {ms} ms step"
        out.append(Variant(label, "numerical", "numerical", {"predictor_step": ms * dt}))
    if quick:
        for tol in QUICK_TOLERANCES:
            out.append(Variant(f"picard, tol {tol:.0e}", "picard", "picard", {"picard_tolerance": tol}))
    else:
        # Picard's two knobs, tolerance and grid, crossed: its best setting at each accuracy.
        for ms in (m for m in PICARD_STEPS_MS if m <= max(n_steps, 1)):
            for tol in PICARD_TOLERANCES:
                label = f"picard, tol {tol:.0e}" + ("" if ms == 1 else f", {ms} ms step")
                out.append(Variant(label, "picard", "picard", {"picard_tolerance": tol, "predictor_step": ms * dt}))
    robot = robot or _core.Robot.xarm6()
    config = (config or Config()).replace(delay=delay)
    own = [model_for(robot, case, models_dir) for case in (2, 1)]
    own += [p for p in (model_for(robot, "residual", models_dir) if models_dir else bundled_optional("residual"),) if p is not None]
    paths = [str(p) for p in own if models_dir is None or p.is_file()] + [str(Path(m)) for m in models]
    notes = [f"{p.name}: no such model in {models_dir}" for p in own if models_dir is not None and not p.is_file()]
    for path in paths:
        card = ModelCard.load(path)
        if abs(card.delay - delay) > 1e-9:
            notes.append(f"{Path(path).name}: trained for D = {card.delay:g} s, not measured at D = {delay:g} s")
            continue
        try:
            card.check(robot, config, card.case)
        except ConfigError as e:
            notes.append(f"{Path(path).name}: does not fit {robot.name} ({e}); not measured")
            continue
        case = card.case
        name = card.name or Path(path).stem
        if card.coarse_step is not None:
            label = f"residual: {card.coarse_step * 1000:g} ms step + R̂ ({name})"
            out.append(Variant(label, "neural", "residual", {}, model=path, case=case))
            continue
        kind = "P̂" if case == 2 else "M̂"
        out.append(Variant(f"case{case} {kind} ({name})", "neural", f"case{case}", {}, model=path, case=case))
    return out, notes


def _accuracy(prediction: np.ndarray, label: np.ndarray, sigma: np.ndarray, nv: int) -> dict[str, float]:
    """`nop.metrics.accuracy` and the position RMS error (rad)."""
    err = prediction - label
    return {**accuracy(prediction, label, sigma), "position_rms_error": float(np.sqrt(np.mean(np.sum(err[:, :nv] ** 2, axis=1))))}


def _evaluate_pairs(v: Variant, robot: Any, config: Config, data: Any, budget_s: float) -> dict[str, Any]:
    """The variant's predictions on the evaluation pairs (as many as `budget_s` allows, ≥ 1)."""
    nv = robot.nv
    if v.case == 1:
        from nop import Operator

        op = Operator(v.model, case=1, threads=1)
        preds, spent = [], 0.0
        for i in range(len(data)):
            start = time.perf_counter()
            preds.append(op(data.measurement[i], data.input_history[i], data.reference[i])[0])
            spent += time.perf_counter() - start
            if spent >= budget_s:
                break
        return {"prediction": np.array(preds), "dynamics_calls": 0.0}
    history = np.ascontiguousarray(data.input_history, dtype=np.float64).reshape(-1, nv)
    out = _core.predict_pairs(
        robot,
        config,
        v.predictor,
        np.ascontiguousarray(data.measurement, dtype=np.float64),
        history,
        model=v.model,
        threads=1,
        max_seconds=budget_s,
    )
    return {"prediction": out["prediction"], "dynamics_calls": float(np.mean(out["dynamics_calls"]))}


# What each field of a row measures (written with every result).
DEFINITIONS = {
    "zscored_mse": "mean over pairs and the 2nv channels of ((P̂(0) − P(0)) / σ)², σ per channel of the evaluation labels",
    "relative_l2": "‖P̂(0) − P(0)‖ / ‖P(0)‖ over all pairs (Frobenius norms)",
    "position_rms_error": "√ mean over pairs of ‖P̂_q(0) − P_q(0)‖², rad",
    "max_abs_error": "largest |P̂(0) − P(0)| of any component, rad or rad/s",
    "dynamics_calls": "forward-dynamics (ABA) evaluations per prediction, mean over the pairs",
    "rms_tracking_error": "RMS of |X − X_d| after the first second of the paper's experiment",
    "prediction_error_first_1s": "RMS of ‖Ẑ_q(t) − q(t + D)‖ over the first second (the paper's panel d)",
    "latency": "wall time of each predictor evaluation inside the compiled loop, one thread",
    "front": "no other variant has both lower-or-equal latency median and lower-or-equal z-scored MSE, one strictly",
}


def _evaluation_pairs(robot: Any, config: Config, pairs: int) -> Any:
    """The fresh pairs every variant is scored on (seed 1000), or why they cannot be made."""
    from nop.dataset import rollouts

    try:
        return rollouts(n=pairs, seed=1000, config=config, robot=robot, progress=False)
    except DivergenceError as e:
        raise DivergenceError(
            f"the evaluation rollouts diverge at D = {config.delay:g} s with measurement noise σ = {config.noise_std_q:g} ({e}); "
            "long delays amplify noise: try a smaller --data-noise-std (and --noise-std)"
        ) from e


def _pairs_row(v: Variant, robot: Any, config: Config, data: Any, label: np.ndarray, sigma: np.ndarray, budget_s: float) -> dict[str, Any]:
    """The variant's accuracy on the evaluation pairs (NaN with the reason when it cannot predict them)."""
    try:
        ev = _evaluate_pairs(v, robot, config, data, budget_s)
    except NopError as e:
        return {
            "zscored_mse": float("nan"),
            "relative_l2": float("nan"),
            "position_rms_error": float("nan"),
            "max_abs_error": float("nan"),
            "pairs": 0,
            "dynamics_calls": float("nan"),
            "accuracy_error": str(e),
        }
    p = ev["prediction"]
    return {**_accuracy(p, label[: len(p)], sigma, robot.nv), "pairs": int(len(p)), "dynamics_calls": ev["dynamics_calls"]}


def _loop_row(v: Variant, robot: Any, config: Config, duration: float) -> dict[str, Any]:
    """The variant in the closed loop: tracking, first-second prediction error and latency."""
    from nop.simulation import Sampling, simulate

    sampling = Sampling.uniform(0.05) if v.case == 1 else Sampling.paper()
    row: dict[str, Any] = {"loop_sampling": "uniform 0.05 s" if v.case == 1 else "gaps 0.02–0.1 s"}
    try:
        r = simulate(robot=robot, config=config, predictor=v.predictor, sampling=sampling, seed=0, model=v.model)
    except DivergenceError as e:
        nan = float("nan")
        failed = {"rms_tracking_error": nan, "prediction_error_first_1s": nan, "latency_median_ms": nan, "latency_p99_ms": nan}
        return {**row, **failed, "diverged": str(e)}
    m, first = r.metrics(skip=min(1.0, duration / 2)), r.metrics(until=min(1.0, duration))
    return {
        **row,
        "rms_tracking_error": m["rms_tracking_error"],
        "prediction_error_first_1s": first["rms_position_prediction_error"],
        "latency_median_ms": m["predictor_median_ms"],
        "latency_p99_ms": m["predictor_p99_ms"],
        "diverged": None,
    }


def measure(  # noqa: PLR0913 — ParetoOptions' fields as keywords, each with its default
    delay: float | None = None,
    quick: bool = False,
    models: list[str] | None = None,
    pairs: int | None = None,
    duration: float | None = None,
    progress: bool = True,
    noise_std: float | None = None,
    data_noise_std: float | None = None,
    robot: Any = None,
    models_dir: str | None = None,
) -> dict[str, Any]:
    """Run the study at `delay` (default the paper's) on `robot` (default the bundled xArm6;
    the torque clip by `Config.for_robot`) and return every row, the front and the verdict.

    `noise_std` is the closed loop's measurement noise σ on q and q̇ (default
    `Config().noise_std_q`, the paper's figure), `data_noise_std` that of the
    rollouts that make the evaluation pairs (default `Config.paper_data()`'s). Long delays amplify noise: at
    D = 1 s this robot's loop with the paper's gains only holds noise-free."""
    from nop import runtime_info
    from nop.dataset import default_data_config
    from nop.machine import provenance

    # The core checks every value (ConfigError naming the field); the defaults are its own.
    robot = robot or _core.Robot.xarm6()
    paper, data_default = Config().for_robot(robot), default_data_config().for_robot(robot)
    delay = paper.delay if delay is None else delay
    noise_std = paper.noise_std_q if noise_std is None else noise_std
    data_noise_std = data_default.noise_std_q if data_noise_std is None else data_noise_std
    pairs = pairs if pairs is not None else (200 if quick else 2000)
    duration = duration if duration is not None else (4.0 if quick else paper.duration)
    budget_s = 1.0 if quick else 4.0
    started = time.perf_counter()
    data_config = data_default.replace(delay=delay, noise_std_q=data_noise_std, noise_std_v=data_noise_std)
    data = _evaluation_pairs(robot, data_config, pairs)
    label = np.asarray(data.prediction, dtype=np.float64)
    sigma = label_sigma(label)  # SIGMA_EVALUATION
    loop_config = paper.replace(delay=delay, duration=duration, noise_std_q=noise_std, noise_std_v=noise_std)
    found, notes = variants(float(delay), quick, list(models or []), robot, paper, models_dir)
    rows = []
    for v in found:
        t0 = time.perf_counter()
        row: dict[str, Any] = {
            "label": v.label,
            "family": v.family,
            "predictor": v.predictor,
            "config_changes": v.config_changes,
            "model": v.model,
        }
        row.update(_pairs_row(v, robot, data_config.replace(**v.config_changes), data, label, sigma, budget_s))
        row.update(_loop_row(v, robot, loop_config.replace(**v.config_changes), duration))
        row["wall_s"] = time.perf_counter() - t0
        rows.append(row)
        if progress:
            status = (
                f"diverged ({row['diverged']})" if row["diverged"] else f"{row['latency_median_ms']:.4f} ms, z-MSE {row['zscored_mse']:.2e}"
            )
            print(f"  {v.label:<34} {status}  [{row['wall_s']:.1f} s]", flush=True)
    front = pareto_front(rows)
    for row in rows:
        row["on_front"] = row["label"] in front
    result = {
        "robot": {
            "name": robot.name,
            "nv": robot.nv,
            "joint_names": list(robot.joint_names),
            "dynamics_hash": robot.dynamics_hash,
            **({"locked_joints": dict(robot.locked_joints)} if robot.locked_joints else {}),
            **({"mimic_joints": robot.mimic_joints} if robot.mimic_joints else {}),
        },
        "delay": float(delay),
        "quick": bool(quick),
        "rows": rows,
        "front": front,
        "verdict": verdict(rows),
        "notes": notes,
        "evaluation_data": {
            "pairs": pairs,
            "seed": 1000,
            "config": data_config.to_dict(),
            "options": data.metadata["options"],
            "sigma": SIGMA_EVALUATION,
            "sigma_per_channel": sigma.tolist(),
        },
        "closed_loop": {
            "config": loop_config.to_dict(),
            "seed": 0,
            "sampling": "gaps in [0.02, 0.1] s (case 1: uniform h)",
            "noise_std": noise_std,
        },
        "definitions": DEFINITIONS,
        "onnxruntime": runtime_info(),
        "provenance": provenance(),
        "wall_s": time.perf_counter() - started,
    }
    return result


def pareto_front(rows: list[dict[str, Any]]) -> list[str]:
    """Labels of the non-dominated rows in (latency median, z-scored MSE), both minimised."""
    ok = [r for r in rows if math.isfinite(r.get("latency_median_ms", float("nan"))) and math.isfinite(r.get("zscored_mse", float("nan")))]
    front = []
    for r in ok:
        dominated = any(
            o is not r
            and o["latency_median_ms"] <= r["latency_median_ms"]
            and o["zscored_mse"] <= r["zscored_mse"]
            and (o["latency_median_ms"] < r["latency_median_ms"] or o["zscored_mse"] < r["zscored_mse"])
            for o in ok
        )
        if not dominated:
            front.append(r["label"])
    return sorted(front, key=lambda label: next(r["latency_median_ms"] for r in ok if r["label"] == label))


def verdict(rows: list[dict[str, Any]]) -> list[str]:
    """One plain sentence per neural operator: on the front, or which classical variant dominates it and by how much."""
    classical = [r for r in rows if r["family"] != "neural" and math.isfinite(r["latency_median_ms"]) and math.isfinite(r["zscored_mse"])]
    lines = []
    for r in (r for r in rows if r["family"] == "neural"):
        if not (math.isfinite(r["latency_median_ms"]) and math.isfinite(r["zscored_mse"])):
            lines.append(f"{r['label']}: not measured ({r.get('diverged') or r.get('accuracy_error')}).")
            continue
        better = [c for c in classical if c["latency_median_ms"] <= r["latency_median_ms"] and c["zscored_mse"] <= r["zscored_mse"]]
        if not better:
            lines.append(f"{r['label']}: on the front (no classical variant is both as fast and as accurate).")
            continue
        # The dominating variant that is most accurate, then the fastest one at least as accurate.
        best = min(better, key=lambda c: (c["zscored_mse"], c["latency_median_ms"]))
        fastest = min(better, key=lambda c: c["latency_median_ms"])
        ratio = lambda c, r=r: "zero error" if c["zscored_mse"] == 0 else f"{r['zscored_mse'] / c['zscored_mse']:.3g}× lower z-scored MSE"
        lines.append(
            f"{r['label']}: dominated. {fastest['label']} is {r['latency_median_ms'] / fastest['latency_median_ms']:.3g}× faster "
            f"({fastest['latency_median_ms'] * 1e3:.3g} µs vs {r['latency_median_ms'] * 1e3:.3g} µs) at {ratio(fastest)}; "
            f"{best['label']} is {r['latency_median_ms'] / best['latency_median_ms']:.3g}× faster at {ratio(best)}."
        )
    return lines


def answer(result: dict[str, Any]) -> str:
    """The run's answer in two sentences, from its rows: the front, and where the learned predictors stand."""
    rows = result["rows"]
    front = sorted((r for r in rows if r.get("on_front")), key=lambda r: r["latency_median_ms"])
    neural = [r for r in rows if r["family"] == "neural"]
    on = [r["label"] for r in neural if r.get("on_front")]
    first = (
        f"On this run's machine the front of accuracy against latency at D = {result['delay']:g} s is "
        + ", ".join(f"{r['label']} ({r['latency_median_ms'] * 1e3:.3g} µs)" for r in front)
        + "."
    )
    if on:
        return f"{first} On it among the learned predictors: {', '.join(on)}."
    classical = [r for r in rows if r["family"] != "neural" and math.isfinite(r["latency_median_ms"]) and math.isfinite(r["zscored_mse"])]
    parts = []
    for r in neural:
        if not (math.isfinite(r["latency_median_ms"]) and math.isfinite(r["zscored_mse"])):
            continue
        better = [c for c in classical if c["latency_median_ms"] <= r["latency_median_ms"] and c["zscored_mse"] <= r["zscored_mse"]]
        if better:
            c = min(better, key=lambda c: c["latency_median_ms"])
            parts.append(f"{r['label']} by {c['label']} ({r['latency_median_ms'] / c['latency_median_ms']:.2g}× faster)")
    return f"{first} No learned predictor is on it: each is dominated, " + "; ".join(parts) + "."


def format_table(result: dict[str, Any]) -> str:
    lines = [
        f"Predictors at D = {result['delay']:g} s: accuracy on {result['evaluation_data']['pairs']} fresh pairs (seed 1000, "
        f"σ = {result['evaluation_data']['config']['noise_std_q']:g}), closed loop of the paper's experiment (seed 0, "
        f"σ = {result['closed_loop']['noise_std']:g}), latency inside the compiled loop on one thread. ★ = on the Pareto front.",
        "",
        "| predictor | front | latency median | p99 | ABA calls | z-scored MSE | relative L2 | position RMS error | max error | pairs | "
        "loop sampling | RMS tracking error | prediction error, first 1 s |",
        "| --- | --- | --- | --- | --- | --- | --- | --- | --- | --- | --- | --- | --- |",
    ]

    def f(x: float, fmt: str) -> str:
        return "—" if x is None or not math.isfinite(x) else format(x, fmt)

    for r in result["rows"]:
        lat = "diverged" if r["diverged"] else f"{r['latency_median_ms'] * 1e3:.1f} µs"
        calls = "—" if r["family"] == "neural" else f(r["dynamics_calls"], ".0f")
        lines.append(
            f"| {r['label']} | {'★' if r['on_front'] else ''} | {lat} | {f(r['latency_p99_ms'] * 1e3, '.1f')} µs | {calls} | "
            f"{f(r['zscored_mse'], '.2e')} | {f(r['relative_l2'] * 100, '.3g')} % | {f(r['position_rms_error'], '.2e')} | "
            f"{f(r['max_abs_error'], '.2e')} | {r['pairs']} | {r['loop_sampling']} | {f(r['rms_tracking_error'], '.4f')} | "
            f"{f(r['prediction_error_first_1s'], '.4f')} |"
        )
    failures: dict[str, list[str]] = {}
    for r in result["rows"]:
        for where, key in (("closed loop", "diverged"), ("fresh pairs", "accuracy_error")):
            if r.get(key):
                failures.setdefault(f"{where}: {r[key]}", []).append(r["label"])
    lines += ["", *[f"- {line}" for line in result["verdict"]], *[f"- {note}" for note in result["notes"]]]
    shown = list(failures.items())[:4]
    lines += [f"- Failed ({', '.join(labels)}), {reason}" for reason, labels in shown]
    if len(failures) > len(shown):
        lines.append(f"- … {len(failures) - len(shown)} more failures: see the JSON (`diverged`, `accuracy_error`).")
    return "\n".join(lines)


def plot(result: dict[str, Any]):
    """Latency against z-scored MSE (log-log) with the front, and against closed-loop tracking."""
    import matplotlib

    matplotlib.use("Agg", force=False)
    import matplotlib.pyplot as plt

    from nop.studies import plots

    fig, (ax, ax2) = plt.subplots(1, 2, figsize=(12, 4.8), constrained_layout=True)
    styles = {"numerical": ("tab:green", "o"), "picard": ("tab:red", "s"), "neural": ("tab:blue", "*")}
    rows = [r for r in result["rows"] if math.isfinite(r["latency_median_ms"]) and math.isfinite(r["zscored_mse"])]
    # Exact predictions have zero error; the log scale draws them a decade below the smallest error.
    floor = min([r["zscored_mse"] for r in rows if r["zscored_mse"] > 0] or [1e-12]) / 10
    labels: list[tuple[float, float, str]] = []
    labels2: list[tuple[float, float, str]] = []
    for family, (color, marker) in styles.items():
        sel = [r for r in rows if r["family"] == family]
        if not sel:
            continue
        x = [r["latency_median_ms"] * 1e3 for r in sel]
        ax.scatter(
            x,
            [max(r["zscored_mse"], floor) for r in sel],
            color=color,
            marker=marker,
            s=90 if family == "neural" else 40,
            label=family,
            zorder=3,
        )
        ax2.scatter(
            x,
            [r["rms_tracking_error"] for r in sel],
            color=color,
            marker=marker,
            s=90 if family == "neural" else 40,
            label=family,
            zorder=3,
        )
        for r, xi in zip(sel, x):
            short = r["label"].replace("numerical, ", "").replace("picard, ", "").split(" (")[0]
            # Named: the front and the learned predictors (the table names every variant).
            if r["on_front"] or family == "neural":
                labels.append((xi, max(r["zscored_mse"], floor), short))
            if family == "neural":
                labels2.append((xi, r["rms_tracking_error"], f"{short}, {r['loop_sampling']}"))
    front = [r for r in rows if r["on_front"]]
    front.sort(key=lambda r: r["latency_median_ms"])
    if front:
        fx = [r["latency_median_ms"] * 1e3 for r in front]
        fy = [max(r["zscored_mse"], floor) for r in front]
        # A staircase: each front point is the best accuracy available at its latency or less.
        sx, sy = [fx[0]], [fy[0]]
        for x, y in zip(fx[1:], fy[1:]):
            sx += [x, x]
            sy += [sy[-1], y]
        ax.plot(sx, sy, color="k", lw=1, ls="--", label="Pareto front", zorder=2)
    ax.set_xscale("log")
    ax.set_yscale("log")
    ax.set(
        xlabel="latency per prediction in the loop, median [µs]",
        ylabel="z-scored MSE of P(0) on fresh pairs",
        title=f"Accuracy against latency, D = {result['delay']:g} s (exact: drawn at {floor:.0e})",
    )
    ax2.set_xscale("log")
    ax2.set(
        xlabel="latency per prediction in the loop, median [µs]",
        ylabel="RMS tracking error after 1 s",
        title="Closed loop of the paper's experiment",
    )
    for a in (ax, ax2):
        a.grid(alpha=0.3, which="both")
        a.legend(fontsize=8)
    # Labels last, once the scales and limits are set: each where it overlaps no other.
    plots.place_labels(ax, labels)
    plots.place_labels(ax2, labels2)
    return fig


@dataclass(frozen=True)
class ParetoOptions:
    """`nop pareto`'s flags: the delay D (default the paper's), the size (``quick``, ``pairs``,
    ``duration``), the exported operators to add (``models``), the noise of the loop and of the
    evaluation data, and the robot (``urdf``, ``lock``, ``models_dir``)."""

    out: Path = Path("out/pareto")
    delay: float | None = None
    quick: bool = False
    models: list[str] = field(default_factory=list)
    pairs: int | None = None
    duration: float | None = None
    noise_std: float | None = None
    data_noise_std: float | None = None
    urdf: str | None = None
    models_dir: str | None = None
    lock: dict[str, float] | None = None
    progress: bool = True


@dataclass
class ParetoResult(StudyResult):
    """``data`` is pareto-D<ms>.json: every variant's row (``rows``), the ``front``, the
    ``verdict``, the evaluation data (with its σ) and the closed loop's configuration."""

    @property
    def rows(self) -> list[dict[str, Any]]:
        return list(self.data["rows"])

    @property
    def front(self) -> list[str]:
        return list(self.data["front"])

    @property
    def verdict(self) -> list[str]:
        return list(self.data["verdict"])


def run(options: ParetoOptions) -> ParetoResult:
    """The study as `options` say; writes pareto-D<ms>.json, .md, .png and .pdf into ``options.out``."""
    from nop.errors import config_error
    from nop.studies import plots

    if options.lock and not options.urdf:
        raise config_error("lock", options.lock, "--lock with --urdf PATH (the bundled xArm6 is used as published)")
    robot = _core.Robot.from_urdf(options.urdf, locked_joints=options.lock) if options.urdf else _core.Robot.xarm6()
    delay = Config().delay if options.delay is None else options.delay
    if options.progress:
        print(f"nop pareto: predictors on {robot.name} at D = {delay:g} s{' (quick)' if options.quick else ''}, one thread")
    data = measure(
        delay=delay,
        quick=options.quick,
        models=options.models,
        pairs=options.pairs,
        duration=options.duration,
        progress=options.progress,
        noise_std=options.noise_std,
        data_noise_std=options.data_noise_std,
        robot=robot,
        models_dir=options.models_dir,
    )
    stem = options.out / f"pareto-D{round(delay * 1000)}ms"
    options.out.mkdir(parents=True, exist_ok=True)
    result = ParetoResult(data, format_table(data))
    atomic_write_text(stem.with_suffix(".json"), result.to_json())
    atomic_write_text(stem.with_suffix(".md"), result.table + "\n")
    result.files += [stem.with_suffix(".json"), stem.with_suffix(".md"), *plots.save(plot(data), stem)]
    return result
