"""`nop mismatch`: predictors on a plant that is not their model.

A real arm never matches its URDF. For each mismatch (a payload on the end
effector, viscous damping on every joint, all link masses scaled) the plant
integrates its own dynamics while the controller believes the nominal model,
and three predictors compete in the paper's closed loop (20 s, D = 0.2 s,
σ = 0.005, gaps in [0.02, 0.1] s, seed 0):

- ``numerical``: the exact predictor on the nominal model (1 ms RK4 steps);
- ``numerical, 20 ms``: the coarse classical baseline on the nominal model;
- ``P̂, plant data``: a Case 2 operator trained for this plant, on rollouts of
  the plant under the nominal controller whose labels are the plant's true
  future states (`nop.rollouts(robot=plant, model_robot=nominal)`), with a
  small time budget (retrained per setting; the recipe is in the JSON);
- ``residual, plant data``: the numerical predictor at 50 ms RK4 steps on
  the nominal model plus a residual operator (`nop.operators.residual`) trained on the
  same plant data: the network learns the mismatch and the coarse step's
  error together (retrained per setting, the same time budget);
- ``DAgger P̂`` and ``DAgger residual``: those two operators trained on their own loop
  (`nop.train.dagger`): the loop runs on the plant with the learned predictor (seeds 100
  on, never the evaluated seed 0), every visited state is labelled with the plant's true
  future read from that run, and the operator is retrained from scratch on the aggregate,
  ``dagger_iterations`` times (default 2, the same budget each); the tracking of every
  iteration is recorded;
- ``P̂, shipped``: the bundled operator, trained on the nominal robot.
- ``adaptive``: the numerical predictor and the controller on a model adapted
  online (`nop_core::sim::adaptation`) in what the mismatch is: a payload on the
  end effector (``ADAPT["payload"]``), the joint dampings, a scale per link;
- ``adaptive, all``: the same estimating all of these at once (``ADAPT_ALL``),
  what a user who does not know what is wrong would run;
- ``identified offline``: the numerical predictor and the controller on the
  model identified (`nop.identify.identify_log`, ``ADAPT[kind]``) from the log
  of the nominal loop on the plant (seed 1, the schedule's noisy measurements
  and the inputs applied; halved in length until it runs without diverging).

For each: the RMS tracking error after 1 s and the paper's prediction error
(RMS of ‖Ẑ_q(t) − q(t + D)‖, over the first second and after it), and, on
2 000 fresh pairs of the plant's data (seed 1000), the z-scored MSE of each
predictor's P(0) against the plant's true future state (σ per channel of
those labels): the accuracy a predictor has on this plant, loop aside. Writes
``mismatch.{md,json,png,pdf}`` and answers, per kind of mismatch, from which
size on the plant-trained operator tracks better than the nominal numerical
predictor.
"""

from __future__ import annotations

import json
import math
import tempfile
import time
from collections.abc import Callable
from dataclasses import asdict, dataclass
from pathlib import Path
from typing import Any

from nop import _core
from nop.config import Config, atomic_write_text
from nop.errors import DivergenceError, NopError, config_error
from nop.metrics import SIGMA_EVALUATION, label_sigma, zscored_mse
from nop.studies.report import StudyResult
from nop.train import FnoTrainOptions, ResidualTrainOptions, fit_fno, fit_residual
from nop.train.dagger import DaggerOptions

PAYLOAD_COM = [0.0, 0.0, 0.05]  # m in the end-effector link frame
FULL = {"payload": [1.0, 3.0], "damping": [0.5, 2.0], "mass_scale": [0.8, 1.2]}
QUICK = {"payload": [3.0]}
UNITS = {"payload": "kg", "damping": "N·m·s/rad", "mass_scale": "×"}
# Online adaptation of what each kind of mismatch changes (`nop.describe_adaptation_options()`).
ADAPT: dict[str, dict[str, Any]] = {
    "none": {},
    "payload": {},
    "damping": {"damping": True},
    "mass_scale": {"scaled_links": ["*"], "payload": False},
}
ADAPT_ALL: dict[str, Any] = {"damping": True, "scaled_links": ["*"]}
# The loops of a row, in the table's order.
KEYS = (
    "numerical",
    "numerical_20ms",
    "plant_case2",
    "plant_residual",
    "dagger_case2",
    "dagger_residual",
    "shipped_case2",
    "adaptive",
    "adaptive_all",
    "identified",
    "known_model",
)


