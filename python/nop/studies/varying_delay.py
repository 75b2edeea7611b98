"""The closed loop under a time-varying delay: a delay-input P̂ against the exact numerical
predictor, with the same delay, seeds, schedule and noise (the paper's setting otherwise:
`nop.simulate` defaults, measurement noise σ = 0.005, `Sampling.paper()`, 20 s).

    python training/eval_varying_delay.py --model out/varying/xarm6_case2_varying.onnx

The delay variation is the model card's (``delay_input.variation``) unless `amplitude` and
`frequency` say otherwise. The record (JSON, `VaryingDelayOptions.out`): each seed's RMS
tracking error (t ≥ `skip`) and position prediction error for both predictors, their ratio,
a divergence if any, the card's metrics, and the machine and commit."""

from __future__ import annotations

import json
import time
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from nop import _core
from nop.config import Config, atomic_write_bytes
from nop.errors import DivergenceError, config_error
from nop.machine import provenance
from nop.studies.report import StudyResult

PREDICTORS = ("numerical", "case2")
"""The exact numerical predictor, then the delay-input P̂ under test."""


@dataclass(frozen=True)
class VaryingDelayOptions:
    """What `run` measures."""

    model: Path
    """A delay-input P̂ (``.onnx`` with its card, which has ``delay_input``)."""
    seeds: tuple[int, ...] = (0, 1, 2)
    """One closed loop per predictor and seed."""
    amplitude: float | None = None
    """Sinusoid amplitude a of D(t), s; None: the card's."""
    frequency: float | None = None
    """Sinusoid frequency ω of D(t), rad/s; None: the card's."""
    noise_std: float = 0.005
    """Measurement noise σ, rad and rad/s (the published figure)."""
    skip: float = 1.0
    """RMS over t ≥ skip, s."""
    out: Path = Path("out/varying/closed_loop.json")
    """The JSON record written."""
    progress: bool = True
    """Print each seed's row and the summary."""


@dataclass
class VaryingDelayResult(StudyResult):
    """``data`` is the JSON record: ``seeds`` (one row per seed), ``tracking_ratio_max`` (None
    when a loop diverged), ``diverged``, the delay, the card's metrics and provenance."""

    @property
    def ratios(self) -> list[float]:
        """RMS tracking error of P̂ over the numerical predictor's, per seed that ran through."""
        return [r["tracking_ratio"] for r in self.data["seeds"] if "tracking_ratio" in r]


def _row(options: VaryingDelayOptions, config: Config, seed: int) -> dict[str, Any]:
    """One seed: both predictors' loops (or their divergence) and the ratio of their tracking."""
    from nop.simulation import simulate

    row: dict[str, Any] = {"seed": seed}
    for predictor in PREDICTORS:
        t0 = time.perf_counter()
        try:
            r = simulate(
                predictor=predictor,
                model=options.model if predictor == "case2" else None,
                config=config,
                sampling=_core.Sampling.paper(),
                noise_std=options.noise_std,
                seed=seed,
            )
            m = r.metrics(skip=options.skip)
            row[predictor] = {k: m[k] for k in ("rms_tracking_error", "rms_position_prediction_error", "predictor_median_ms")}
        except DivergenceError as e:
            row[predictor] = {"diverged": str(e)}
        row[predictor]["wall_seconds"] = time.perf_counter() - t0
    if "rms_tracking_error" in row["case2"]:
        row["tracking_ratio"] = row["case2"]["rms_tracking_error"] / row["numerical"]["rms_tracking_error"]
    return row


def _table(rows: list[dict[str, Any]]) -> str:
    def rms(x: dict[str, Any]) -> str:
        return f"{x['rms_tracking_error']:.4g}" if "rms_tracking_error" in x else "diverged"

    lines = ["| seed | numerical RMS (rad) | P̂ RMS (rad) | P̂ / numerical |", "| --- | --- | --- | --- |"]
    for r in rows:
        ratio = f"{r['tracking_ratio']:.3f}" if "tracking_ratio" in r else "—"
        lines.append(f"| {r['seed']} | {rms(r['numerical'])} | {rms(r['case2'])} | {ratio} |")
    return "\n".join(lines)


def _delay_input_card(model: Path) -> Any:
    """The card of `model`, which must be a delay-input P̂ (a ConfigError naming it otherwise)."""
    card = _core.ModelCard.load(model)
    if card.delay_input is None:
        raise config_error("model", str(model), "a delay-input P̂ (a card with delay_input)")
    return card


