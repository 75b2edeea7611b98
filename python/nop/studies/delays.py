"""`nop delays`: the delay nobody knows exactly, estimated online (issue 39).

The paper's closed loop (xArm6, its gains, `Sampling.paper()`, noise σ = 0.005, 20 s)
where the compensator is told D = 0.2 s as a first guess and only that the true delay
lies in ``delay_range = (0.05, 0.5)`` s; it estimates the delay online
(`nop.simulate(delay_range=...)`) while the plant's input has its own delay
(``plant_delay``), never seen by the compensator. Each is measured against the loop
that *knows* the delay. All in one run:

1. **Targets** (issue 39 item 3): true delays `TRUTHS` × seeds, exact numerical
   predictor: divergences of the known-delay and the estimating loop, the largest
   |D̂ − D| over the measurements at t ≥ `SETTLE_S`, the RMS tracking error over
   t ≥ `SKIP_S` of both and their ratio.
2. **Per input** (item 4): for seed s one delay per input, a permutation of
   linspace(0.15, 0.25, 6) drawn with numpy ``default_rng(s)``; ``per_input=True``
   against the per-input known loop (``delay_options={"estimate": False,
   "first_guess": truths}``), and the single-delay loop told 0.2 s without estimation.
3. **Drift and jitter** (item 5): `random_walk_trace` and `jitter_trace` (seeded,
   documented below) as the plant's D(t); the estimating loop with each fading
   ``memory`` of `MEMORIES` against the loop given D(t) (``delay_variation``
   piecewise, the trace quantised to 1 ms by `quantise`) and the loop told 0.2 s.
4. **Ratio sweep** (item 8): true delays 0.1–0.4 s (0.5–2× the told 0.2 s), seed 0,
   for the exact numerical predictor, the 20 ms numerical predictor and the bundled
   P̂ (``case2``): told only, estimated, and the loop that knows the delay (P̂'s card
   refuses delays other than its 0.2 s: "n/a").
5. **Margin** of the known-delay loop: the shipped config told 0.2 s, no estimation,
   true delays 0.15–0.25 s in 5 ms steps, every seed: the range of true delays around
   0.2 s without a divergence, and the range tracking within 10 % of the known loop.

A run that diverges (`DivergenceError`) counts as diverged, its ratio infinite (null in
the JSON); a loop the core refuses (`ConfigError`, P̂'s card) is "n/a" with the
message. Writes ``delays.{md,json,png,pdf}`` (atomic) with the config, the commit and
the machine. The runs are independent and go to ``workers`` processes.
"""

from __future__ import annotations

import json
import math
import time
from collections.abc import Iterable
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from nop.config import atomic_write_text
from nop.studies.report import StudyResult, strict_json

TOLD = 0.2  # s: the compensator's first guess, the delay the shipped config is told
RANGE = (0.05, 0.5)  # s: the delay_range the estimating loop is given
TRUTHS = (0.1, 0.15, 0.2, 0.25, 0.3, 0.35, 0.4)
PER_INPUT_SPAN = (0.15, 0.25)
MEMORIES = (1.0, 2.0, 5.0)  # s: delay_options["memory"] tried on the drifting delays (the default is 2)
RATIO_TRUTHS = tuple(round(0.1 + 0.025 * i, 4) for i in range(13))
MARGIN_TRUTHS = tuple(round(0.15 + 0.005 * i, 4) for i in range(21))
PREDICTORS = (("numerical", "numerical", 0.0), ("numerical, 20 ms", "numerical", 0.02), ("case2", "case2", 0.0))
SKIP_S = 5.0  # s: the RMS tracking error is over t ≥ 5 s
SETTLE_S = 3.0  # s: the estimate's error counts from 3 s on
ESTIMATE_WITHIN = 0.002  # s: the target on |D̂ − D| after SETTLE_S
WITHIN = 0.10  # the target on tracking against the known loop (constant and per-input delays)
WITHIN_DRIFT = 0.25  # the target against the loop given D(t)
DT = 0.001  # s: the loop's step (Config.dt), the quantum of a known delay
FIGURE_TRUTH = 0.3  # s: the constant case the figure plots (seed 0)
QUICK: dict[str, Any] = {"truths": (0.15, 0.3), "ratio": (0.1, 0.2, 0.3), "margin": (0.19, 0.2, 0.21), "memories": (2.0,), "duration": 8.0}


def random_walk_trace(seed: int, duration: float = 20.0, center: float = TOLD, spread: float = 0.2, max_slope: float = 0.01) -> np.ndarray:
    """A delay that drifts: a random walk of ±`spread` (fraction) around `center` s whose
    slope never exceeds `max_slope` s/s, as (S, 2) rows (t, D(t)) every 0.1 s (linear in
    between). The slope itself walks: every 0.1 s it moves by N(0, (max_slope/2)²) and is
    clipped to ±max_slope; D starts at `center` and is reflected (slope reversed) at
    center·(1 ± spread). Seeded with numpy ``default_rng(seed)``."""
    rng = np.random.default_rng(seed)
    knot = 0.1
    lo, hi = center * (1 - spread), center * (1 + spread)
    times = np.arange(0.0, duration + knot / 2, knot)
    d, slope, out = center, 0.0, []
    for _ in times:
        out.append(d)
        slope = float(np.clip(slope + rng.normal(0.0, max_slope / 2), -max_slope, max_slope))
        d += slope * knot
        if d > hi or d < lo:
            bound = hi if d > hi else lo
            d, slope = 2 * bound - d, -slope
    return np.column_stack([times, out])


