"""An unknown delay on the MuJoCo plant (issue 39 item 4): the UR5 (example-robot-data) in MuJoCo,
its input delayed by MuJoCo's own actuator delay, the compensator told 0.2 s and a range.

    python scripts/mujoco_delays.py [--out mujoco_delays.json] [--quick] [--jobs 2]

For each true delay × seed: the estimating loop (told 0.2 s, ``delay_range=(0.05, 0.5)``) and the
loop told the true delay (no estimation), both on the same MuJoCo delay; the paper's sampling
and noise (0.005), 20 s, RK4 at 1 ms. Per input: truths in 0.15–0.25 s, ``per_input=True``,
against the loop told them (``estimate: False`` with the truths as first guesses). Prints the
table (divergence, max |estimate − truth| after 3 s, RMS tracking over 5–20 s and its ratio to
the told loop's) and writes the figures with the versions and git commit (atomically)."""

from __future__ import annotations

import argparse
import importlib.metadata
import json
import sys
import time
from concurrent.futures import ProcessPoolExecutor
from pathlib import Path
from typing import Any

import numpy as np

import nop
from nop.adapters.mujoco_plant import MujocoPlant, simulate_mujoco
from nop.config import atomic_write_text
from nop.machine import provenance

RANGE = (0.05, 0.5)
TOLD = 0.2
PER_INPUT = ([0.15, 0.25, 0.2, 0.18, 0.22, 0.16], [0.25, 0.15, 0.22, 0.2, 0.17, 0.24])


def _ur5() -> Path:
    try:
        dist = importlib.metadata.distribution("example-robot-data")
    except importlib.metadata.PackageNotFoundError:
        sys.exit("example-robot-data is not installed (pip install example-robot-data; the test extra has it)")
    found = [Path(str(dist.locate_file(f))) for f in dist.files or [] if str(f).endswith("ur_description/urdf/ur5_robot.urdf")]
    if not found:
        sys.exit("example-robot-data has no ur_description/urdf/ur5_robot.urdf")
    return found[0]


def _run(case: dict[str, Any]) -> dict[str, Any]:
    plant = MujocoPlant(_ur5())
    config = nop.Config(duration=case["duration"], noise_std_q=0.005, noise_std_v=0.005)
    truth = case["truth"]
    kwargs: dict[str, Any] = {"sampling": nop.Sampling.paper(), "seed": case["seed"], "plant_delay": truth}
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
    except nop.DivergenceError as e:
        out.update(diverged=True, diverged_at=e.time, rms=None, max_error_after_3s=None)
        return out
    out.update(diverged=False, rms=r.metrics(skip=5.0)["rms_tracking_error"], wall_s=time.perf_counter() - started)
    trace = r.delay_estimate
    if case["mode"] == "estimated" and trace is not None:
        after = trace["t"] >= 3.0
        out["max_error_after_3s"] = float(np.abs(trace["estimates"][after] - trace["truth"][after]).max())
        out["final_estimate"] = trace["estimates"][-1].tolist()
    return out


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--out", type=Path, default=Path("mujoco_delays.json"))
    parser.add_argument("--quick", action="store_true", help="two delays, one seed, 6 s")
    parser.add_argument("--jobs", type=int, default=2)
    args = parser.parse_args()
    duration = 6.0 if args.quick else 20.0
    delays = [0.15, 0.25] if args.quick else [0.1, 0.15, 0.2, 0.25, 0.3, 0.35, 0.4]
    seeds = [0] if args.quick else [0, 1, 2]
    cases = [
        {"truth": d, "seed": s, "mode": m, "per_input": False, "duration": duration}
        for d in delays
        for s in seeds
        for m in ("estimated", "told")
    ]
    cases += [
        {"truth": truth, "seed": s, "mode": m, "per_input": True, "duration": duration}
        for s, truth in enumerate(PER_INPUT[: 1 if args.quick else 2])
        for m in ("estimated", "told")
    ]
    started = time.perf_counter()
    with ProcessPoolExecutor(max_workers=args.jobs) as pool:
        results = list(pool.map(_run, cases))
    wall = time.perf_counter() - started
    told = {(json.dumps(r["truth"]), r["seed"]): r for r in results if r["mode"] == "told"}
    rows = []
    print("| true delay (s) | seed | diverged | max \\|estimate − truth\\| after 3 s | RMS tracking 5–20 s | told the truth | ratio |")
    print("| --- | --- | --- | --- | --- | --- | --- |")
    fmt = lambda v: "diverged" if v is None else f"{v:.4f}"  # noqa: E731
    for r in results:
        if r["mode"] != "estimated":
            continue
        ref = told[(json.dumps(r["truth"]), r["seed"])]
        ratio = None if r["rms"] is None or ref["rms"] is None else r["rms"] / ref["rms"]
        rows.append({"estimated": r, "told": ref, "ratio": ratio})
        truth = "per input " + ", ".join(f"{v:g}" for v in r["truth"]) if r["per_input"] else f"{r['truth']:g}"
        err = "–" if r["max_error_after_3s"] is None else f"{1e3 * r['max_error_after_3s']:.2f} ms"
        div = "yes" if r["diverged"] else ("told loop diverged" if ref["diverged"] else "no")
        ratio_text = "–" if ratio is None else f"{ratio:.3f}"
        print(f"| {truth} | {r['seed']} | {div} | {err} | {fmt(r['rms'])} | {fmt(ref['rms'])} | {ratio_text} |")
    record = {
        "study": "an unknown delay on the MuJoCo plant (issue 39 item 4)",
        "plant": "UR5 (example-robot-data) in MuJoCo, RK4 at 1 ms, the delay MuJoCo's actuator delay",
        "told": TOLD,
        "delay_range": list(RANGE),
        "duration": duration,
        "noise": 0.005,
        "sampling": nop.Sampling.paper().to_dict(),
        "rows": rows,
        "wall_seconds": wall,
        "provenance": provenance(),
        "versions": {"mujoco": importlib.metadata.version("mujoco"), "nop": nop.__version__},
    }
    atomic_write_text(args.out, json.dumps(record, indent=1, default=float))
    print(f"{len(cases)} runs in {wall:.1f} s; written {args.out}")


if __name__ == "__main__":
    main()