def _write_record(path: Path, data: dict[str, Any]) -> Path:
    """The JSON record `data` written atomically to `path` (its folder made); returns the path."""
    out = Path(path)
    out.parent.mkdir(parents=True, exist_ok=True)
    atomic_write_bytes(out, (json.dumps(data, indent=2) + "\n").encode())
    return out


def run(options: VaryingDelayOptions) -> VaryingDelayResult:
    """Both predictors on every seed; writes the record to ``options.out``."""
    say = print if options.progress else (lambda *a, **k: None)
    card = _delay_input_card(options.model)
    variation = dict(card.delay_input["variation"])
    if options.amplitude is not None:
        variation["amplitude"] = options.amplitude
    if options.frequency is not None:
        variation["frequency"] = options.frequency
    config = Config(delay=card.delay, delay_variation=variation)
    rows = []
    for seed in options.seeds:
        rows.append(_row(options, config, seed))
        say(json.dumps(rows[-1]), flush=True)
    ratios = [r["tracking_ratio"] for r in rows if "tracking_ratio" in r]
    data = {
        "model": str(options.model),
        "delay": card.delay,
        "delay_variation": variation,
        "noise_std": options.noise_std,
        "sampling": "Sampling.paper()",
        "skip_s": options.skip,
        "seeds": rows,
        "tracking_ratio_max": max(ratios) if len(ratios) == len(rows) else None,
        "diverged": len(rows) - len(ratios),
        "model_metrics": card.to_dict().get("metrics"),
        "provenance": provenance(),
    }
    out = _write_record(options.out, data)
    say(f"tracking RMS ratio P̂ / numerical: {', '.join(f'{x:.3f}' for x in ratios)}; diverged {data['diverged']}; wrote {out}")
    return VaryingDelayResult(data, _table(rows), [out])


ESTIMATED_TRUTHS = (0.15, 0.175, 0.2, 0.225, 0.25)
"""s: the constant true delays of `run_estimated` (the shipped recipe's N_max is 0.25 s)."""

ESTIMATED_LOOPS = ("known", "numerical", "case2", "case2_told")
"""`run_estimated`'s loops per truth and seed: the exact numerical predictor told the true
delay; the exact numerical predictor and the delay-input P̂, each driven by the online
estimate; and the P̂ told the first guess without estimation (what the estimate buys)."""


@dataclass(frozen=True)
class EstimatedDelayOptions:
    """What `run_estimated` measures (issue 39 item 7): the delay-input P̂ driven by the
    online delay estimate against the exact numerical predictor driven by it."""

    model: Path
    """A delay-input P̂ (``.onnx`` with its card, which has ``delay_input``)."""
    truths: tuple[float, ...] = ESTIMATED_TRUTHS
    """Constant true input delays of the plant (``plant_delay``), s, never told."""
    seeds: tuple[int, ...] = (0, 1, 2)
    """One closed loop per loop kind, truth and seed."""
    delay_range: tuple[float, float] | None = None
    """The range the estimate is given, s; None: the card's, symmetric around its delay up
    to its N_max (0.15–0.25 s for the shipped recipe)."""
    duration: float = 20.0
    """Each loop's length, s (the paper's experiment)."""
    noise_std: float = 0.005
    """Measurement noise σ, rad and rad/s."""
    skip: float = 5.0
    """RMS tracking over t ≥ skip, s (issue 39's 5–20 s)."""
    settle: float = 3.0
    """The estimate's error counts from this time on, s."""
    out: Path = Path("out/varying/estimated.json")
    """The JSON record written."""
    progress: bool = True
    """Print each row and the summary."""