def jitter_trace(  # noqa: PLR0913 — the trace's documented knobs
    seed: int,
    duration: float = 20.0,
    base: float = TOLD,
    burst_rate: float = 0.3,
    burst_size: tuple[float, float] = (0.02, 0.04),
    burst_length: tuple[float, float] = (0.5, 2.0),
    ramp: float = 0.08,
    jitter: float = 0.002,
) -> np.ndarray:
    """A delay like a network's, as (S, 2) rows (t, D(t)) every 10 ms (linear in between):
    `base` s, plus bursts (congestion, a route change) arriving as a Poisson process of
    `burst_rate` per second, each a step of ±`burst_size` s (uniform size, random sign)
    held for a uniform `burst_length` s and entered and left over `ramp` s (slope ≤ 0.5,
    so inputs stay in order), overlapping bursts adding up; plus fast jitter, uniform in
    ±`jitter` s at knots every 20 ms. Clipped to [base/2, 1.5·base]. Seeded with numpy
    ``default_rng(seed)``."""
    rng = np.random.default_rng(seed)
    t = np.round(np.arange(0.0, duration + 0.005, 0.01), 6)
    d = np.full(t.size, base)
    start = rng.exponential(1 / burst_rate)
    while start < duration:
        size = rng.uniform(*burst_size) * rng.choice([-1.0, 1.0])
        end = start + rng.uniform(*burst_length)
        up = np.clip((t - start) / ramp, 0.0, 1.0)
        down = np.clip((t - end) / ramp, 0.0, 1.0)
        d += size * (up - down)
        start = end + ramp + rng.exponential(1 / burst_rate)
    knots = np.arange(0.0, duration + 0.02, 0.02)
    d += np.interp(t, knots, rng.uniform(-jitter, jitter, knots.size))
    return np.column_stack([t, np.clip(d, base / 2, 1.5 * base)])


def quantise(trace: np.ndarray, duration: float, dt: float = DT) -> dict[str, Any]:
    """`trace` (rows (t, D)) on the loop's grid as `Config.delay_variation`'s piecewise
    form: D(k·dt) rounded to whole steps, a switching time wherever it changes; with
    ``delay``, the quantised D(0) (the base delay the config needs)."""
    k = np.arange(int(round(duration / dt)) + 1)
    steps = np.round(np.interp(k * dt, trace[:, 0], trace[:, 1]) / dt).astype(int)
    change = np.flatnonzero(np.diff(steps)) + 1
    return {
        "delay": round(steps[0] * dt, 6),
        "variation": {
            "kind": "piecewise",
            "times": [round(i * dt, 6) for i in change],
            "delays": [round(steps[i] * dt, 6) for i in change],
        },
    }


def per_input_truths(seed: int, inputs: int = 6) -> list[float]:
    """The per-input delays of seed `seed`: a permutation of linspace(0.15, 0.25, inputs)
    drawn with numpy ``default_rng(seed)``."""
    return [round(float(d), 6) for d in np.random.default_rng(seed).permutation(np.linspace(*PER_INPUT_SPAN, inputs))]


def _spec(  # noqa: PLR0913 — one closed loop's keyword options
    seed: int,
    duration: float,
    *,
    delay: float = TOLD,
    predictor: str = "numerical",
    predictor_step: float = 0.0,
    delay_range: tuple[float, float] | None = None,
    per_input: bool = False,
    delay_options: dict[str, Any] | None = None,
    plant_delay: Any = None,
    delay_variation: dict[str, Any] | None = None,
    keep_trace: bool = False,
) -> dict[str, Any]:
    """One closed loop as plain data (it crosses to a worker process and keys the cache)."""
    config: dict[str, Any] = {"delay": delay, "duration": duration}
    if predictor_step:
        config["predictor_step"] = predictor_step
    if delay_variation is not None:
        config["delay_variation"] = delay_variation
    return {
        "config": config,
        "predictor": predictor,
        "seed": seed,
        "delay_range": list(delay_range) if delay_range else None,
        "per_input": per_input,
        "delay_options": delay_options,
        "plant_delay": plant_delay,
        "keep_trace": keep_trace,
    }