def make_plant(nominal: Any, kind: str, size: float) -> Any:
    """The nominal robot with one mismatch of `kind` and `size`."""
    if kind == "payload":
        return nominal.with_payload(size, com=PAYLOAD_COM)
    if kind == "damping":
        return nominal.with_joint_friction(damping=size, friction=0.0)
    if kind == "mass_scale":
        return nominal.with_scaled_inertias(size)
    raise config_error("kind", kind, "payload, damping or mass_scale")


RESIDUAL_STEP = 0.05  # s, the base of the plant residual operators


def _run_training(fit: Callable[[Any], Any], options: Any, name: str) -> None:
    """`fit(options)` (`nop.train.fit_fno` or `fit_residual`); its refusals (SystemExit) and a
    missing PyTorch as a NopError."""
    try:
        result = fit(options)
    except ImportError as e:
        raise NopError(f"training the plant operator {name} needs PyTorch (pip install nop[train]): {e}") from e
    except SystemExit as e:
        raise NopError(f"training the plant operator {name} failed: {e}") from None
    if result.exit_code:
        raise NopError(f"training the plant operator {name} failed (exit status {result.exit_code})")


def _train_residual(data: Path, out: Path, name: str, minutes: float) -> Path:
    options = ResidualTrainOptions(
        data=str(data), out=str(out), name=name, coarse_step=RESIDUAL_STEP, max_minutes=float(minutes), overwrite=True, quiet=True
    )
    _run_training(fit_residual, options, name)
    return out / f"{name}.onnx"


# The plant operators' recipe: the paper's, at a smaller width, for a fixed time budget.
PLANT_RECIPE: dict[str, Any] = {"case": 2, "recipe": "paper", "grid": 50, "width": 32, "modes": 8, "lr": 1e-3}
PLANT_RECIPE |= {"epochs": 100000, "patience": 100000, "test_n": 0, "overwrite": True, "quiet": True}


def _train(data: Path, out: Path, name: str, minutes: float) -> Path:
    options = FnoTrainOptions(data=str(data), out=str(out), name=name, max_minutes=float(minutes), **PLANT_RECIPE)
    _run_training(fit_fno, options, name)
    return out / f"{name}.onnx"


def _loop(robot, nominal, config: Config, predictor: str, model: Path | None, adapt: dict[str, Any] | None = None) -> dict[str, Any]:
    from nop.simulation import Sampling, simulate

    try:
        r = simulate(
            robot=robot,
            model_robot=nominal,
            config=config,
            predictor=predictor,
            sampling=Sampling.paper(),
            seed=0,
            model=str(model) if model else None,
            adapt=None if adapt is None else (adapt or True),
        )
    except DivergenceError as e:
        return _diverged(str(e))
    skip = min(1.0, config.duration / 2)
    m, first = r.metrics(skip=skip), r.metrics(until=skip)
    out: dict[str, Any] = {
        "diverged": None,
        "rms_tracking_error": m["rms_tracking_error"],
        "prediction_error_first_1s": first["rms_position_prediction_error"],
        "prediction_error": m["rms_position_prediction_error"],
        "predictor_median_ms": m["predictor_median_ms"],
    }
    if r.adaptation is not None:
        import numpy as np

        tr = r.adaptation
        at = min(int(np.searchsorted(tr["t"], min(5.0, config.duration))), tr["t"].size - 1)
        out["adaptation"] = {
            "options": tr["options"],
            "estimate_at_5s": dict(zip(tr["names"], tr["estimates"][at].tolist())),
            "estimate_end": dict(zip(tr["names"], tr["estimates"][-1].tolist())),
            "standard_errors_end": dict(zip(tr["names"], tr["standard_errors"].tolist())),
            **{k: tr[k] for k in ("updates", "rejected", "projected", "skipped")},
        }
    return out


def _diverged(why: str) -> dict[str, Any]:
    """A loop that gave no figures, and why."""
    return {
        "diverged": why,
        "rms_tracking_error": float("nan"),
        "prediction_error_first_1s": float("nan"),
        "prediction_error": float("nan"),
    }


def _accuracy(nominal, config: Config, predictor: str, onnx: Path | None, data) -> float:
    """z-scored MSE of P(0) from the predictor on the nominal model against the plant's true futures."""
    import numpy as np

    history = np.ascontiguousarray(data.input_history, dtype=np.float64).reshape(-1, nominal.nv)
    try:
        out = _core.predict_pairs(
            nominal, config, predictor, np.ascontiguousarray(data.measurement, dtype=np.float64), history, model=onnx, threads=1
        )
    except NopError:
        return float("nan")
    label = np.asarray(data.prediction, dtype=np.float64)
    return zscored_mse(out["prediction"], label, label_sigma(label))  # SIGMA_EVALUATION