def _estimated_row(
    options: EstimatedDelayOptions, first_guess: float, delay_range: tuple[float, float], truth: float, seed: int
) -> dict[str, Any]:
    """One truth and seed: every loop of `ESTIMATED_LOOPS` (or its divergence), the largest
    |D̂ − D| after `settle` of the estimating ones, and their tracking over the known loop's."""
    import numpy as np

    from nop.simulation import simulate

    row: dict[str, Any] = {"truth": truth, "seed": seed}
    for loop in ESTIMATED_LOOPS:
        predictor = "numerical" if loop in ("known", "numerical") else "case2"
        kwargs: dict[str, Any] = {} if loop == "known" else {"plant_delay": truth}
        if loop in ("numerical", "case2"):
            kwargs["delay_range"] = delay_range
        t0 = time.perf_counter()
        try:
            r = simulate(
                predictor=predictor,
                model=options.model if predictor == "case2" else None,
                config=Config(delay=truth if loop == "known" else first_guess, duration=options.duration),
                sampling=_core.Sampling.paper(),
                noise_std=options.noise_std,
                seed=seed,
                **kwargs,
            )
            m = r.metrics(skip=options.skip)
            row[loop] = {k: m[k] for k in ("rms_tracking_error", "predictor_median_ms")}
            de = r.delay_estimate
            if de is not None and "delay_range" in kwargs:
                t, est, truths = (np.asarray(de[k]) for k in ("t", "estimates", "truth"))
                after = t >= options.settle
                row[loop]["max_estimate_error"] = float(np.abs(est - truths).max(axis=1)[after].max()) if after.any() else None
        except DivergenceError as e:
            row[loop] = {"diverged": str(e)}
        row[loop]["wall_seconds"] = time.perf_counter() - t0
    known = row["known"].get("rms_tracking_error")
    for loop in ESTIMATED_LOOPS[1:]:
        if known and "rms_tracking_error" in row[loop]:
            row[loop]["tracking_ratio"] = row[loop]["rms_tracking_error"] / known
    return row


def _estimated_table(rows: list[dict[str, Any]]) -> str:
    def cell(x: dict[str, Any]) -> str:
        if "rms_tracking_error" not in x:
            return "diverged"
        ratio = f" ({x['tracking_ratio']:.3f}×)" if "tracking_ratio" in x else ""
        err = f", D̂ ± {x['max_estimate_error'] * 1e3:.2f} ms" if x.get("max_estimate_error") is not None else ""
        return f"{x['rms_tracking_error']:.4g}{ratio}{err}"

    lines = [
        "| true delay (s) | seed | numerical, told the truth | numerical, estimated | P̂, estimated | P̂, told the first guess |",
        "| --- | --- | --- | --- | --- | --- |",
    ]
    for r in rows:
        lines.append(f"| {r['truth']:g} | {r['seed']} | " + " | ".join(cell(r[loop]) for loop in ESTIMATED_LOOPS) + " |")
    return "\n".join(lines)


def run_estimated(options: EstimatedDelayOptions) -> VaryingDelayResult:
    """Every loop of `ESTIMATED_LOOPS` on every truth and seed; writes the record to
    ``options.out``. The first guess is the card's delay."""
    say = print if options.progress else (lambda *a, **k: None)
    card = _delay_input_card(options.model)
    dt = Config().dt
    hi = round(card.delay_input["max_delay_steps"] * dt, 9)
    delay_range = options.delay_range or (round(max(dt, 2 * card.delay - hi), 9), hi)
    if not delay_range[0] - 0.5 * dt <= min(options.truths) <= max(options.truths) <= delay_range[1] + 0.5 * dt:
        raise config_error("truths", list(options.truths), f"true delays within the estimate's range {list(delay_range)} s")
    rows = []
    for truth in options.truths:
        for seed in options.seeds:
            rows.append(_estimated_row(options, card.delay, delay_range, truth, seed))
            say(json.dumps(rows[-1]), flush=True)

    def worst(loop: str, key: str) -> float | None:
        values = [r[loop].get(key) for r in rows]
        return None if any(v is None for v in values) else max(values)

    data = {
        "model": str(options.model),
        "first_guess": card.delay,
        "delay_range": list(delay_range),
        "truths": list(options.truths),
        "duration_s": options.duration,
        "noise_std": options.noise_std,
        "sampling": "Sampling.paper()",
        "skip_s": options.skip,
        "settle_s": options.settle,
        "rows": rows,
        "worst": {
            loop: {"tracking_ratio": worst(loop, "tracking_ratio"), "max_estimate_error": worst(loop, "max_estimate_error")}
            for loop in ESTIMATED_LOOPS[1:]
        },
        "diverged": {loop: sum("diverged" in r[loop] for r in rows) for loop in ESTIMATED_LOOPS},
        "model_metrics": card.to_dict().get("metrics"),
        "provenance": provenance(),
    }
    out = _write_record(options.out, data)
    say(f"worst tracking over the loop told the truth: {data['worst']}; diverged {data['diverged']}; wrote {out}")
    return VaryingDelayResult(data, _estimated_table(rows), [out])
