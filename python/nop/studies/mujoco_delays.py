"""An unknown delay on the MuJoCo plant (issue 39 item 4): the UR5 (example-robot-data) in MuJoCo,
its input delayed by MuJoCo's own actuator delay, the compensator told 0.2 s and a range.

    python scripts/mujoco_delays.py [--out mujoco_delays.json] [--quick] [--jobs 2]

For each true delay × seed: the estimating loop (told 0.2 s, ``delay_range=(0.05, 0.5)``) and the
loop told the true delay (no estimation), both on the same MuJoCo delay; the paper's sampling
and noise (0.005), 20 s, RK4 at 1 ms. Per input: truths in 0.15–0.25 s, ``per_input=True``,
against the loop told them (``estimate: False`` with the truths as first guesses). The table:
divergence, max |estimate − truth| after 3 s, RMS tracking over 5–20 s and its ratio to the told
loop's; the record (JSON, written atomically) has the figures with the versions and git commit.
Needs mujoco and example-robot-data (the test extra)."""

from __future__ import annotations

import importlib.metadata
import json
import time
from concurrent.futures import ProcessPoolExecutor
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from nop import _core
from nop.config import Config, atomic_write_text
from nop.errors import DivergenceError, config_error
from nop.machine import provenance
from nop.studies.example_robots import UR5, example_robot
from nop.studies.report import StudyResult

RANGE = (0.05, 0.5)
"""The range the estimating compensator is given, s."""
TOLD = 0.2
"""The delay the estimating compensator is told (its first guess), s."""
PER_INPUT = ([0.15, 0.25, 0.2, 0.18, 0.22, 0.16], [0.25, 0.15, 0.22, 0.2, 0.17, 0.24])
"""The per-input truths, one UR5 input each, s; the i-th runs with seed i."""
NOISE = 0.005
"""Measurement noise σ on q and q̇ (the paper's)."""


@dataclass(frozen=True)
class MujocoDelaysOptions:
    """What `run` measures."""

    out: Path = Path("mujoco_delays.json")
    """The JSON record written."""
    delays: tuple[float, ...] = (0.1, 0.15, 0.2, 0.25, 0.3, 0.35, 0.4)
    """The true (MuJoCo) delays of the one-delay runs, s."""
    seeds: tuple[int, ...] = (0, 1, 2)
    """One estimating and one told loop per delay and seed."""
    per_input: int = 2
    """How many of `PER_INPUT`'s truths to run (0 to 2)."""
    duration: float = 20.0
    """Simulated seconds of each loop."""
    jobs: int = 2
    """Loops at a time (processes)."""
    progress: bool = True
    """Print the table and the summary."""


QUICK = {"delays": (0.15, 0.25), "seeds": (0,), "per_input": 1, "duration": 6.0}
"""The options of ``--quick``: two delays, one seed, one per-input truth, 6 s."""


@dataclass
class MujocoDelaysResult(StudyResult):
    """``data`` is the JSON record: ``rows`` (per estimating loop: its figures, the told loop's and
    the RMS tracking ratio), the told delay, range, duration, noise, sampling, wall time,
    provenance and versions."""

    @property
    def rows(self) -> list[dict[str, Any]]:
        return list(self.data["rows"])


def _run(case: dict[str, Any]) -> dict[str, Any]:
    """One loop (a process of the pool): the estimating one or the one told the truth."""
    from nop.adapters.mujoco_plant import MujocoPlant, simulate_mujoco

    plant = MujocoPlant(example_robot(UR5))
    config = Config(duration=case["duration"], noise_std_q=NOISE, noise_std_v=NOISE)
    truth = case["truth"]
    kwargs: dict[str, Any] = {"sampling": _core.Sampling.paper(), "seed": case["seed"], "plant_delay": truth}
    if case["mode"] == "estimated":
        kwargs.update(delay_range=RANGE, per_input=case["per_input"])
        config = config.replace(delay=TOLD)
    elif case["per_input"]:  # told the true per-input delays
        kwargs.update(delay_range=RANGE, per_input=True, delay_options={"estimate": False, "first_guess": truth})
        config = config.replace(delay=max(truth))
    else:
        config = config.replace(delay=truth)
    started = time.perf_counter()
    out = dict(case)
    try:
        r = simulate_mujoco(plant, config=config, **kwargs)
    except DivergenceError as e:
        out.update(diverged=True, diverged_at=e.time, rms=None, max_error_after_3s=None)
        return out
    out.update(diverged=False, rms=r.metrics(skip=5.0)["rms_tracking_error"], wall_s=time.perf_counter() - started)
    trace = r.delay_estimate
    if case["mode"] == "estimated" and trace is not None:
        after = trace["t"] >= 3.0  # none in a loop shorter than 3 s: no figure
        out["max_error_after_3s"] = float(np.abs(trace["estimates"][after] - trace["truth"][after]).max()) if after.any() else None
        out["final_estimate"] = trace["estimates"][-1].tolist()
    return out