def _setting(  # noqa: PLR0913 — one setting of the sweep and its training budget
    nominal: Any, kind: str, size: float, duration: float, pairs: int, minutes: float, models_dir: Path, dagger: DaggerOptions | None
) -> dict[str, Any]:
    """One plant setting: every predictor's loop, and the operators trained on the plant's data."""
    from nop.operators.export import bundled_model
    from nop.simulation import describe_robot

    plant = nominal if kind == "none" else make_plant(nominal, kind, size)
    substeps = plant.stable_substeps(Config().dt)
    loop_cfg = Config(duration=duration, plant_substeps=substeps)
    row: dict[str, Any] = {
        "kind": kind,
        "size": size,
        "unit": UNITS.get(kind, ""),
        "plant": describe_robot(plant),
        "plant_substeps": substeps,
    }
    row["numerical"] = _loop(plant, nominal, loop_cfg, "numerical", None)
    row["numerical_20ms"] = _loop(plant, nominal, loop_cfg.replace(predictor_step=0.02), "numerical", None)
    row["shipped_case2"] = _loop(plant, nominal, loop_cfg, "case2", bundled_model(2))
    row["adaptive"] = _loop(plant, nominal, loop_cfg, "numerical", None, adapt=ADAPT[kind])
    row["adaptive_all"] = _loop(plant, nominal, loop_cfg, "numerical", None, adapt=ADAPT_ALL)
    row["known_model"] = _loop(plant, plant, loop_cfg, "numerical", None)
    row["identified"], identified = _identified(plant, nominal, loop_cfg, ADAPT[kind])
    _plant_operators(row, nominal, plant, loop_cfg, pairs, minutes, models_dir, identified, dagger)
    return row


def _identified(plant: Any, nominal: Any, config: Config, adapt: dict[str, Any]) -> tuple[dict[str, Any], Any]:
    """The loop on the model identified offline from a log of the nominal loop on the plant
    (seed 1: another run than the one measured), with what was identified; and that model
    (None when there was no log or the log did not determine the parameters)."""
    from nop.identify import identify_run
    from nop.simulation import Sampling, simulate

    duration = config.duration
    while True:
        try:
            log = simulate(robot=plant, model_robot=nominal, config=config.replace(duration=duration), sampling=Sampling.paper(), seed=1)
            break
        except DivergenceError as e:
            if duration / 2 < 1.0:
                return {**_diverged(f"no log to identify from: {e}"), "identification": None}, None
            duration /= 2
    try:
        fit = identify_run(log, nominal, adapt=adapt or True)
    except NopError as e:
        return {**_diverged(f"identification refused: {e}"), "identification": None}, None
    out = _loop(plant, fit["robot"], config, "numerical", None)
    out["identification"] = {
        "log_seconds": duration,
        "adapt": adapt,
        "estimate": dict(zip(fit["names"], fit["estimate"].tolist())),
        "standard_errors": dict(zip(fit["names"], fit["standard_errors"].tolist())),
        "variance_factor": fit["variance_factor"],
        "updates": fit["updates"],
    }
    return out, fit["robot"]


def _dagger_rows(  # noqa: PLR0913 — the setting, its expert data and models, and the budget
    row: dict[str, Any],
    nominal: Any,
    plant: Any,
    loop_cfg: Config,
    ds: Any,
    trained: dict[str, Path],
    minutes: float,
    models_dir: Path,
    options: DaggerOptions | None,
) -> dict[str, Path]:
    """`row` with the DAgger P̂ and residual operator (`nop.train.dagger`) grown from the
    plant-trained ones (`trained`: predictor → model); their last models, by predictor."""
    from nop.simulation import Sampling
    from nop.train.dagger import dagger

    last: dict[str, Path] = {}
    for key, predictor in (("dagger_case2", "case2"), ("dagger_residual", "residual")):
        if options is None:
            row[key] = _diverged("not run (dagger_iterations = 0)")
            continue
        start = trained[predictor]

        def train(path: Path, i: int, start: Path = start, predictor: str = predictor) -> Path:
            name = f"{start.stem}_dagger{i}"
            return (_train if predictor == "case2" else _train_residual)(path, models_dir, name, minutes)

        def evaluate(path: Path, predictor: str = predictor) -> dict[str, Any]:
            return _loop(plant, nominal, loop_cfg, predictor, path)

        iterations = dagger(
            plant=plant,
            nominal=nominal,
            data=ds,
            model=start,
            predictor=predictor,
            config=loop_cfg,
            sampling=Sampling.paper(),
            train=train,
            evaluate=evaluate,
            options=options,
        )
        final = iterations[-1]
        row[key] = {
            **final.evaluation,
            "model": {"path": final.model, "sha256": final.model_sha256, "pairs": final.pairs_total},
            "iterations": [
                {
                    "iteration": it.iteration,
                    "rms_tracking_error": it.evaluation["rms_tracking_error"],
                    "diverged": it.evaluation["diverged"],
                    "pairs_added": it.pairs_added,
                    "pairs_total": it.pairs_total,
                    "collection_diverged": sum(1 for c in it.collection if c["diverged"]),
                    "collection": it.collection,
                    "model": it.model,
                }
                for it in iterations
            ],
            "options": asdict(options),
        }
        last[predictor] = Path(final.model)
    return last