def run_one(spec: dict[str, Any]) -> dict[str, Any]:
    """One closed loop of `_spec`: its RMS tracking error over t ≥ `SKIP_S`, or diverged /
    refused with the message; with estimation, the largest |D̂ − D| after `SETTLE_S` (over
    inputs too), the last estimate and its standard error (and the whole trajectory if
    ``keep_trace``)."""
    from nop.config import Config
    from nop.errors import ConfigError, DivergenceError
    from nop.simulation import simulate

    kwargs = {k: spec[k] for k in ("delay_range", "delay_options", "plant_delay") if spec[k] is not None}
    if spec["per_input"]:
        kwargs["per_input"] = True
    if "delay_range" in kwargs:
        kwargs["delay_range"] = tuple(kwargs["delay_range"])
    try:
        r = simulate(config=Config(**spec["config"]), predictor=spec["predictor"], seed=spec["seed"], **kwargs)
    except DivergenceError as e:
        return {"diverged": True, "message": str(e)}
    except ConfigError as e:
        return {"diverged": False, "refused": True, "message": str(e).replace(str(Path.cwd()) + "/", "")}
    out: dict[str, Any] = {"diverged": False, "rms_tracking_error": float(r.metrics(skip=SKIP_S)["rms_tracking_error"])}
    de = r.delay_estimate
    if de is not None and spec["delay_range"] is not None:
        t, est, se, truth = (np.asarray(de[k]) for k in ("t", "estimates", "standard_errors", "truth"))
        after = t >= SETTLE_S
        error = np.abs(est - truth).max(axis=1)
        out["max_estimate_error"] = float(error[after].max()) if after.any() else math.nan
        # When the estimate last was more than ESTIMATE_WITHIN off (over inputs): from then on it stays within.
        off = np.flatnonzero(error > ESTIMATE_WITHIN)
        out["within_from"] = float(t[off[-1] + 1]) if off.size and off[-1] + 1 < t.size else (0.0 if not off.size else math.inf)
        out["final_estimate"] = est[-1].tolist()
        out["final_standard_error"] = se[-1].tolist()
        if spec["keep_trace"]:
            out["trace"] = {"t": t.tolist(), "estimates": est.tolist(), "standard_errors": se.tolist(), "truth": truth.tolist()}
    return out


def _key(spec: dict[str, Any]) -> str:
    return json.dumps(spec, sort_keys=True)


def _run_all(specs: Iterable[dict[str, Any]], workers: int, progress: bool) -> dict[str, dict[str, Any]]:
    """Every distinct loop of `specs`, in `workers` processes (spawned: the core's threads
    are never forked); returns key → result."""
    unique = {_key(s): s for s in specs}
    keys = list(unique)
    if progress:
        print(f"  {len(keys)} closed loops on {workers} worker(s)", flush=True)
    if workers <= 1:
        return {k: run_one(unique[k]) for k in keys}
    import multiprocessing
    from concurrent.futures import ProcessPoolExecutor

    results: dict[str, dict[str, Any]] = {}
    with ProcessPoolExecutor(max_workers=workers, mp_context=multiprocessing.get_context("spawn")) as pool:
        for i, (k, r) in enumerate(zip(keys, pool.map(run_one, [unique[k] for k in keys], chunksize=4))):
            results[k] = r
            if progress and (i + 1) % 50 == 0:
                print(f"  {i + 1} / {len(keys)}", flush=True)
    return results


@dataclass(frozen=True)
class DelaysOptions:
    """`nop delays`'s flags.

    Attributes:
        out: output folder (default ``out/delays``), created with its parents.
        quick: a smoke run: true delays 0.15 and 0.3 s, one seed, 8 s loops, memory 2 s only,
            a 3-point ratio sweep and margin (seconds, for CI).
        seeds: seeds 0..seeds−1 of every part but the ratio sweep (seed 0); default 3, quick 1.
        duration: closed-loop seconds (default 20, quick 8).
        workers: processes running the loops (default 2).
        progress: print progress lines.
    """

    out: Path = Path("out/delays")
    quick: bool = False
    seeds: int | None = None
    duration: float | None = None
    workers: int = 2
    progress: bool = True


@dataclass
class DelaysResult(StudyResult):
    """``data`` is delays.json: ``targets``, ``per_input``, ``drift``, ``ratio_sweep`` and
    ``margin`` (each its runs and summary), ``summary`` (each target met or not with its
    worst value), the settings and provenance; strict JSON (a divergence's ratio as null)."""

    @property
    def summary(self) -> list[dict[str, Any]]:
        return list(self.data["summary"])

    def to_json(self) -> str:
        return json.dumps(strict_json(self.data), indent=2, allow_nan=False)


def _ratio(mine: dict[str, Any], ref: dict[str, Any]) -> float:
    """RMS tracking of `mine` over `ref`'s: infinite if `mine` diverged, NaN if `ref` has none."""
    if mine.get("diverged"):
        return math.inf
    if ref.get("diverged") or ref.get("refused") or mine.get("refused"):
        return math.nan
    return mine["rms_tracking_error"] / ref["rms_tracking_error"]


