"""`nop envelope`: every predictor over a grid of references, with divergences counted.

The shipped operators were trained on one reference (A = 0.2 rad, ω = 0.6 rad/s,
the paper's phases). This study runs the paper's closed loop (its gains, delay,
noise σ = 0.005 and schedules) over a grid of reference amplitude A × angular
frequency ω, for a few seeds, and for every predictor:

- ``numerical`` exact (the plant's RK4 step) and coarse (RK4 steps of 50 ms);
- ``case2`` and ``case1`` (the shipped FNOs), and their guarded forms
  ``case2+guard``/``case1+guard`` (`Config.guard_threshold`, `guard_step`);
- ``residual`` (the bundled residual operator on its coarse numerical base, which
  already checks it: no guarded form);
- the bundled envelope-trained operators (``xarm6_case{2,1}_envelope``), plain and guarded;
- every ``--model`` operator given, plain and guarded (a residual one plain).

Per run: the RMS tracking error after 1 s, the paper's prediction error (RMS of
‖Ẑ_q(t) − q(t + D)‖ after 1 s), whether it diverged (`DivergenceError`), and for
a guarded predictor the fraction of samples that fell back. Per grid point, the
tracking relative to the exact numerical predictor on the same schedule and
seed (Case 1 runs on the uniform schedule h of its card; its baseline is the
numerical predictor on that schedule), averaged over the seeds; a divergence
makes the ratio infinite. Seed s > 0 draws each joint's reference phase
uniformly in [0, 2π) (seed 0 keeps the paper's phases); the offsets stay 0.

Writes ``envelope.{md,json,png,pdf}`` (atomic), with the config, the grid and the
git commit.
"""

from __future__ import annotations

import json
import math
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from nop import _core
from nop.config import Config, atomic_write_text
from nop.errors import DivergenceError
from nop.studies.report import StudyResult, strict_json

AMPLITUDES = (0.0, 0.1, 0.2, 0.3, 0.4, 0.5)
FREQUENCIES = (0.2, 0.6, 1.0, 1.5)
QUICK_AMPLITUDES = (0.2, 0.4)
QUICK_FREQUENCIES = (0.6, 1.2)
SKIP_S = 1.0
WITHIN = 0.10  # the target: tracking within 10 % of the exact numerical predictor


@dataclass
class Row:
    """One predictor of the study."""

    label: str
    predictor: str
    model: str | None = None
    predictor_step: float = 0.0
    sampling: str = "paper"  # or "uniform": Case 1's uniform h


def rows_for(models: list[str], coarse_step: float) -> list[Row]:
    """The predictors of the study: numerical exact and coarse, the shipped operators, `models`,
    each neural one plain and guarded."""
    rows = [Row("numerical", "numerical"), Row(f"numerical, {coarse_step * 1e3:g} ms", "numerical", predictor_step=coarse_step)]
    for name in ("case2", "case2+guard", "case1", "case1+guard"):
        rows.append(Row(name, name, sampling="uniform" if name.startswith("case1") else "paper"))
    from nop.operators.export import bundled_optional

    if bundled_optional("residual") is not None:
        rows.append(Row("residual", "residual"))
    # The bundled envelope-trained operators, as if given with --model.
    models = [str(p) for p in (bundled_optional("case2_envelope"), bundled_optional("case1_envelope")) if p is not None] + models
    taken: set[str] = set()
    for m in models:
        card = _core.ModelCard.load(m)
        # The file's stem names the row; a second file of the same stem (a retrained bundled
        # model, say) is named by its path, so no two rows share a label.
        tag = Path(m).stem if Path(m).stem not in taken else str(m)
        taken.add(Path(m).stem)
        if card.coarse_step is not None:  # a residual operator: its coarse base is its guard
            rows.append(Row(f"residual ({tag})", "residual", model=str(m)))
            continue
        base = f"case{card.case}"
        for name in (base, base + "+guard"):
            rows.append(Row(f"{name} ({tag})", name, model=str(m), sampling="uniform" if card.case == 1 else "paper"))
    return rows


def _phases(seed: int, nv: int) -> list[float]:
    if seed == 0:
        return []
    return list(np.random.default_rng(seed).uniform(0.0, 2 * math.pi, nv))