def _plant_data(plant: Any, nominal: Any, data_cfg: Config, pairs: int) -> tuple[Any, Any, Config]:
    """The plant's training pairs (seed 0) and fresh pairs (seed 1000) from rollouts of the
    nominal loop, and their config. Where that loop diverges on the plant (joint damping),
    the rollouts are halved in length, down to 1.25 s, until none diverges: shorter
    rollouts, more of them, from the same initial-state distribution (a `DivergenceError`
    when even those diverge)."""
    from nop.dataset import rollouts

    retrying = False
    while True:
        try:
            if retrying:
                # A tenth of the rollouts first: a shorter length that still diverges is found at a tenth of the cost.
                rollouts(n=max(pairs // 10, 1), seed=0, config=data_cfg, robot=plant, model_robot=nominal, progress=False)
            ds = rollouts(n=pairs, seed=0, config=data_cfg, robot=plant, model_robot=nominal, progress=False)
            fresh = rollouts(n=min(pairs, 2000), seed=1000, config=data_cfg, robot=plant, model_robot=nominal, progress=False)
            return ds, fresh, data_cfg
        except DivergenceError:
            if data_cfg.duration / 2 < 1.25:
                raise
            data_cfg, retrying = data_cfg.replace(duration=data_cfg.duration / 2), True


def _plant_operators(  # noqa: PLR0913 — the setting, its budget and the models it compares
    row: dict[str, Any],
    nominal: Any,
    plant: Any,
    loop_cfg: Config,
    pairs: int,
    minutes: float,
    models_dir: Path,
    identified: Any,
    dagger: DaggerOptions | None,
) -> None:
    """`row` with the P̂ and the residual operator trained on the plant's data, their DAgger
    successors, and every predictor's z-scored MSE against the plant's true futures (NaN
    when its data diverge), the `identified` model's numerical predictor included."""
    from nop.dataset import default_data_config
    from nop.operators.export import bundled_model

    kind, size = row["kind"], row["size"]
    data_cfg = default_data_config().replace(plant_substeps=row["plant_substeps"])
    try:
        ds, fresh, data_cfg = _plant_data(plant, nominal, data_cfg, pairs)
        row["data_rollout_seconds"] = data_cfg.duration
    except DivergenceError as e:
        failed = {
            "diverged": f"the plant's data rollouts diverge: {e}",
            "rms_tracking_error": float("nan"),
            "prediction_error_first_1s": float("nan"),
            "prediction_error": float("nan"),
            "zscored_mse_vs_true_future": float("nan"),
            "model": None,
        }
        row["plant_case2"] = failed
        row["plant_residual"] = dict(failed)
        row["dagger_case2"] = dict(failed)
        row["dagger_residual"] = dict(failed)
        for key in ("numerical", "numerical_20ms", "shipped_case2", "adaptive", "adaptive_all", "known_model", "identified"):
            row[key]["zscored_mse_vs_true_future"] = float("nan")
    else:
        with tempfile.TemporaryDirectory() as tmp:
            data_path = ds.save(Path(tmp) / "plant.npz")
            name = f"plant_{kind}_{size:g}".replace(".", "p")
            onnx = _train(data_path, models_dir, name, minutes)
            residual = _train_residual(data_path, models_dir, name.replace("plant_", "plant_residual_"), minutes)
        card = json.loads(onnx.with_suffix(".json").read_text())
        residual_card = json.loads(residual.with_suffix(".json").read_text())
        row["plant_case2"] = _loop(plant, nominal, loop_cfg, "case2", onnx)
        row["plant_residual"] = _loop(plant, nominal, loop_cfg, "residual", residual)
        last = _dagger_rows(row, nominal, plant, loop_cfg, ds, {"case2": onnx, "residual": residual}, minutes, models_dir, dagger)
        scored = [("dagger_case2", "case2", last.get("case2"), 0.0), ("dagger_residual", "residual", last.get("residual"), 0.0)]
        for key, predictor, onnx_path, step in scored:
            row[key]["zscored_mse_vs_true_future"] = (
                float("nan")
                if onnx_path is None
                else _accuracy(nominal, data_cfg.replace(predictor_step=step), predictor, onnx_path, fresh)
            )
        for key, predictor, onnx_path, step in (
            ("numerical", "numerical", None, 0.0),
            ("numerical_20ms", "numerical", None, 0.02),
            ("plant_case2", "case2", onnx, 0.0),
            ("plant_residual", "residual", residual, 0.0),
            ("shipped_case2", "case2", bundled_model(2), 0.0),
        ):
            row[key]["zscored_mse_vs_true_future"] = _accuracy(nominal, data_cfg.replace(predictor_step=step), predictor, onnx_path, fresh)
        # An adapting predictor has no one model to score on pairs; the true model's numerical predictor does.
        row["known_model"]["zscored_mse_vs_true_future"] = _accuracy(plant, data_cfg, "numerical", None, fresh)
        for key in ("adaptive", "adaptive_all"):
            row[key]["zscored_mse_vs_true_future"] = float("nan")
        # The identified model's numerical predictor on the same pairs (none when identification failed).
        row["identified"]["zscored_mse_vs_true_future"] = (
            float("nan") if identified is None else _accuracy(identified, data_cfg, "numerical", None, fresh)
        )
        row["plant_case2"]["model"] = {
            "path": str(onnx),
            "validation": card["metrics"]["validation"],
            "train_seconds": card["training"]["train_seconds"],
            "epochs": card["training"]["epochs_run"],
        }
        row["plant_residual"]["model"] = {
            "path": str(residual),
            "validation": residual_card["metrics"]["validation"],
            "train_seconds": residual_card["training"]["train_seconds"],
            "epochs": residual_card["training"]["epochs_run"],
        }


def measure(
    quick: bool = False,
    minutes: float | None = None,
    pairs: int | None = None,
    duration: float | None = None,
    out: Path = Path("out/mismatch"),
    progress: bool = True,
    dagger_iterations: int | None = None,
) -> dict[str, Any]:
    from nop.machine import provenance

    sweep = QUICK if quick else FULL
    dagger_iterations = dagger_iterations if dagger_iterations is not None else (1 if quick else DaggerOptions().iterations)
    dagger = DaggerOptions(iterations=dagger_iterations, loops=2 if quick else DaggerOptions().loops) if dagger_iterations else None
    minutes = minutes if minutes is not None else (0.25 if quick else 3.0)
    pairs = pairs if pairs is not None else (2000 if quick else 20000)
    duration = duration if duration is not None else (4.0 if quick else 20.0)
    nominal = _core.Robot.xarm6()
    started = time.perf_counter()
    models_dir = out / "models"
    rows = []
    settings = [("none", 0.0)] + [(kind, size) for kind, sizes in sweep.items() for size in sizes]
    for kind, size in settings:
        t0 = time.perf_counter()
        row = _setting(nominal, kind, size, duration, pairs, minutes, models_dir, dagger)
        row["wall_s"] = time.perf_counter() - t0
        rows.append(row)
        if progress:
            print(
                f"  {kind:<10} {size:>4g} {UNITS.get(kind, ''):<9}  tracking: numerical {row['numerical']['rms_tracking_error']:.4f}, "
                f"20 ms {row['numerical_20ms']['rms_tracking_error']:.4f}, P̂ plant {row['plant_case2']['rms_tracking_error']:.4f}, "
                f"residual plant {row['plant_residual']['rms_tracking_error']:.4f}, "
                f"DAgger P̂ {row['dagger_case2']['rms_tracking_error']:.4f}, "
                f"DAgger residual {row['dagger_residual']['rms_tracking_error']:.4f}, "
                f"P̂ shipped {row['shipped_case2']['rms_tracking_error']:.4f}, adaptive {row['adaptive']['rms_tracking_error']:.4f}, "
                f"adaptive all {row['adaptive_all']['rms_tracking_error']:.4f}, "
                f"identified offline {row['identified']['rms_tracking_error']:.4f}, "
                f"known model {row['known_model']['rms_tracking_error']:.4f}  [{row['wall_s']:.0f} s]",
                flush=True,
            )
    return {
        "rows": rows,
        "answer": answer(rows),
        "quick": quick,
        "recipe": {
            "pairs": pairs,
            "minutes_per_operator": minutes,
            "operator": "FNO P̂, grid 50, width 32, 8 modes, lr 1e-3, retrained per setting",
            "residual": f"numerical predictor at {RESIDUAL_STEP * 1000:g} ms steps on the nominal model + ResidualMLP "
            "(training/train_residual.py defaults), retrained per setting on the same data and budget",
            "data": "nop.rollouts(robot=plant, model_robot=xarm6), seed 0, σ = 0.01, labels the plant's true futures",
            "dagger": None if dagger is None else {**asdict(dagger), "minutes_per_iteration": minutes},
        },
        # The σ of zscored_mse_vs_true_future (the fresh pairs of each plant, seed 1000).
        "sigma": SIGMA_EVALUATION,
        "closed_loop": {**Config(duration=duration).to_dict(), "sampling": _core.Sampling.paper().to_dict(), "seed": 0},
        "payload_com": PAYLOAD_COM,
        "adaptation": {"per_kind": ADAPT, "all": ADAPT_ALL},
        "provenance": provenance(),
        "wall_s": time.perf_counter() - started,
    }


LEARNED = {
    "plant_case2": "plant-trained P̂",
    "plant_residual": "plant-trained residual operator",
    "dagger_case2": "DAgger P̂",
    "dagger_residual": "DAgger residual operator",
}


def _worse(loop: dict[str, Any]) -> float:
    """A loop's tracking error for comparisons: a divergence (NaN) as +inf."""
    e = loop["rms_tracking_error"]
    return e if math.isfinite(e) else math.inf


def _relative(loop: dict[str, Any], base: dict[str, Any]) -> str:
    """`loop`'s tracking error relative to `base`'s, or which of them diverges."""
    a, b = loop["rms_tracking_error"], base["rms_tracking_error"]
    if math.isfinite(a) and math.isfinite(b):
        return f"{a / b:.3f}×"
    return {(True, False): "tracks where the numerical one diverges", (False, True): "diverges"}.get(
        (math.isfinite(a), math.isfinite(b)), "both diverge"
    )


def answer(rows: list[dict[str, Any]]) -> list[str]:
    """Per kind and learned predictor: the smallest size at which it predicts the plant's true future
    better than the nominal numerical predictor, and the smallest at which it tracks better."""
    lines = []
    kinds = list(dict.fromkeys(r["kind"] for r in rows if r["kind"] != "none"))
    ordered = {
        kind: sorted((r for r in rows if r["kind"] == kind), key=lambda r: abs(r["size"] - (1.0 if kind == "mass_scale" else 0.0)))
        for kind in kinds
    }
    for key, name in LEARNED.items():
        for kind, sel in ordered.items():
            mse = lambda r, k: r[k]["zscored_mse_vs_true_future"]  # noqa: E731
            wins = [r for r in sel if mse(r, key) < mse(r, "numerical")]
            sizes = ", ".join(f"{r['size']:g}: {mse(r, key):.3g} vs {mse(r, 'numerical'):.3g}" for r in sel)
            first = f"from {wins[0]['size']:g} {UNITS[kind]}" if wins else "at no size measured"
            lines.append(
                f"{kind}: the {name} predicts the plant's true future better than the nominal numerical predictor {first} "
                f"(z-scored MSE, learned vs numerical: {sizes})."
            )
        for kind, sel in ordered.items():
            # A divergence tracks worse than any finite error.
            wins = [r for r in sel if _worse(r["numerical"]) > _worse(r[key])]
            sizes = ", ".join(f"{r['size']:g}: {_relative(r[key], r['numerical'])}" for r in sel)
            if wins:
                lines.append(
                    f"{kind}: the {name} tracks better than the nominal numerical predictor from {wins[0]['size']:g} {UNITS[kind]} "
                    f"(its tracking error relative to the numerical one at each size: {sizes})."
                )
            else:
                lines.append(f"{kind}: the {name} never tracks better than the nominal numerical predictor here ({sizes}).")
    for key, start, name in (
        ("dagger_case2", "plant_case2", "DAgger P̂"),
        ("dagger_residual", "plant_residual", "DAgger residual operator"),
    ):
        for kind, sel in ordered.items():
            per = []
            for r in sel:
                its = r[key].get("iterations") or []
                track = [r[start]["rms_tracking_error"], *(it["rms_tracking_error"] for it in its)]
                per.append(f"{r['size']:g}: " + " → ".join("diverges" if not math.isfinite(v) else f"{v:.3f}" for v in track))
            if per and any(r[key].get("iterations") for r in sel):
                lines.append(f"{kind}: {name}, tracking per DAgger iteration (0: trained on the nominal loop's data): {'; '.join(per)}.")
    for kind, sel in ordered.items():
        ratio = lambda r, k: r[k]["rms_tracking_error"] / r["known_model"]["rms_tracking_error"]  # noqa: E731
        for key, name in (
            ("adaptive", "adapting online"),
            ("adaptive_all", "adapting everything online"),
            ("identified", "identified offline from the nominal loop's log"),
        ):
            sizes = ", ".join(f"{r['size']:g}: {ratio(r, key):.3f}×" for r in sel)
            lines.append(f"{kind}: {name}, the loop's tracking error relative to the loop on the true model: {sizes}.")
    return lines


def short_answer(result: dict[str, Any]) -> str:
    """The run's answer in two sentences: the worst tracking of each remedy relative to the loop
    on the true model, over every kind and size measured (a divergence is named)."""
    rows = [r for r in result["rows"] if r["kind"] != "none"]

    def worst(key: str) -> str:
        ratios = [r[key]["rms_tracking_error"] / r["known_model"]["rms_tracking_error"] for r in rows if key in r]
        if not ratios:
            return "not run"
        if not all(math.isfinite(x) for x in ratios):
            return "diverges at some size"
        return f"{max(ratios):.2f}×"

    remedies = [
        ("adaptive", "adapting online"),
        ("identified", "identifying offline"),
        ("dagger_case2", "DAgger P̂"),
        ("dagger_residual", "DAgger residual"),
    ]
    kinds = ", ".join(dict.fromkeys(r["kind"] for r in rows))
    return (
        f"Under a wrong model ({kinds}), each loop's RMS tracking relative to the loop on the true model, worst over every "
        f"size measured: the nominal numerical predictor {worst('numerical')}; "
        + "; ".join(f"{name} {worst(key)}" for key, name in remedies)
        + ". The table below has every size."
    )


def format_table(result: dict[str, Any]) -> str:
    def f(x):
        return "—" if x is None or (isinstance(x, float) and not math.isfinite(x)) else f"{x:.4f}"

    def g(x):
        return "—" if x is None or not math.isfinite(x) else f"{x:.3g}"

    names = (
        "numerical | numerical 20 ms | P̂ plant data | residual plant data | DAgger P̂ | DAgger residual | P̂ shipped | "
        "adaptive | adaptive, all | "
        "identified offline | known model"
    )
    keys = KEYS
    # The answer's columns first, narrow enough for a 1280 px page: each remedy's RMS tracking
    # relative to the loop on the true model (absolute in the last column).
    answer_keys = [
        ("numerical", "nominal numerical"),
        ("adaptive", "adapting online"),
        ("identified", "identified offline"),
        ("dagger_case2", "DAgger P̂"),
        ("dagger_residual", "DAgger residual"),
    ]

    def rel(r: dict[str, Any], k: str) -> str:
        if k not in r:
            return "—"
        x, ref = r[k]["rms_tracking_error"], r["known_model"]["rms_tracking_error"]
        return "diverged" if not math.isfinite(x) else f"{x / ref:.2f}×"

    lines = [
        "**Tracking relative to the loop on the true model** (RMS after 1 s; 1× is as good as knowing the plant)",
        "",
        "| mismatch | size | " + " | ".join(name for _, name in answer_keys) + " | true model (absolute) |",
        "| --- " * (3 + len(answer_keys)) + "|",
    ]
    for r in result["rows"]:
        lines.append(
            f"| {r['kind']} | {r['size']:g} {r['unit']} | "
            + " | ".join(rel(r, k) for k, _ in answer_keys)
            + f" | {f(r['known_model']['rms_tracking_error'])} |"
        )
    for title, field, fmt in (
        ("RMS tracking after 1 s, every predictor", "rms_tracking_error", f),
        ("Prediction error after 1 s, every predictor", "prediction_error", f),
        ("z-scored MSE against the true future, every predictor", "zscored_mse_vs_true_future", g),
    ):
        lines += ["", f"**{title}**", "", f"| mismatch | size | plant sub-steps | {names} |", "| --- " * (3 + len(keys)) + "|"]
        for r in result["rows"]:
            lines.append(
                f"| {r['kind']} | {r['size']:g} {r['unit']} | {r['plant_substeps']} | " + " | ".join(fmt(r[k][field]) for k in keys) + " |"
            )
    lines += ["", *[f"- {a}" for a in result["answer"]]]
    return "\n".join(lines)


def plot(result: dict[str, Any]):
    import matplotlib

    matplotlib.use("Agg", force=False)
    import matplotlib.pyplot as plt

    kinds = [k for k in dict.fromkeys(r["kind"] for r in result["rows"]) if k != "none"]
    fig, axes = plt.subplots(1, len(kinds), figsize=(4.2 * len(kinds), 3.8), constrained_layout=True, squeeze=False)
    base = next(r for r in result["rows"] if r["kind"] == "none")
    styles = {
        "numerical": ("tab:green", "o", "numerical (nominal)"),
        "numerical_20ms": ("tab:olive", "s", "numerical 20 ms (nominal)"),
        "plant_case2": ("tab:blue", "*", "P̂ trained on plant data"),
        "plant_residual": ("tab:red", "D", "residual trained on plant data"),
        "dagger_case2": ("tab:cyan", "*", "DAgger P̂"),
        "dagger_residual": ("tab:pink", "D", "DAgger residual"),
        "shipped_case2": ("tab:gray", "^", "P̂ shipped (nominal data)"),
        "adaptive": ("tab:purple", "v", "adaptive (online)"),
        "identified": ("tab:brown", "P", "identified offline"),
        "known_model": ("black", "x", "numerical, true model"),
    }
    for ax, kind in zip(axes[0], kinds):
        sel = sorted([r for r in result["rows"] if r["kind"] == kind], key=lambda r: r["size"])
        origin = 1.0 if kind == "mass_scale" else 0.0
        pts = [{"size": origin, **{k: base[k] for k in styles}}] + sel
        pts.sort(key=lambda r: r["size"])
        for key, (color, marker, label) in styles.items():
            ax.plot([p["size"] for p in pts], [p[key]["rms_tracking_error"] for p in pts], color=color, marker=marker, label=label)
        ax.set(title=f"{kind.replace('_', ' ')}", xlabel=f"size [{UNITS[kind]}]", ylabel="RMS tracking error after 1 s")
        ax.grid(alpha=0.3)
    axes[0][0].legend(fontsize=7)
    return fig


@dataclass(frozen=True)
class MismatchOptions:
    """`nop mismatch`'s flags: the sweep (``quick``: one setting, tiny training), the training
    budget and data per plant operator, and the loop's seconds."""

    out: Path = Path("out/mismatch")
    quick: bool = False
    minutes: float | None = None
    pairs: int | None = None
    duration: float | None = None
    progress: bool = True
    dagger_iterations: int | None = None


@dataclass
class MismatchResult(StudyResult):
    """``data`` is mismatch.json: one row per plant setting (``rows``), the ``answer``, the
    recipe, the σ of its z-scored MSE, the closed loop and the adaptation options."""

    @property
    def rows(self) -> list[dict[str, Any]]:
        return list(self.data["rows"])

    @property
    def answer(self) -> list[str]:
        return list(self.data["answer"])


def run(options: MismatchOptions) -> MismatchResult:
    """The sweep as `options` say (its plant operators trained in this process into
    ``options.out``/models); writes mismatch.json, .md, .png and .pdf into ``options.out``."""
    from nop.studies import plots

    path = options.out
    if options.progress:
        print(f"nop mismatch: predictors on a plant that is not their model{' (quick)' if options.quick else ''}")
    data = measure(
        quick=options.quick,
        minutes=options.minutes,
        pairs=options.pairs,
        duration=options.duration,
        out=path,
        progress=options.progress,
        dagger_iterations=options.dagger_iterations,
    )
    path.mkdir(parents=True, exist_ok=True)
    result = MismatchResult(data, format_table(data))
    atomic_write_text(path / "mismatch.json", result.to_json())
    atomic_write_text(path / "mismatch.md", result.table + "\n")
    result.files += [path / "mismatch.json", path / "mismatch.md", *plots.save(plot(data), path / "mismatch")]
    return result