def _plan(seeds: list[int], duration: float, quick: bool) -> dict[str, Any]:
    """Every loop of the study, by part, as `_spec`s (the keys the parts read back)."""
    truths = QUICK["truths"] if quick else TRUTHS
    plan: dict[str, Any] = {"targets": [], "per_input": [], "drift": [], "ratio": [], "margin": []}
    for d in truths:
        for s in seeds:
            known = _spec(s, duration, delay=d, plant_delay=d)
            est = _spec(s, duration, delay_range=RANGE, plant_delay=d, keep_trace=(d == FIGURE_TRUTH and s == 0))
            plan["targets"].append({"truth": d, "seed": s, "known": known, "estimating": est})
    for s in seeds:
        tr = per_input_truths(s)
        known = _spec(s, duration, delay_range=RANGE, per_input=True, delay_options={"estimate": False, "first_guess": tr}, plant_delay=tr)
        est = _spec(s, duration, delay_range=RANGE, per_input=True, plant_delay=tr, keep_trace=(s == 0))
        plan["per_input"].append({"truths": tr, "seed": s, "known": known, "estimating": est, "told": _spec(s, duration, plant_delay=tr)})
    for kind, make in (("random_walk", random_walk_trace), ("jitter", jitter_trace)):
        for s in seeds:
            trace = make(s, duration)
            plant = {"times": trace[:, 0].round(6).tolist(), "delays": trace[:, 1].round(7).tolist()}
            q = quantise(trace, duration)
            case = {"kind": kind, "seed": s, "given": _spec(s, duration, delay=q["delay"], delay_variation=q["variation"])}
            case["told"] = _spec(s, duration, plant_delay=plant)
            case["estimating"] = {
                m: _spec(s, duration, delay_range=RANGE, delay_options={"memory": m}, plant_delay=plant, keep_trace=(s == 0 and m == 2.0))
                for m in (QUICK["memories"] if quick else MEMORIES)
            }
            case["range"] = [float(trace[:, 1].min()), float(trace[:, 1].max())]
            case["max_slope"] = float(np.abs(np.diff(trace[:, 1]) / np.diff(trace[:, 0])).max())
            plan["drift"].append(case)
    for d in QUICK["ratio"] if quick else RATIO_TRUTHS:
        row: dict[str, Any] = {"truth": d, "ratio": d / TOLD}
        for label, name, step in PREDICTORS:
            row[label] = {
                "known": _spec(0, duration, delay=d, predictor=name, predictor_step=step, plant_delay=d),
                "told": _spec(0, duration, predictor=name, predictor_step=step, plant_delay=d),
                "estimating": _spec(0, duration, predictor=name, predictor_step=step, delay_range=RANGE, plant_delay=d),
            }
        plan["ratio"].append(row)
    for d in QUICK["margin"] if quick else MARGIN_TRUTHS:
        for s in seeds:
            plan["margin"].append(
                {"truth": d, "seed": s, "told": _spec(s, duration, plant_delay=d), "known": _spec(s, duration, delay=d, plant_delay=d)}
            )
    return plan


def _specs_of(x: Any) -> Iterable[dict[str, Any]]:
    """Every `_spec` inside the plan `x`."""
    if isinstance(x, dict):
        if "config" in x and "keep_trace" in x:
            yield x
            return
        for v in x.values():
            yield from _specs_of(v)
    elif isinstance(x, list):
        for v in x:
            yield from _specs_of(v)


def _resolve(x: Any, results: dict[str, dict[str, Any]]) -> Any:
    """The plan `x` with every `_spec` replaced by its result."""
    if isinstance(x, dict):
        if "config" in x and "keep_trace" in x:
            return results[_key(x)]
        return {k: _resolve(v, results) for k, v in x.items()}
    if isinstance(x, list):
        return [_resolve(v, results) for v in x]
    return x


def _worst(values: Iterable[float]) -> float:
    vs = [v for v in values if not math.isnan(v)]
    return max(vs) if vs else math.nan


def _target(name: str, scope: str, worst: float, met: bool, unit: str) -> dict[str, Any]:
    return {"target": name, "scope": scope, "worst": worst, "unit": unit, "met": bool(met)}


def _summarise_targets(part: list[dict[str, Any]], scope: str) -> list[dict[str, Any]]:
    """The three targets of items 3–4 over the cases of `part` (each with known and estimating)."""
    for c in part:
        c["ratio"] = _ratio(c["estimating"], c["known"])
    diverged = sum(c["estimating"]["diverged"] for c in part) + sum(c["known"]["diverged"] for c in part)
    errors = [c["estimating"].get("max_estimate_error", math.inf) if not c["estimating"]["diverged"] else math.inf for c in part]
    worst_error, worst_ratio = _worst(errors), _worst(c["ratio"] for c in part)
    return [
        _target("no divergence", scope, diverged, diverged == 0, f"diverged of {2 * len(part)} runs (known and estimating)"),
        _target(
            f"estimate within {ESTIMATE_WITHIN * 1e3:g} ms after {SETTLE_S:g} s", scope, worst_error, worst_error <= ESTIMATE_WITHIN, "s"
        ),
        _target(f"tracking within {WITHIN:.0%} of the known loop", scope, worst_ratio, worst_ratio <= 1 + WITHIN, "×"),
    ]