def _run(robot: Any, config: Config, row: Row, sampling: Any, seed: int) -> dict[str, Any]:
    from nop.simulation import simulate

    cfg = config.replace(predictor_step=row.predictor_step) if row.predictor_step else config
    try:
        r = simulate(robot=robot, config=cfg, predictor=row.predictor, sampling=sampling, seed=seed, model=row.model)
    except DivergenceError as e:
        return {"diverged": True, "message": str(e)}
    m = r.metrics(skip=SKIP_S)
    out: dict[str, Any] = {
        "diverged": False,
        "rms_tracking_error": m["rms_tracking_error"],
        "rms_position_prediction_error": m["rms_position_prediction_error"],
    }
    if "guard_samples" in r.predictor_stats:
        s = r.predictor_stats
        out["guard_fallbacks"] = int(s["guard_fallbacks"])
        out["guard_samples"] = int(s["guard_samples"])
    return out


def measure(  # noqa: PLR0913 — the grid's keyword options (tests vary amplitudes and frequencies)
    quick: bool = False,
    seeds: int | None = None,
    duration: float | None = None,
    models: list[str] | None = None,
    amplitudes: tuple[float, ...] | None = None,
    frequencies: tuple[float, ...] | None = None,
    coarse_step: float = 0.05,
    guard_threshold: float | None = None,
    progress: bool = True,
) -> dict[str, Any]:
    """Run the grid; returns everything `main` writes."""
    from nop.machine import provenance
    from nop.operators.export import bundled_model

    t0 = time.perf_counter()
    robot = _core.Robot.xarm6()
    amplitudes = amplitudes or (QUICK_AMPLITUDES if quick else AMPLITUDES)
    frequencies = frequencies or (QUICK_FREQUENCIES if quick else FREQUENCIES)
    seeds = seeds or (1 if quick else 3)
    base = Config().replace(duration=duration or (4.0 if quick else Config().duration))
    if guard_threshold is not None:
        base = base.replace(guard_threshold=guard_threshold)
    rows = rows_for(list(models or []), coarse_step)
    horizon = _core.ModelCard.load(bundled_model(1)).horizon
    schedules = {"paper": _core.Sampling.paper(), "uniform": _core.Sampling.uniform(horizon)}
    baselines = {"paper": Row("numerical", "numerical"), "uniform": Row("numerical (uniform)", "numerical", sampling="uniform")}
    points = []
    for a in amplitudes:
        for w in frequencies:
            runs: dict[str, list[dict[str, Any]]] = {r.label: [] for r in rows}
            exact: dict[str, list[dict[str, Any]]] = {"paper": [], "uniform": []}
            for seed in range(seeds):
                cfg = base.replace(reference_amplitude=a, reference_frequency=w, reference_phases=_phases(seed, robot.nv))
                for kind, row in baselines.items():
                    exact[kind].append(_run(robot, cfg, row, schedules[kind], seed))
                for row in rows:
                    runs[row.label].append(_run(robot, cfg, row, schedules[row.sampling], seed))
            points.append(_summarise(a, w, rows, runs, exact))
            if progress:
                worst = {r.label: points[-1]["predictors"][r.label]["ratio"] for r in rows}
                print(f"  A = {a:g} rad, ω = {w:g} rad/s: " + ", ".join(f"{k} {_ratio_text(v)}" for k, v in worst.items()), flush=True)
    summary = {r.label: _overall(r.label, points) for r in rows}
    return {
        "study": "envelope",
        "amplitudes": list(amplitudes),
        "frequencies": list(frequencies),
        "seeds": seeds,
        "random_phases": "seed 0: the paper's phases; seed s > 0: uniform in [0, 2π) per joint (numpy default_rng(s))",
        "skip_s": SKIP_S,
        "within": WITHIN,
        "config": base.to_dict(),
        "rows": [r.__dict__ for r in rows],
        "envelopes": {r.label: _envelope_of(r) for r in rows if r.predictor != "numerical"},
        "summary": summary,
        "points": points,
        "quick": quick,
        "wall_s": time.perf_counter() - t0,
        "provenance": provenance(),
    }


def _envelope_of(row: Row) -> dict[str, list[float]] | None:
    from nop.operators.export import bundled_model

    path = row.model or bundled_model("residual" if row.predictor == "residual" else int(row.predictor[4]))
    return _core.ModelCard.load(path).envelope


