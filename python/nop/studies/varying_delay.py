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


def run(options: VaryingDelayOptions) -> VaryingDelayResult:
    """Both predictors on every seed; writes the record to ``options.out``."""
    say = print if options.progress else (lambda *a, **k: None)
    card = _core.ModelCard.load(options.model)
    if card.delay_input is None:
        raise config_error("model", str(options.model), "a delay-input P̂ (a card with delay_input)")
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
    out = Path(options.out)
    out.parent.mkdir(parents=True, exist_ok=True)
    atomic_write_bytes(out, (json.dumps(data, indent=2) + "\n").encode())
    say(f"tracking RMS ratio P̂ / numerical: {', '.join(f'{x:.3f}' for x in ratios)}; diverged {data['diverged']}; wrote {out}")
    return VaryingDelayResult(data, _table(rows), [out])