def _summarise_drift(drift: list[dict[str, Any]]) -> tuple[list[dict[str, Any]], list[dict[str, Any]]]:
    """Per trace kind and memory: divergences, the ratio to the loop given D(t), the estimate's error."""
    rows, targets = [], []
    for kind in dict.fromkeys(c["kind"] for c in drift):
        cases = [c for c in drift if c["kind"] == kind]
        for c in cases:
            c["told_ratio"] = _ratio(c["told"], c["given"])
        for m in cases[0]["estimating"]:
            runs = [c["estimating"][m] for c in cases]
            ratios = [_ratio(r, c["given"]) for r, c in zip(runs, cases)]
            diverged = sum(r["diverged"] for r in runs)
            row = {
                "kind": kind,
                "memory": float(m),
                "divergences": diverged,
                "runs": len(runs),
                "ratios": ratios,
                "worst_ratio": _worst(ratios),
                "mean_ratio": float(np.mean(ratios)) if ratios else math.nan,
                "worst_estimate_error": _worst(r.get("max_estimate_error", math.inf) for r in runs),
            }
            row["met"] = diverged == 0 and row["worst_ratio"] <= 1 + WITHIN_DRIFT
            rows.append(row)
            scope = f"{kind.replace('_', ' ')}, memory {float(m):g} s"
            targets.append(_target("no divergence", scope, diverged, diverged == 0, f"diverged of {len(runs)} runs"))
            targets.append(
                _target(f"tracking within {WITHIN_DRIFT:.0%} of the loop given D(t)", scope, row["worst_ratio"], row["met"], "×")
            )
    return rows, targets


def _contiguous(truths: list[float], ok: dict[float, bool]) -> list[float] | None:
    """The run of consecutive `truths` around the told delay where `ok` holds: [lo, hi], or None."""
    if not ok.get(TOLD, False):
        return None
    i = truths.index(TOLD)
    lo = hi = i
    while lo > 0 and ok[truths[lo - 1]]:
        lo -= 1
    while hi < len(truths) - 1 and ok[truths[hi + 1]]:
        hi += 1
    return [truths[lo], truths[hi]]


def _summarise_margin(margin: list[dict[str, Any]]) -> dict[str, Any]:
    truths = sorted({c["truth"] for c in margin})
    points = []
    for d in truths:
        cases = [c for c in margin if c["truth"] == d]
        ratios = [_ratio(c["told"], c["known"]) for c in cases]
        points.append(
            {"truth": d, "divergences": sum(c["told"]["diverged"] for c in cases), "runs": len(cases), "worst_ratio": _worst(ratios)}
        )
    alive = {p["truth"]: p["divergences"] == 0 for p in points}
    within = {p["truth"]: p["divergences"] == 0 and p["worst_ratio"] <= 1 + WITHIN for p in points}
    return {"points": points, "no_divergence": _contiguous(truths, alive), "within": _contiguous(truths, within), "step": 0.005}


def measure(options: DelaysOptions) -> dict[str, Any]:
    """Every part of the study; returns everything `run` writes."""
    from nop.config import Config
    from nop.machine import provenance

    t0 = time.perf_counter()
    quick = options.quick
    seeds = list(range(options.seeds or (1 if quick else 3)))
    duration = options.duration or (QUICK["duration"] if quick else 20.0)
    plan = _plan(seeds, duration, quick)
    results = _run_all(_specs_of(plan), options.workers, options.progress)
    parts = _resolve(plan, results)
    summary = _summarise_targets(parts["targets"], "constant delays")
    summary += _summarise_targets(parts["per_input"], "per-input delays")
    for c in parts["per_input"]:
        c["told_ratio"] = _ratio(c["told"], c["known"])
    drift_rows, drift_targets = _summarise_drift(parts["drift"])
    summary += drift_targets
    for row in parts["ratio"]:
        for label, _, _ in PREDICTORS:
            cell = row[label]
            cell["told_ratio"], cell["estimating_ratio"] = _ratio(cell["told"], cell["known"]), _ratio(cell["estimating"], cell["known"])
    return {
        "study": "delays",
        "told": TOLD,
        "delay_range": list(RANGE),
        "seeds": seeds,
        "duration": duration,
        "skip_s": SKIP_S,
        "settle_s": SETTLE_S,
        "estimate_within": ESTIMATE_WITHIN,
        "within": WITHIN,
        "within_drift": WITHIN_DRIFT,
        "memories": list(QUICK["memories"] if quick else MEMORIES),
        "config": Config(delay=TOLD, duration=duration).to_dict(),
        "sampling": "Sampling.paper()",
        "summary": summary,
        "targets": parts["targets"],
        "per_input": parts["per_input"],
        "drift": parts["drift"],
        "drift_summary": drift_rows,
        "ratio_sweep": parts["ratio"],
        "margin": _summarise_margin(parts["margin"]) | {"runs": parts["margin"]},
        "loops": len(results),
        "workers": options.workers,
        "quick": quick,
        "wall_s": time.perf_counter() - t0,
        "provenance": provenance(),
    }


def _ms(x: float | None) -> str:
    return "–" if x is None or (isinstance(x, float) and math.isnan(x)) else ("div." if math.isinf(x) else f"{x * 1e3:.2f}")


def _s(x: float | None) -> str:
    # None: never within (infinite in memory, null in the JSON), or a diverged run.
    return "never" if x is None or math.isinf(x) else f"{x:.2f}"


