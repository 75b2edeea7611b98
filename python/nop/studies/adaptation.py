"""The online-adaptation table of docs/guide/adaptation.md: the paper's loop (20 s, RMS
tracking error after 1 s) on each plant of `nop mismatch` (`nop.studies.mismatch.FULL`), for
every seed, with the nominal model, adapting what the mismatch is (`mismatch.ADAPT`), adapting
everything (`mismatch.ADAPT_ALL`) and the true model.

    python scripts/adaptation_study.py [out.json]

Writes the rows and a summary with the provenance (commit, machine) as JSON."""

from __future__ import annotations

import json
import time
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from nop import _core
from nop.config import Config, atomic_write_text
from nop.errors import DivergenceError
from nop.machine import provenance
from nop.studies.mismatch import ADAPT, ADAPT_ALL, FULL, make_plant
from nop.studies.report import StudyResult

RUNS = ("nominal", "known", "adaptive", "adaptive_all")
"""The loops on each plant: the nominal model, the true one, adapting the mismatch's parameters, adapting all."""


@dataclass(frozen=True)
class AdaptationOptions:
    """What `run` measures."""

    out: Path = Path("out/adaptation_study.json")
    """The JSON record written."""
    seeds: tuple[int, ...] = (0, 1, 2)
    """One closed loop per plant, run and seed."""
    progress: bool = True
    """Print each row as JSON, and the summary."""


@dataclass
class AdaptationResult(StudyResult):
    """``data`` is the JSON record: ``rows`` (per plant and seed, each run's RMS tracking error
    or its divergence time, and an adaptive run's estimates at 5 s), ``adapt``, the loop's
    configuration and provenance."""

    @property
    def rows(self) -> list[dict[str, Any]]:
        return list(self.data["rows"])


def _row(nominal: Any, plant: Any, config: Config, kind: str, size: float, seed: int) -> dict[str, Any]:
    """The four loops on one plant and seed."""
    from nop.simulation import simulate

    row: dict[str, Any] = {"kind": kind, "size": size, "seed": seed}
    runs = {
        "nominal": dict(model_robot=nominal),
        "known": dict(model_robot=plant),
        "adaptive": dict(model_robot=nominal, adapt=ADAPT[kind] or True),
        "adaptive_all": dict(model_robot=nominal, adapt=ADAPT_ALL),
    }
    for name, kw in runs.items():
        try:
            r = simulate(robot=plant, seed=seed, config=config, **kw)
        except DivergenceError as e:
            row[name] = {"diverged_at": e.time}
            continue
        row[name] = {"rms_tracking_error": r.metrics(skip=1.0)["rms_tracking_error"]}
        if r.adaptation is not None:
            tr = r.adaptation
            at = int(np.searchsorted(tr["t"], 5.0))
            row[name]["estimate_at_5s"] = dict(zip(tr["names"], tr["estimates"][at].tolist()))
    return row


def _table(rows: list[dict[str, Any]]) -> str:
    """The worst RMS tracking error over the seeds, per plant and run (rad)."""
    lines = [f"| mismatch | size | {' | '.join(RUNS)} |", "| --- | --- |" + " --- |" * len(RUNS)]
    plants = dict.fromkeys((r["kind"], r["size"]) for r in rows)
    for kind, size in plants:
        mine = [r for r in rows if (r["kind"], r["size"]) == (kind, size)]
        cells = []
        for run in RUNS:
            if any("diverged_at" in r[run] for r in mine):
                cells.append("diverged")
            else:
                cells.append(f"{max(r[run]['rms_tracking_error'] for r in mine):.4g}")
        lines.append(f"| {kind} | {size:g} | {' | '.join(cells)} |")
    return "\n".join(lines)


def run(options: AdaptationOptions) -> AdaptationResult:
    """Every plant, run and seed; writes the record to ``options.out``."""
    say = print if options.progress else (lambda *a, **k: None)
    nominal = _core.Robot.xarm6()
    rows = []
    started = time.perf_counter()
    for kind, sizes in FULL.items():
        for size in sizes:
            plant = make_plant(nominal, kind, size)
            config = Config(plant_substeps=plant.stable_substeps(Config().dt))
            for seed in options.seeds:
                rows.append(_row(nominal, plant, config, kind, size, seed))
                say(json.dumps(rows[-1]), flush=True)
    data = {
        "rows": rows,
        "adapt": {"per_kind": ADAPT, "all": ADAPT_ALL},
        "closed_loop": {**Config().to_dict(), "sampling": _core.Sampling.paper().to_dict()},
        "provenance": provenance(),
        "wall_s": time.perf_counter() - started,
    }
    out = Path(options.out)
    out.parent.mkdir(parents=True, exist_ok=True)
    atomic_write_text(out, json.dumps(data, indent=2))
    say(f"wrote {out} in {data['wall_s']:.0f} s")
    return AdaptationResult(data, _table(rows), [out])