def _summarise(a: float, w: float, rows: list[Row], runs: dict[str, list[dict]], exact: dict[str, list[dict]]) -> dict[str, Any]:
    out: dict[str, Any] = {"amplitude": a, "frequency": w, "predictors": {}}
    for row in rows:
        mine, ref = runs[row.label], exact[row.sampling]
        ratios = []
        for r, e in zip(mine, ref):
            if r["diverged"]:
                ratios.append(math.inf)
            elif not e["diverged"] and e["rms_tracking_error"] > 0:
                ratios.append(r["rms_tracking_error"] / e["rms_tracking_error"])
        finite = [r for r in mine if not r["diverged"]]
        fallbacks = sum(r.get("guard_fallbacks", 0) for r in finite)
        samples = sum(r.get("guard_samples", 0) for r in finite)
        out["predictors"][row.label] = {
            "divergences": sum(r["diverged"] for r in mine),
            "runs": len(mine),
            "rms_tracking_error": float(np.mean([r["rms_tracking_error"] for r in finite])) if finite else math.inf,
            "rms_position_prediction_error": float(np.mean([r["rms_position_prediction_error"] for r in finite])) if finite else math.inf,
            "ratio": float(np.mean(ratios)) if ratios else math.nan,
            "fallback_fraction": fallbacks / samples if samples else None,
            "runs_detail": mine,
        }
    out["exact"] = {k: v for k, v in exact.items()}
    return out


def _overall(label: str, points: list[dict[str, Any]]) -> dict[str, Any]:
    cells = [p["predictors"][label] for p in points]
    ratios = [c["ratio"] for c in cells if not math.isnan(c["ratio"])]
    fractions = [c["fallback_fraction"] for c in cells if c["fallback_fraction"] is not None]
    return {
        "divergences": sum(c["divergences"] for c in cells),
        "runs": sum(c["runs"] for c in cells),
        "worst_ratio": max(ratios) if ratios else math.nan,
        "median_ratio": float(np.median(ratios)) if ratios else math.nan,
        "points_within": sum(abs(r - 1) <= WITHIN for r in ratios),
        "points": len(cells),
        "mean_fallback_fraction": float(np.mean(fractions)) if fractions else None,
    }


def _ratio_text(r: float | None, diverged: bool = False) -> str:
    # None: a non-finite ratio read back from the JSON (`nop.studies.report.strict_json`): a divergence, or no run.
    if r is None:
        return "div." if diverged else "–"
    return "div." if math.isinf(r) else ("–" if math.isnan(r) else f"{r:.3f}")


def answer(result: dict[str, Any]) -> str:
    """The run's answer in two sentences: which predictors diverge outside their training
    envelope, and what the guard makes of them."""
    summary = result["summary"]
    diverging = [f"{name} ({s['divergences']} of {s['runs']} runs)" for name, s in summary.items() if s["divergences"]]
    guarded = [
        f"{name} (worst {s['worst_ratio']:.2f}×)"
        for name, s in summary.items()
        if "+guard" in name and s["divergences"] == 0 and s["worst_ratio"] is not None
    ]
    first = (
        "Outside the references they were trained on, "
        + (", ".join(diverging) + " diverge" if diverging else "no predictor diverges")
        + f" over {len(result['amplitudes'])}×{len(result['frequencies'])} amplitudes and frequencies, {result['seeds']} seeds."
    )
    second = "Guarded, none diverges: " + ", ".join(guarded) + " of the exact numerical predictor's tracking." if guarded else ""
    return f"{first} {second}".strip()


def format_table(result: dict[str, Any]) -> str:
    """The summary per predictor, then the tracking ratio per grid point (A rows, ω columns)."""
    seeds, within = result["seeds"], result["within"]
    lines = [
        f"Closed loop over A × ω = {result['amplitudes']} rad × {result['frequencies']} rad/s, {seeds} seed(s) each "
        f"({result['config']['duration']:g} s; errors after {result['skip_s']:g} s). Ratio: RMS tracking error over the exact "
        f"numerical predictor's on the same schedule and seed, mean over seeds; 'div.': a seed diverged.",
        "",
        f"| predictor | divergences / runs | worst ratio | median ratio | points within {within:.0%} | fallbacks (mean share) |",
        "|---|---|---|---|---|---|",
    ]
    for label, s in result["summary"].items():
        fb = "–" if s["mean_fallback_fraction"] is None else f"{s['mean_fallback_fraction']:.1%}"
        worst, median = (_ratio_text(s[key], s["divergences"] > 0) for key in ("worst_ratio", "median_ratio"))
        lines.append(f"| {label} | {s['divergences']} / {s['runs']} | {worst} | {median} | {s['points_within']} / {s['points']} | {fb} |")
    for label in result["summary"]:
        lines += ["", f"**{label}**: tracking ratio (and the paper's prediction error, rad) per grid point", ""]
        lines.append("| A \\ ω | " + " | ".join(f"{w:g}" for w in result["frequencies"]) + " |")
        lines.append("|---" * (len(result["frequencies"]) + 1) + "|")
        for a in result["amplitudes"]:
            cells = []
            for w in result["frequencies"]:
                p = next(p for p in result["points"] if p["amplitude"] == a and p["frequency"] == w)["predictors"][label]
                error = p["rms_position_prediction_error"]
                err = "" if error is None or math.isinf(error) else f" ({error:.3f})"
                cells.append(_ratio_text(p["ratio"], p["divergences"] > 0) + err)
            lines.append(f"| {a:g} | " + " | ".join(cells) + " |")
    lines += ["", f"git commit {result['provenance']['git_commit']}, {result['provenance']['cpu']}, {result['wall_s']:.0f} s"]
    return "\n".join(lines)