def _rms(r: dict[str, Any]) -> str:
    if r.get("diverged"):
        return "diverged"
    if r.get("refused"):
        return "n/a"
    return f"{r['rms_tracking_error']:.4f}"


def _x(r: float | None, diverged: bool = True) -> str:
    # None: a non-finite ratio read back from the JSON (strict_json): a divergence, or no reference.
    if r is None:
        return "div." if diverged else "–"
    return "div." if math.isinf(r) else ("–" if math.isnan(r) else f"{r:.3f}")


def _range_text(r: list[float] | None) -> str:
    if not r:
        return "none (the told delay itself fails)"
    return f"{r[0]:g} s alone" if r[0] == r[1] else f"{r[0]:g}–{r[1]:g} s"


def _worst_text(t: dict[str, Any]) -> str:
    w = t["worst"]
    if t["unit"] == "s":
        return f"{_ms(w)} ms" if w is not None else "div."
    if t["unit"] == "×":
        return _x(w) + ("×" if w is not None and math.isfinite(w) else "")
    return f"{w} {t['unit']}"


def answer(result: dict[str, Any]) -> str:
    """The study's answer in two sentences, from its numbers."""
    summary = result["summary"]
    missed: dict[str, list[str]] = {}
    for t in summary:
        if not t["met"]:
            missed.setdefault(t["target"], []).append(f"{t['scope']} {_worst_text(t)}")
    first = (
        f"Told {result['told']:g} s and only that the delay lies in {result['delay_range'][0]:g}–{result['delay_range'][1]:g} s, "
        f"the estimating compensator meets {sum(t['met'] for t in summary)} of {len(summary)} targets"
        + (" (missed, worst values: " + "; ".join(f"{k}: {', '.join(v)}" for k, v in missed.items()) + ")" if missed else "")
        + "."
    )
    m = result["margin"]
    second = (
        f"Without estimation the shipped config told {result['told']:g} s survives true delays of only {_range_text(m['no_divergence'])} "
        f"and tracks within {result['within']:.0%} of the loop that knows the delay only for {_range_text(m['within'])} "
        f"({m['step'] * 1e3:g} ms steps, {len(result['seeds'])} seed(s))."
    )
    return f"{first} {second}"


def _summary_table(result: dict[str, Any]) -> list[str]:
    lines = ["**Targets** (issue 39 items 3–5)", "", "| target | cases | worst | met |", "|---|---|---|---|"]
    for t in result["summary"]:
        lines.append(f"| {t['target']} | {t['scope']} | {_worst_text(t)} | {'met' if t['met'] else '**not met**'} |")
    return lines


def _constant_table(result: dict[str, Any]) -> list[str]:
    lines = [
        "",
        f"**Constant delays**, told {result['told']:g} s (exact numerical predictor): RMS tracking over t ≥ {result['skip_s']:g} s "
        f"and the largest |D̂ − D| after {result['settle_s']:g} s",
        "",
        "| true delay (s) | seed | known loop | estimating | ratio | max error after 3 s (ms) | within 2 ms from (s) "
        "| final D̂ ± s.e. (ms) |",
        "|---|---|---|---|---|---|---|---|",
    ]
    for c in result["targets"]:
        e = c["estimating"]
        final = "–" if "final_estimate" not in e else f"{e['final_estimate'][0] * 1e3:.2f} ± {e['final_standard_error'][0] * 1e3:.2f}"
        err = _ms(e.get("max_estimate_error")) if not e["diverged"] else "div."
        row = f"| {c['truth']:g} | {c['seed']} | {_rms(c['known'])} | {_rms(e)} | {_x(c['ratio'])} | {err} | {_s(e.get('within_from'))} |"
        lines.append(f"{row} {final} |")
    return lines


def _per_input_table(result: dict[str, Any]) -> list[str]:
    lines = [
        "",
        f"**Per-input delays** (`per_input=True`, one delay per joint in {PER_INPUT_SPAN[0]:g}–{PER_INPUT_SPAN[1]:g} s) against the "
        f"per-input known loop, and the single-delay loop told {result['told']:g} s without estimation",
        "",
        "| seed | true delays (ms, joints 1–6) | known loop | estimating | ratio | max error after 3 s (ms, over joints) "
        "| within 2 ms from (s) | told 0.2 s, no estimation | its ratio |",
        "|---|---|---|---|---|---|---|---|---|",
    ]
    for c in result["per_input"]:
        e = c["estimating"]
        err = _ms(e.get("max_estimate_error")) if not e["diverged"] else "div."
        truths = ", ".join(f"{d * 1e3:.0f}" for d in c["truths"])
        lines.append(
            f"| {c['seed']} | {truths} | {_rms(c['known'])} | {_rms(e)} | {_x(c['ratio'])} | {err} | {_s(e.get('within_from'))} | "
            f"{_rms(c['told'])} | {_x(c['told_ratio'])} |"
        )
    return lines