def cases(options: MujocoDelaysOptions) -> list[dict[str, Any]]:
    """Every loop `run` runs: each delay × seed, then the per-input truths, estimated and told."""
    if not 0 <= options.per_input <= len(PER_INPUT):
        raise config_error("per_input", options.per_input, f"0 to {len(PER_INPUT)}")
    modes = ("estimated", "told")
    one = [
        {"truth": d, "seed": s, "mode": m, "per_input": False, "duration": options.duration}
        for d in options.delays
        for s in options.seeds
        for m in modes
    ]
    per_input = [
        {"truth": truth, "seed": s, "mode": m, "per_input": True, "duration": options.duration}
        for s, truth in enumerate(PER_INPUT[: options.per_input])
        for m in modes
    ]
    return one + per_input


def _rows(results: list[dict[str, Any]]) -> tuple[list[dict[str, Any]], str]:
    """Each estimating loop beside the loop told its truth, and the Markdown table of them."""
    told = {(json.dumps(r["truth"]), r["seed"]): r for r in results if r["mode"] == "told"}
    rows = []
    lines = [
        "| true delay (s) | seed | diverged | max \\|estimate − truth\\| after 3 s | RMS tracking 5–20 s | told the truth | ratio |",
        "| --- | --- | --- | --- | --- | --- | --- |",
    ]
    fmt = lambda v: "diverged" if v is None else f"{v:.4f}"  # noqa: E731
    for r in results:
        if r["mode"] != "estimated":
            continue
        ref = told[(json.dumps(r["truth"]), r["seed"])]
        ratio = None if r["rms"] is None or ref["rms"] is None else r["rms"] / ref["rms"]
        rows.append({"estimated": r, "told": ref, "ratio": ratio})
        truth = "per input " + ", ".join(f"{v:g}" for v in r["truth"]) if r["per_input"] else f"{r['truth']:g}"
        err = "–" if r.get("max_error_after_3s") is None else f"{1e3 * r['max_error_after_3s']:.2f} ms"
        div = "yes" if r["diverged"] else ("told loop diverged" if ref["diverged"] else "no")
        ratio_text = "–" if ratio is None else f"{ratio:.3f}"
        lines.append(f"| {truth} | {r['seed']} | {div} | {err} | {fmt(r['rms'])} | {fmt(ref['rms'])} | {ratio_text} |")
    return rows, "\n".join(lines)


def run(options: MujocoDelaysOptions) -> MujocoDelaysResult:
    """Every loop, `options.jobs` at a time; writes the record to ``options.out``."""
    from nop import __version__

    say = print if options.progress else (lambda *a, **k: None)
    todo = cases(options)
    example_robot(UR5)  # refused here, once, rather than in every process
    started = time.perf_counter()
    with ProcessPoolExecutor(max_workers=options.jobs) as pool:
        results = list(pool.map(_run, todo))
    wall = time.perf_counter() - started
    rows, table = _rows(results)
    say(table)
    record = {
        "study": "an unknown delay on the MuJoCo plant (issue 39 item 4)",
        "plant": "UR5 (example-robot-data) in MuJoCo, RK4 at 1 ms, the delay MuJoCo's actuator delay",
        "told": TOLD,
        "delay_range": list(RANGE),
        "duration": options.duration,
        "noise": NOISE,
        "sampling": _core.Sampling.paper().to_dict(),
        "rows": rows,
        "wall_seconds": wall,
        "provenance": provenance(),
        "versions": {"mujoco": importlib.metadata.version("mujoco"), "nop": __version__},
    }
    out = Path(options.out)
    atomic_write_text(out, json.dumps(record, indent=1, default=float))
    say(f"{len(todo)} runs in {wall:.1f} s; written {out}")
    return MujocoDelaysResult(record, table, [out])
