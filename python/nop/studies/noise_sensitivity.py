"""How much of the exact predictor's error is measurement noise, and how the noise is amplified.

    python scripts/noise_sensitivity.py                # the paper's run (20 s), 3 seeds, σ = 0.005
    python scripts/noise_sensitivity.py --quick        # 2 s, one seed (a few seconds)
    python scripts/noise_sensitivity.py --sigma 0.01 --seeds 5 --duration 10

The numerical predictor is exact for exact measurements (its noise-free error
is round-off), so in a closed loop with measurement noise σ on q and q̇ its
prediction error Ẑ(t) − X(t + D) is the noise carried over the delay D by the
open-loop dynamics. For a noise n ~ N(0, σ²I) and the predictor's Jacobian J
with respect to the measurement, E‖J n‖² = σ²‖J‖_F²: the RMS state prediction
error divided by σ measures ‖J‖_F (RMS over the run). The study runs the
same loop (same seed, schedule and reference) with no noise, noise on q only,
on q̇ only, on both, and on both at 2σ (the error should double: the map is
linear at this scale), all through `nop.simulate`, and reports per condition
the RMS position (the paper's panel d) and full-state prediction errors and
their ratio to σ.

The measurement schedule is `nop.simulate`'s default (the paper's gaps), or
uniform every `NoiseSensitivityOptions.uniform` seconds.
"""

from __future__ import annotations

import json
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from nop import _core
from nop.config import Config, atomic_write_text
from nop.errors import config_error
from nop.studies.report import StudyResult

PREDICTORS = ("numerical", "picard")
"""The classical predictors the study can measure."""


@dataclass(frozen=True)
class NoiseSensitivityOptions:
    """What `run` measures."""

    sigma: float = Config().noise_std_q
    """Measurement noise σ on q (rad) and q̇ (rad/s), as in the paper."""
    duration: float | None = None
    """Simulated seconds; None: `nop.Config`'s (the paper's 20 s)."""
    seeds: int = 3
    """Closed loops per condition (seeds 0, 1, ...)."""
    predictor: str = "numerical"
    """A classical predictor (`PREDICTORS`)."""
    uniform: float | None = None
    """Sample every this many seconds instead of the default schedule."""
    out: Path | None = None
    """The JSON record written, if any."""


@dataclass
class NoiseSensitivityResult(StudyResult):
    """``data`` is the JSON record: ``rows`` (per noise condition: σ_q and σ_q̇, RMS position and
    state prediction errors, RMS tracking error, state error / σ), ``linearity_2sigma_over_sigma``,
    the predictor, σ, seeds, configuration and schedule."""

    @property
    def rows(self) -> list[dict[str, Any]]:
        return list(self.data["rows"])


def conditions(sigma: float) -> list[tuple[str, tuple[float, float]]]:
    """(name, (σ_q, σ_q̇)) of every run."""
    return [
        ("no noise", (0.0, 0.0)),
        ("q only", (sigma, 0.0)),
        ("q̇ only", (0.0, sigma)),
        ("q and q̇", (sigma, sigma)),
        ("q and q̇, 2σ", (2 * sigma, 2 * sigma)),
    ]


def _check(options: NoiseSensitivityOptions) -> None:
    if not options.sigma > 0:
        raise config_error("sigma", options.sigma, "> 0")
    if options.seeds < 1:
        raise config_error("seeds", options.seeds, "≥ 1")
    if options.predictor not in PREDICTORS:
        raise config_error("predictor", options.predictor, f"one of {', '.join(PREDICTORS)}")


def measure(options: NoiseSensitivityOptions) -> dict[str, Any]:
    """Every condition's loops; the record `run` writes."""
    from nop.simulation import simulate

    _check(options)
    config = Config() if options.duration is None else Config(duration=options.duration)
    sampling = None if options.uniform is None else _core.Sampling.uniform(options.uniform)
    rows: list[dict[str, Any]] = []
    schedule = None
    for name, noise in conditions(options.sigma):
        runs = [
            simulate(config=config, predictor=options.predictor, sampling=sampling, noise_std=noise, seed=seed)
            for seed in range(options.seeds)
        ]
        schedule = runs[0].sampling.to_dict()
        # RMS over all runs: the mean of the squared errors, pooled.
        pos = float(np.sqrt(np.mean(np.concatenate([r.position_prediction_error for r in runs]) ** 2)))
        state = float(np.sqrt(np.mean(np.concatenate([r.state_prediction_error for r in runs]) ** 2)))
        track = float(np.sqrt(np.mean([r.metrics()["rms_tracking_error"] ** 2 for r in runs])))
        scale = max(noise)
        rows.append(
            {
                "condition": name,
                "noise_std": list(noise),
                "rms_position_prediction_error": pos,
                "rms_state_prediction_error": state,
                "rms_tracking_error": track,
                "state_error_per_sigma": state / scale if scale else None,
            }
        )
    by = {r["condition"]: r for r in rows}
    linearity = by["q and q̇, 2σ"]["rms_state_prediction_error"] / by["q and q̇"]["rms_state_prediction_error"]
    return {
        "predictor": options.predictor,
        "sigma": options.sigma,
        "seeds": options.seeds,
        "config": config.to_dict(),
        "sampling": schedule,
        "rows": rows,
        "linearity_2sigma_over_sigma": linearity,
    }


def format_table(result: dict[str, Any]) -> str:
    """The record as a Markdown table, with the run's setting above it and the linearity below."""
    lines = [
        f"{result['predictor']} predictor, D = {result['config']['delay']:g} s, "
        f"{result['config']['duration']:g} s × {result['seeds']} seed(s), "
        f"sampling {json.dumps(result['sampling'])}",
        "",
        "| noise | σ_q, σ_q̇ | RMS position prediction error | RMS state prediction error "
        "| state error / σ (≈ ‖J‖_F) | RMS tracking error |",
        "| --- | --- | --- | --- | --- | --- |",
    ]
    for r in result["rows"]:
        per = "" if r["state_error_per_sigma"] is None else f"{r['state_error_per_sigma']:.1f}"
        lines.append(
            f"| {r['condition']} | {r['noise_std'][0]:g}, {r['noise_std'][1]:g} | {r['rms_position_prediction_error']:.3g} | "
            f"{r['rms_state_prediction_error']:.3g} | {per} | {r['rms_tracking_error']:.4g} |"
        )
    lines.append("")
    lines.append(
        f"doubling σ multiplies the state prediction error by {result['linearity_2sigma_over_sigma']:.3f} (2 for a linear response)"
    )
    return "\n".join(lines)


def run(options: NoiseSensitivityOptions) -> NoiseSensitivityResult:
    """Every condition and seed; writes the record to ``options.out`` when it names a file."""
    data = measure(options)
    files = []
    if options.out is not None:
        atomic_write_text(options.out, json.dumps(data, indent=2) + "\n")
        files.append(Path(options.out))
    return NoiseSensitivityResult(data, format_table(data), files)