def _drift_table(result: dict[str, Any]) -> list[str]:
    lines = [
        "",
        f"**Drift and jitter**: the estimating loop (told {result['told']:g} s) against the loop given D(t) (quantised to 1 ms), "
        f"per fading memory; ratio = RMS tracking over the given loop's, worst and mean over {len(result['seeds'])} seed(s)",
        "",
        "| trace | memory (s) | divergences | worst ratio | mean ratio | worst max error after 3 s (ms) "
        f"| within {result['within_drift']:.0%} |",
        "|---|---|---|---|---|---|---|",
    ]
    for r in result["drift_summary"]:
        lines.append(
            f"| {r['kind'].replace('_', ' ')} | {r['memory']:g} | {r['divergences']} / {r['runs']} | {_x(r['worst_ratio'])} | "
            f"{_x(r['mean_ratio'])} | {_ms(r['worst_estimate_error'])} | {'met' if r['met'] else '**not met**'} |"
        )
    lines += [
        "",
        "| trace | seed | D(t) range (ms) | steepest slope | given D(t) | told 0.2 s, no estimation |",
        "|---|---|---|---|---|---|",
    ]
    for c in result["drift"]:
        lo, hi = c["range"]
        lines.append(
            f"| {c['kind'].replace('_', ' ')} | {c['seed']} | {lo * 1e3:.0f}–{hi * 1e3:.0f} | {c['max_slope']:.3f} s/s | "
            f"{_rms(c['given'])} | {_rms(c['told'])} ({_x(c['told_ratio'])}) |"
        )
    return lines


def _ratio_table(result: dict[str, Any]) -> list[str]:
    labels = [p[0] for p in PREDICTORS]
    head = " | ".join(f"{label}: known | told | estimated" for label in labels)
    lines = [
        "",
        f"**Ratio sweep** (seed 0): RMS tracking over t ≥ {result['skip_s']:g} s against the true/told delay ratio; "
        "known: the loop told the truth; n/a: refused (the reason below)",
        "",
        f"| true delay (s) | true/told | {head} |",
        "|---|---|" + "---|---|---|" * len(labels),
    ]
    reasons: dict[str, str] = {}
    for row in result["ratio_sweep"]:
        cells = []
        for label in labels:
            for k in ("known", "told", "estimating"):
                r = row[label][k]
                cells.append(_rms(r))
                if r.get("refused"):
                    reasons.setdefault(label, r["message"])
        lines.append(f"| {row['truth']:g} | {row['ratio']:.3g}× | " + " | ".join(cells) + " |")
    for label, why in reasons.items():
        lines.append(f"\n{label} n/a: {why}")
    return lines


def _margin_table(result: dict[str, Any]) -> list[str]:
    m = result["margin"]
    lines = [
        "",
        f"**The known-delay loop's margin**: the shipped config told {result['told']:g} s, no estimation, against the loop told the truth "
        f"(worst over {len(result['seeds'])} seed(s)). No divergence for true delays {_range_text(m['no_divergence'])}; "
        f"tracking within {result['within']:.0%} for {_range_text(m['within'])}.",
        "",
        "| true delay (s) | " + " | ".join(f"{p['truth']:g}" for p in m["points"]) + " |",
        "|---|" + "---|" * len(m["points"]),
        "| divergences | " + " | ".join(f"{p['divergences']}/{p['runs']}" for p in m["points"]) + " |",
        "| worst ratio | " + " | ".join(_x(p["worst_ratio"], p["divergences"] > 0) for p in m["points"]) + " |",
    ]
    return lines


def format_table(result: dict[str, Any]) -> str:
    """The targets (met or not, worst values), then each part's table."""
    lines = _summary_table(result) + _constant_table(result) + _per_input_table(result) + _drift_table(result)
    lines += _ratio_table(result) + _margin_table(result)
    lines += ["", f"git commit {result['provenance']['git_commit']}, {result['provenance']['cpu']}, {result['wall_s']:.0f} s"]
    return "\n".join(lines)


def _estimate_panel(ax: Any, trace: dict[str, Any] | None, title: str) -> None:
    if trace is None:
        ax.set_title(f"{title}: not run", fontsize=9)
        return
    t = np.asarray(trace["t"])
    est, se, truth = (np.asarray(trace[k]) * 1e3 for k in ("estimates", "standard_errors", "truth"))
    colors = [f"C{i}" for i in range(est.shape[1])]
    for g in range(est.shape[1]):
        ax.plot(t, truth[:, g], color=colors[g], ls="--", lw=1.0)
        ax.plot(t, est[:, g], color=colors[g], lw=1.2)
        ax.fill_between(t, est[:, g] - se[:, g], est[:, g] + se[:, g], color=colors[g], alpha=0.2, lw=0)
    lo, hi = float(truth.min()), float(truth.max())
    pad = max(10.0, 0.3 * (hi - lo))
    ax.set_ylim(min(lo, 200.0) - pad, max(hi, 200.0) + pad)
    ax.set_title(title, fontsize=9)
    ax.set_xlabel("t [s]", fontsize=8)
    ax.set_ylabel("delay [ms]", fontsize=8)
    ax.tick_params(labelsize=7)
    ax.grid(alpha=0.3)