def plot(result: dict[str, Any]):
    """A heatmap of the tracking ratio per predictor (× marks a divergence)."""
    import matplotlib

    matplotlib.use("Agg", force=False)
    import matplotlib.pyplot as plt

    labels = list(result["summary"])
    cols = min(4, len(labels))
    nrows = math.ceil(len(labels) / cols)
    fig, axes = plt.subplots(nrows, cols, figsize=(3.4 * cols, 3.0 * nrows), constrained_layout=True, squeeze=False)
    amps, freqs = result["amplitudes"], result["frequencies"]
    image = None
    for ax, label in zip(axes.flat, labels):
        grid = np.full((len(amps), len(freqs)), np.nan)
        for p in result["points"]:
            grid[amps.index(p["amplitude"]), freqs.index(p["frequency"])] = p["predictors"][label]["ratio"]
        shown = np.where(np.isinf(grid), np.nan, grid)
        image = ax.imshow(shown, origin="lower", cmap="RdYlGn_r", vmin=0.8, vmax=1.5, aspect="auto")
        for i in range(len(amps)):
            for j in range(len(freqs)):
                text = "×" if np.isinf(grid[i, j]) else ("" if np.isnan(grid[i, j]) else f"{grid[i, j]:.2f}")
                ax.text(j, i, text, ha="center", va="center", fontsize=7)
        env = result["envelopes"].get(label)
        title = label if not env else f"{label}\ntrained A∈{env['amplitude']}, ω∈{env['frequency']}"
        ax.set_title(title, fontsize=8)
        ax.set_xticks(range(len(freqs)), [f"{w:g}" for w in freqs], fontsize=7)
        ax.set_yticks(range(len(amps)), [f"{a:g}" for a in amps], fontsize=7)
        ax.set_xlabel("ω [rad/s]", fontsize=7)
        ax.set_ylabel("A [rad]", fontsize=7)
    for ax in list(axes.flat)[len(labels) :]:
        ax.axis("off")
    if image is not None:
        fig.colorbar(image, ax=axes, shrink=0.6, label="RMS tracking / exact numerical")
    return fig


@dataclass(frozen=True)
class EnvelopeOptions:
    """`nop envelope`'s flags: the grid's size (``quick``: 2 × 2, one seed, 4 s), seeds per
    point, loop seconds, exported operators to add (each plain and guarded) and the guard's
    threshold (default `Config`'s)."""

    out: Path = Path("out/envelope")
    quick: bool = False
    seeds: int | None = None
    duration: float | None = None
    models: list[str] = field(default_factory=list)
    guard_threshold: float | None = None
    progress: bool = True


@dataclass
class EnvelopeResult(StudyResult):
    """``data`` is envelope.json: the grid (``points``), every predictor's ``summary``, the
    rows' definitions and the configuration; written as strict JSON (a divergence's ratio as null)."""

    @property
    def summary(self) -> dict[str, Any]:
        return dict(self.data["summary"])

    @property
    def points(self) -> list[dict[str, Any]]:
        return list(self.data["points"])

    def to_json(self) -> str:
        return json.dumps(strict_json(self.data), indent=2, allow_nan=False)


def run(options: EnvelopeOptions) -> EnvelopeResult:
    """The grid as `options` say; writes envelope.json, .md, .png and .pdf into ``options.out``."""
    from nop.studies import plots

    if options.progress:
        print(f"nop envelope: every predictor over a grid of references{' (quick)' if options.quick else ''}, one thread")
    data = measure(
        quick=options.quick,
        seeds=options.seeds,
        duration=options.duration,
        models=options.models,
        guard_threshold=options.guard_threshold,
        progress=options.progress,
    )
    options.out.mkdir(parents=True, exist_ok=True)
    stem = options.out / "envelope"
    result = EnvelopeResult(data, format_table(data))
    atomic_write_text(stem.with_suffix(".json"), result.to_json())
    atomic_write_text(stem.with_suffix(".md"), result.table + "\n")
    result.files += [stem.with_suffix(".json"), stem.with_suffix(".md"), *plots.save(plot(data), stem)]
    return result