def _ratio_panel(ax: Any, result: dict[str, Any]) -> None:
    rows = result["ratio_sweep"]
    x = [r["ratio"] for r in rows]
    finite = [
        r[label][k]["rms_tracking_error"]
        for r in rows
        for label, _, _ in PREDICTORS
        for k in ("known", "told", "estimating")
        if "rms_tracking_error" in r[label][k]
    ]
    top = 1.6 * max(finite) if finite else 1.0
    styles = {"known": (":", "o"), "told": ("--", "x"), "estimating": ("-", "^")}
    for i, (label, _, _) in enumerate(PREDICTORS):
        for j, (k, (ls, marker)) in enumerate(styles.items()):
            y = [r[label][k].get("rms_tracking_error", math.nan) for r in rows]
            div = [xi for xi, r in zip(x, rows) if r[label][k].get("diverged")]
            if all(math.isnan(v) for v in y) and not div:
                continue  # refused throughout
            ax.plot(x, y, color=f"C{i}", ls=ls, marker=marker, ms=4, label=f"{label}, {k}")
            # Divergences on a band above the finite values, one row per line so that none hides another.
            ax.plot(div, [top * 1.1 ** (3 * i + j)] * len(div), color=f"C{i}", ls="none", marker=marker, ms=5)
    ax.set_yscale("log")
    ax.axhline(top / 1.1, color="gray", lw=0.5)
    ax.text(x[-1], top / 1.12, "above: diverged", fontsize=7, color="gray", va="top", ha="right")
    ax.set_ylim(None, top * 1.1**9)
    from matplotlib.ticker import FixedLocator, FuncFormatter, NullFormatter

    # Numbers only below the divergence band (its height means nothing).
    ticks = [m * 10.0**e for e in range(-3, 4) for m in (1, 2, 5) if m * 10.0**e <= top / 1.1]
    ax.yaxis.set_major_locator(FixedLocator(ticks))
    ax.yaxis.set_major_formatter(FuncFormatter(lambda v, _: f"{v:g}"))
    ax.yaxis.set_minor_formatter(NullFormatter())
    ax.set_xlabel(f"true / told delay (told {result['told']:g} s)", fontsize=8)
    ax.set_ylabel(f"RMS tracking, t ≥ {result['skip_s']:g} s", fontsize=8)
    ax.set_title("Tracking against the delay ratio (seed 0)", fontsize=9)
    ax.tick_params(labelsize=7)
    ax.grid(alpha=0.3, which="both")
    ax.legend(fontsize=7, ncol=3, loc="upper left", bbox_to_anchor=(0.0, -0.18), frameon=False)


def plot(result: dict[str, Any]):
    """The estimate over time (D̂ ± standard error, solid and band, against the truth,
    dashed) for a constant, a per-input, a random-walk and a jittered case, and the
    tracking against the ratio of true to told delay."""
    import matplotlib

    matplotlib.use("Agg", force=False)
    import matplotlib.pyplot as plt

    fig = plt.figure(figsize=(11, 10.5), constrained_layout=True)
    grid = fig.add_gridspec(3, 2, height_ratios=[1, 1, 1.35])
    constant = next((c["estimating"].get("trace") for c in result["targets"] if "trace" in c["estimating"]), None)
    truth = next((c["truth"] for c in result["targets"] if "trace" in c["estimating"]), None)
    per_input = next((c["estimating"].get("trace") for c in result["per_input"] if "trace" in c["estimating"]), None)
    drifts = {c["kind"]: t.get("trace") for c in result["drift"] for t in c["estimating"].values() if "trace" in t}
    _estimate_panel(fig.add_subplot(grid[0, 0]), constant, f"(a) constant delay {truth:g} s, told {result['told']:g} s")
    _estimate_panel(fig.add_subplot(grid[0, 1]), per_input, "(b) per-input delays (6 joints)")
    _estimate_panel(fig.add_subplot(grid[1, 0]), drifts.get("random_walk"), "(c) random walk ±20 %, memory 2 s")
    _estimate_panel(fig.add_subplot(grid[1, 1]), drifts.get("jitter"), "(d) network-like jitter, memory 2 s")
    _ratio_panel(fig.add_subplot(grid[2, :]), result)
    fig.suptitle("Online delay estimate (solid, ± standard error) against the true delay (dashed); seed 0", fontsize=10)
    return fig


def run(options: DelaysOptions) -> DelaysResult:
    """The study as `options` say; writes delays.json, .md, .png and .pdf into ``options.out``."""
    from nop.studies import plots

    if options.progress:
        print(f"nop delays: the delay estimated online against the loop that knows it{' (quick)' if options.quick else ''}")
    data = measure(options)
    options.out.mkdir(parents=True, exist_ok=True)
    stem = options.out / "delays"
    result = DelaysResult(data, format_table(data))
    atomic_write_text(stem.with_suffix(".json"), result.to_json())
    atomic_write_text(stem.with_suffix(".md"), answer(data) + "\n\n" + result.table + "\n")
    result.files += [stem.with_suffix(".json"), stem.with_suffix(".md"), *plots.save(plot(data), stem)]
    return result
