"""`nop bench`: per-call latency of the dynamics, the numerical and neural
predictors and the closed loop on one core, printed as one table with ratios;
and a scaling study of predictor cost against the delay D.

The dynamics and predictor rows are timed in Rust (`nop._core.time_dynamics`,
`time_predictor`); the closed-loop rows are the Python wall time of a
`nop.simulate` call (the Rust loop plus the binding around it: there is no
Rust timer of a whole loop). Each row says which in its ``timer`` field.

The dynamics rows' reference, Pinocchio C++, is measured in the same run on the
same URDF and core: `nop.studies.pinocchio_ref` compiles a small C++ program
against the `pin` wheel's headers (-O3 -march=native, cached), which times
Pinocchio's own rnea, aba and crba at the state and in the way nop's rows are
timed (samples of means over 2000 calls); the two are timed in alternating
rounds, pinned to one core. Pinocchio's CRBA fills only the upper triangle of M
and nop's all of it, so Pinocchio's row includes the copy to the lower triangle;
its ABA and CRBA are timed in both of Pinocchio's conventions (LOCAL, WORLD) and
the faster is the reference. Where that cannot be done (no `pin` headers, no C++
compiler, a failed build, a URDF Pinocchio loads differently) the row says
"not measured" and why, and has no ratio. The other references (the public
code, its PyTorch FNOs) are figures recorded on another machine: their rows say
so and their ratios are cross-machine."""

from __future__ import annotations

import os
import time
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from nop import _core
from nop.config import Config, atomic_write_text
from nop.errors import DivergenceError
from nop.machine import provenance
from nop.operators.export import bundled_model, models_that_fit
from nop.simulation import Sampling, describe_robot, simulate
from nop.studies import pinocchio_ref
from nop.studies.report import StudyResult

RUST = "Rust"
PYTHON_WALL = "Python wall time"
TIMERS = {
    RUST: "timed in Rust (nop._core.time_dynamics / time_predictor)",
    PYTHON_WALL: "Python wall time of one nop.simulate call (perf_counter around it)",
}

# Rows are keyed by (kind, subject); their labels are for display only.
DYNAMICS = ("rnea", "aba", "crba")
PREDICTORS = ("numerical", "picard", "case2", "case1")
LOOPS = (("numerical", "bounded"), ("picard", "bounded"), ("case2", "bounded"), ("case1", "uniform"))

# Reference figures recorded once on another machine (not re-measured by `nop bench`): the
# public code and its PyTorch FNOs, for D = 0.2 s. Their ratios are cross-machine.
PUBLIC_CODE_SOURCE = "design brief SPEC.md §4 (2 vCPU Xeon, AVX-512, an earlier session)"
FNO_SOURCE = "design brief SPEC.md §4 and issue #6 (2 vCPU Xeon, an earlier session)"
REFERENCE = {
    ("predictor", "numerical"): ("public code, tol 1e-6", 33e-3, PUBLIC_CODE_SOURCE),
    ("predictor", "picard"): ("public code, tol 1e-6", 33e-3, PUBLIC_CODE_SOURCE),
    ("predictor", "case2"): ("public PyTorch FNO, batch 1", 2.9e-3, FNO_SOURCE),
    ("predictor", "case1"): ("public PyTorch FNO, batch 1", 5.7e-3, FNO_SOURCE),
    ("closed_loop", "numerical"): ("public code", 19.4, PUBLIC_CODE_SOURCE),
    ("closed_loop", "picard"): ("public code", 19.4, PUBLIC_CODE_SOURCE),
    ("closed_loop", "case2"): ("public code", 19.4, PUBLIC_CODE_SOURCE),
    ("closed_loop", "case1"): ("public code", 19.4, PUBLIC_CODE_SOURCE),
}
DYNAMICS_INNER = 2000  # calls per timing sample, nop's and Pinocchio's alike
# nop's and Pinocchio's dynamics samples alternate in rounds of this many samples of each
# function: short rounds, so that the machine's load (shared, changing within seconds) falls
# on both alike.
SAMPLES_PER_ROUND = 2
TARGET = {
    ("dynamics", "rnea"): 0.6e-6,
    ("dynamics", "aba"): 1.0e-6,
    ("dynamics", "crba"): 0.5e-6,
    ("predictor", "numerical"): 0.5e-3,
    ("predictor", "picard"): 2e-3,
    ("predictor", "case2"): 0.3e-3,
    ("predictor", "case1"): 0.6e-3,
    ("closed_loop", "numerical"): 0.3,
}
SCALING_DELAYS = (0.05, 0.1, 0.2, 0.5, 1.0)
SCALING_LABELS = {"numerical": "numerical", "picard": "picard (tol 1e-6)", "case2": "case2 P̂", "case1": "case1 M̂"}


def _fmt(seconds: float) -> str:
    if seconds < 1e-3:
        return f"{seconds * 1e6:.3g} µs"
    if seconds < 1:
        return f"{seconds * 1e3:.3g} ms"
    return f"{seconds:.3g} s"


def label(kind: str, subject: str, cfg: Config, sampling: str | None = None) -> str:
    """The display name of a row."""
    if kind == "dynamics":
        return subject
    if kind == "predictor":
        what = {
            "picard": f"picard (D={cfg.delay:g} s, tol 1e-6)",
            "case2": f"case2 P̂ (D={cfg.delay:g} s)",
            "case1": f"case1 M̂ (D={cfg.delay:g} s)",
        }.get(subject, f"{subject} (D={cfg.delay:g} s)")
        return f"predictor {what}"
    return f"closed loop {cfg.duration:g} s ({subject}, {sampling})"


def _pinocchio_urdf(robot: Any) -> tuple[str | None, str | None]:
    """The URDF Pinocchio should load to time the same model as `robot`, or why there is none."""
    if robot.source == "bundled:xarm6":
        return str(pinocchio_ref.bundled_urdf()), None
    if robot.locked_joints:
        return None, "the robot has locked joints, which Pinocchio's URDF model would move"
    if robot.mimic_joints:
        return None, "the robot has mimic joints, which Pinocchio's default URDF model moves independently"
    if not Path(robot.source).is_file():
        return None, f"the robot's description is not a file ({robot.source})"
    return robot.source, None


class _OneCore:
    """Pins this process (and the programs it starts) to one core it may use, the last, for the block."""

    def __enter__(self) -> int | None:
        self.allowed = os.sched_getaffinity(0) if hasattr(os, "sched_getaffinity") else None
        if self.allowed is None:
            return None
        core = max(self.allowed)
        os.sched_setaffinity(0, {core})
        return core

    def __exit__(self, *exc: object) -> None:
        if self.allowed is not None:
            os.sched_setaffinity(0, self.allowed)


def time_dynamics_with_pinocchio(
    robot: Any, samples: int, rounds: int, pinocchio: bool = True
) -> tuple[dict[str, np.ndarray], dict[str, Any]]:
    """nop's rnea, aba and crba per-call seconds (`samples` each) and Pinocchio C++'s on the same
    URDF, timed in `rounds` alternating rounds on one core (`pinocchio` False: nop's alone). Returns nop's seconds by function and
    the reference: ``measured``, ``why`` (when not), the build, and per function the chosen
    variant and its seconds (the fastest of Pinocchio's conventions, by median)."""
    reference: dict[str, Any] = {"name": "Pinocchio C++", "measured": False, "why": None, "build": None, "functions": {}}
    urdf, why = _pinocchio_urdf(robot) if pinocchio else (None, "--no-pinocchio")
    build = None
    if urdf is not None:
        try:
            build = pinocchio_ref.build()
            reference["build"] = build.describe()
        except pinocchio_ref.Unavailable as e:
            why = str(e)
    reference["urdf"] = urdf
    per_round = [samples // rounds + (1 if r < samples % rounds else 0) for r in range(rounds)]
    ours: dict[str, list[np.ndarray]] = {name: [] for name in DYNAMICS}
    theirs: dict[str, list[float]] = {v: [] for names in pinocchio_ref.VARIANTS.values() for v in names}
    upper: dict[str, list[float]] = {"crba_upper_local": [], "crba_upper_world": []}
    with _OneCore() as core:
        reference["core"] = core
        for n in per_round:
            for name in DYNAMICS:
                ours[name].append(_core.time_dynamics(robot, name, n, DYNAMICS_INNER))
            if build is None or why is not None:
                continue
            try:
                out = pinocchio_ref.run(build.binary, urdf or "", n, DYNAMICS_INNER)
            except pinocchio_ref.Unavailable as e:
                why = str(e)
                continue
            if out["joints"] != list(robot.joint_names) or out["nv"] != robot.nv:
                why = f"Pinocchio's joints {out['joints']} are not nop's {list(robot.joint_names)}: not the same state"
                continue
            for variant in theirs:
                theirs[variant] += out["seconds"][variant]
            for variant in upper:
                upper[variant] += out["seconds"].get(variant, [])
    seconds = {name: np.concatenate(parts) for name, parts in ours.items()}
    if why is not None:
        reference["why"] = why
        return seconds, reference
    reference["measured"] = True
    for name, variants in pinocchio_ref.VARIANTS.items():
        best = min(variants, key=lambda v: float(np.median(theirs[v])))
        reference["functions"][name] = {
            "variant": best,
            "seconds": np.asarray(theirs[best]),
            "median_s_by_variant": {v: float(np.median(theirs[v])) for v in variants},
        }
    reference["crba_upper_triangle_only_median_s"] = {v: float(np.median(x)) for v, x in upper.items() if x}
    return seconds, reference


def measure(
    cfg: Config, quick: bool, robot: Any = None, models: dict[int, Path] | None = None, pinocchio: bool = True
) -> list[dict[str, Any]]:
    """Seconds per call of every benchmark on `robot` (default the bundled xArm6): rows with
    kind, subject, name (label), timer, seconds; the dynamics rows also carry ``pinocchio``,
    the live reference (`time_dynamics_with_pinocchio`). The neural rows are those of `models`
    (case → model file; default the bundled models)."""
    robot = robot or _core.Robot.xarm6()
    if models is None:
        models = {case: bundled_model(case) for case in (1, 2)}
    rows: list[dict[str, Any]] = []

    def add(kind: str, subject: str, timer: str, seconds, sampling: str | None = None) -> None:
        rows.append(
            {
                "kind": kind,
                "subject": subject,
                "name": label(kind, subject, cfg, sampling),
                "timer": timer,
                "seconds": np.asarray(seconds, dtype=float),
            }
        )

    samples = 30 if quick else 200
    dynamics, reference = time_dynamics_with_pinocchio(robot, samples, rounds=samples // SAMPLES_PER_ROUND, pinocchio=pinocchio)
    for name in DYNAMICS:
        add("dynamics", name, RUST, dynamics[name])
        rows[-1]["pinocchio"] = reference
    add("predictor", "numerical", RUST, _core.time_predictor(robot, cfg, "numerical", samples))
    add("predictor", "picard", RUST, _core.time_predictor(robot, cfg, "picard", max(10, samples // 4)))
    neural_samples = 100 if quick else 1000
    for case in (2, 1):
        if case in models:
            add("predictor", f"case{case}", RUST, _core.time_predictor(robot, cfg, f"case{case}", neural_samples, models[case], threads=1))
    for predictor, kind in LOOPS:
        loop_case = {"case1": 1, "case2": 2}.get(predictor)
        if loop_case is not None and loop_case not in models:
            continue
        model = models.get(loop_case) if loop_case is not None else None
        loops = []
        for seed in range(2 if quick else (7 if predictor == "numerical" else 3)):
            sampling = Sampling.uniform(0.05) if kind == "uniform" else Sampling.paper()
            start = time.perf_counter()
            simulate(robot=robot, config=cfg, predictor=predictor, sampling=sampling, seed=seed, model=model)
            loops.append(time.perf_counter() - start)
        add("closed_loop", predictor, PYTHON_WALL, loops, sampling=kind)
    return rows


def _reference(r: dict[str, Any], references: bool) -> dict[str, Any]:
    """A row's reference: label, seconds (median, p99), whether measured in this run, where from."""
    key = (r["kind"], r["subject"])
    none = {
        "reference": "none for this robot",
        "reference_s": None,
        "reference_p99_s": None,
        "reference_measured": False,
        "reference_source": None,
    }
    if "pinocchio" in r:
        pin = r["pinocchio"]
        if not pin["measured"]:
            return {**none, "reference": f"Pinocchio C++: not measured ({pin['why']})", "reference_source": "not measured in this run"}
        f = pin["functions"][r["subject"]]
        build = pin["build"]
        convention = {
            "aba_local": ", LOCAL",
            "aba_world": ", WORLD",
            "crba_local": ", LOCAL, M symmetrised",
            "crba_world": ", WORLD, M symmetrised",
        }
        return {
            "reference": f"Pinocchio C++ {build['pin_version']}{convention.get(f['variant'], '')}, measured in this run",
            "reference_s": float(np.median(f["seconds"])),
            "reference_p99_s": float(np.percentile(f["seconds"], 99)),
            "reference_measured": True,
            "reference_source": "measured in this run, same core, alternating rounds "
            f"({build['compiler']}, {' '.join(build['flags'][:4])})",
            "reference_variant": f["variant"],
        }
    if not references or key not in REFERENCE:
        return none
    name, seconds, source = REFERENCE[key]
    return {
        "reference": f"{name} (recorded, not this machine: {source})",
        "reference_s": seconds,
        "reference_p99_s": None,
        "reference_measured": False,
        "reference_source": f"recorded, not this machine: {source}",
    }


def summarise(rows: list[dict[str, Any]], references: bool = True) -> list[dict[str, Any]]:
    """Medians, p99, targets, references and the speedups of the predictors over
    our numerical and Picard ones, found by their keys. The dynamics rows' reference is
    Pinocchio C++ measured in this run (on any robot it loads the same); the targets and
    the recorded reference figures are the xArm6's: `references=False` (another robot)
    leaves them out. A ratio to a recorded figure is flagged ``speedup_cross_machine``."""
    medians = {(r["kind"], r["subject"]): float(np.median(r["seconds"])) for r in rows}
    numerical, picard = medians[("predictor", "numerical")], medians[("predictor", "picard")]
    table = []
    for r in rows:
        key = (r["kind"], r["subject"])
        ref = _reference(r, references)
        median, target = medians[key], TARGET.get(key) if references else None
        predictor = r["kind"] == "predictor"
        table.append(
            {
                "name": r["name"],
                "kind": r["kind"],
                "subject": r["subject"],
                "timer": r["timer"],
                "median_s": median,
                "p99_s": float(np.percentile(r["seconds"], 99)),
                "samples": int(r["seconds"].size),
                "target_s": target,
                "meets_target": None if target is None else median <= target,
                **ref,
                "speedup_vs_reference": None if ref["reference_s"] is None else ref["reference_s"] / median,
                "speedup_cross_machine": ref["reference_s"] is not None and not ref["reference_measured"],
                "speedup_vs_numerical": numerical / median if predictor else None,
                "speedup_vs_picard": picard / median if predictor else None,
            }
        )
    return table


def references_provenance(rows: list[dict[str, Any]], bundled: bool) -> dict[str, Any]:
    """Where each reference comes from, for bench.json: Pinocchio C++ (measured in this run or
    why not, pin version, compiler and flags, core, URDF, the median of each variant timed) and
    the recorded figures (not measured here)."""
    pin = next((r["pinocchio"] for r in rows if "pinocchio" in r), None)
    out: dict[str, Any] = {}
    if pin is not None:
        out["pinocchio_cpp"] = {
            "measured_in_this_run": pin["measured"],
            "why_not": pin["why"],
            "build": pin["build"],
            "urdf": pin.get("urdf"),
            "core": pin.get("core"),
            "inner_calls_per_sample": DYNAMICS_INNER,
            "chosen_variant": {name: f["variant"] for name, f in pin["functions"].items()},
            "median_s_by_variant": {name: f["median_s_by_variant"] for name, f in pin["functions"].items()},
            "crba_upper_triangle_only_median_s": pin.get("crba_upper_triangle_only_median_s"),
            "like_with_like": "nop's crba fills all of M; Pinocchio's fills the upper triangle, so its timed "
            "crba includes the copy to the lower one (the upper-only times are recorded beside it)",
        }
    if bundled:
        out["recorded"] = {
            f"{kind}/{subject}": {"name": name, "seconds": seconds, "source": source, "measured_in_this_run": False}
            for (kind, subject), (name, seconds, source) in REFERENCE.items()
        }
    return out


def measure_all(
    quick: bool = False,
    scaling: bool = True,
    rollouts: bool = True,
    out: Path | None = None,
    robot: Any = None,
    models: Any = None,
    pinocchio: bool = True,
) -> dict[str, Any]:
    """Every benchmark on `robot` (default the bundled xArm6) with the neural models of the
    folder `models` that fit it (default the bundled ones; `models_that_fit`)."""
    robot = robot or _core.Robot.xarm6()
    cfg = Config().for_robot(robot)
    bundled = robot.source == "bundled:xarm6"
    found, notes = models_that_fit(robot, cfg, models)
    rows = measure(cfg, quick, robot, found, pinocchio=pinocchio)
    table = summarise(rows, references=bundled)
    result: dict[str, Any] = {
        "rows": table,
        "references": references_provenance(rows, bundled),
        "robot": describe_robot(robot),
        "notes": notes,
        "timers": TIMERS,
        "quick": quick,
        "provenance": provenance(),
        "config": cfg.to_dict(),
    }
    result["onnxruntime"] = _core.runtime_info()
    if scaling:
        result["scaling"] = scaling_study(quick=quick, out=out, robot=robot)
    if rollouts:
        result["rollouts"] = _rollouts_bench(quick, robot)
    if bundled:
        result["inference"] = inference_paths(quick=quick)
        result["compensator"] = compensator_overhead(duration=5.0 if quick else 20.0)
        result["compensator"]["estimated"] = compensator_overhead(duration=5.0 if quick else 20.0, delay_range=ESTIMATED_RANGE)
    return result


def _untrained_twin(case: int, delay: float, folder: Path, robot: Any = None) -> Path:
    """The shipped architecture of `case` with an input history of D/dt steps,
    untrained (the cost of a graph does not depend on its weights), exported
    with a card, for timing at delays the bundled models were not trained for."""
    import torch

    from nop import ModelCard
    from nop.operators import fno
    from nop.operators.export import bundled_model, export_onnx, write_card

    card = ModelCard.load(bundled_model(case)).to_dict()
    arch = {k: v for k, v in card["architecture"].items() if k not in ("class", "parameters")}
    dt = float(card["dt"])
    history = int(round(delay / dt))
    arch["history"] = history
    if robot is not None:
        arch["nv"] = robot.nv
    if history % arch["grid"]:
        arch["grid"] = history  # the history is averaged down to the grid; keep it whole
    torch.manual_seed(0)
    model = fno.build(fno.OperatorConfig(**arch)).eval()
    path = folder / f"case{case}_D{delay:g}.onnx"
    export_onnx(model, path)
    points = int(card["horizon_points"])
    write_card(
        path,
        {
            "name": path.stem,
            "case": case,
            "robot": card["robot"] if robot is None else describe_robot(robot),
            "dt": dt,
            "delay": history * dt,
            "delay_steps": history,
            "horizon": card["horizon"],
            "horizon_points": points,
            "architecture": {"class": card["architecture"]["class"], **arch},
            "note": "untrained twin of the bundled model for timing only",
        },
    )
    return path


def scaling_study(
    quick: bool = False, out: Path | None = None, delays: tuple[float, ...] = SCALING_DELAYS, robot: Any = None
) -> dict[str, Any]:
    """Median seconds per prediction against the delay D for the numerical,
    Picard and neural predictors (neural: untrained twins of the shipped
    architectures, which need torch and onnxscript to export; skipped without them)."""
    import tempfile

    robot = robot or _core.Robot.xarm6()
    base = Config().for_robot(robot)
    samples = 20 if quick else 100
    series: dict[str, list[float | None]] = {key: [] for key in SCALING_LABELS}
    note = None
    diverged: list[str] = []
    try:
        import onnxscript  # noqa: F401  (torch's ONNX exporter)
        import torch  # noqa: F401
    except ImportError:
        note = "neural predictors skipped: exporting the untrained twins needs torch and onnxscript (pip install 'nop[train]')"
    with tempfile.TemporaryDirectory(prefix="nop-bench-") as tmp:
        for delay in delays:
            cfg = base.replace(delay=delay)
            series["numerical"].append(float(np.median(_core.time_predictor(robot, cfg, "numerical", samples))))
            try:
                series["picard"].append(float(np.median(_core.time_predictor(robot, cfg, "picard", max(5, samples // 5)))))
            except DivergenceError as e:
                # Picard's successive approximation overflows at long delays (see nop pareto): no cost to report.
                series["picard"].append(None)
                diverged.append(f"picard diverges at D = {delay:g} s ({e})")
            for case, key in ((2, "case2"), (1, "case1")):
                if note:
                    series[key].append(None)
                    continue
                op = _core.Operator(_untrained_twin(case, delay, Path(tmp), robot), threads=1)
                series[key].append(float(np.median(op.time(samples=10 * samples, warmup=50))))
    result: dict[str, Any] = {
        "delays_s": list(delays),
        "median_s": series,
        "labels": SCALING_LABELS,
        "note": note,
        "diverged": diverged,
        # Delay from which each neural predictor is faster than our numerical one.
        "faster_than_numerical_from_s": {key: _crossover(list(delays), series["numerical"], series[key]) for key in ("case2", "case1")},
    }
    if out is not None:
        result["plot"] = [str(p) for p in _scaling_plot(result, out / "scaling")]
    return result


def _crossover(delays: list[float], numerical: list[float | None], neural: list[float | None]) -> float | None:
    """Smallest D where the neural cost drops below the numerical one, by linear
    interpolation between the measured delays (None: never within the range)."""
    pairs = [(d, a, b) for d, a, b in zip(delays, numerical, neural) if a is not None and b is not None]
    for i, (d, a, b) in enumerate(pairs):
        if b < a:
            if i == 0:
                return d
            d0, a0, b0 = pairs[i - 1]
            gap0, gap1 = a0 - b0, a - b
            return d0 + (d - d0) * (-gap0) / (gap1 - gap0)
    return None


def _scaling_plot(result: dict[str, Any], stem: Path) -> list[Path]:
    import matplotlib

    matplotlib.use("Agg", force=False)
    import matplotlib.pyplot as plt

    from nop.studies.plots import save

    fig, ax = plt.subplots(figsize=(6, 4), constrained_layout=True)
    for key, values in result["median_s"].items():
        pts = [(d, v * 1e3) for d, v in zip(result["delays_s"], values) if v is not None]
        if pts:
            ax.plot(*zip(*pts), marker="o", label=result["labels"][key])
    ax.set(
        xlabel="delay D [s]", ylabel="time per prediction [ms]", title="Predictor cost against delay (one core)", xscale="log", yscale="log"
    )
    ax.grid(alpha=0.3, which="both")
    ax.legend()
    paths = save(fig, stem)
    plt.close(fig)
    return paths


# The public implementation on this machine kind, 2 worker processes (issue #4):
# 16.5 pairs/s for predictor labels and 15.4 pairs/s for trajectory labels, one
# kind per run; both kinds for one pair take 1/16.5 + 1/15.4 seconds.
PUBLIC_BOTH_LABELS_PAIRS_PER_S = 1.0 / (1.0 / 16.5 + 1.0 / 15.4)
ROLLOUTS_TARGET_S = 10.0


def _peak_rss_bytes() -> int:
    """This process's peak RSS from /proc/self/status (VmHWM, per address space, reset at exec):
    getrusage's ru_maxrss survives fork + exec and would report the parent's."""
    with open("/proc/self/status") as f:
        return int([line.split()[1] for line in f if line.startswith("VmHWM")][0]) * 1024


def _rollouts_child(n: int, threads: int, urdf: str | None) -> dict[str, Any]:
    """One timed `nop.rollouts` in a fresh process (`_rollouts_bench`): wall time, array bytes, peak RSS."""
    import nop

    robot = nop.Robot.from_urdf(urdf) if urdf else None
    config = nop.Config.paper_data().for_robot(robot) if robot is not None else None
    t = time.perf_counter()
    ds = nop.rollouts(n=n, threads=threads, robot=robot, config=config, progress=False)
    wall = time.perf_counter() - t
    size = sum(getattr(ds, a).nbytes for a in nop.dataset.ARRAYS)
    return {"wall_s": wall, "array_bytes": size, "max_rss_bytes": _peak_rss_bytes()}


def _baseline_child() -> int:
    import nop  # noqa: F401 — the memory of the import alone

    return _peak_rss_bytes()


def _in_fresh_process(fn: Any, *args: Any) -> Any:
    """`fn(*args)` in a new interpreter (multiprocessing's spawn: fork + exec), so that its peak memory is its own."""
    import multiprocessing
    from concurrent.futures import ProcessPoolExecutor

    with ProcessPoolExecutor(max_workers=1, mp_context=multiprocessing.get_context("spawn")) as pool:
        return pool.submit(fn, *args).result()


def _rollouts_bench(quick: bool, robot: Any = None) -> dict[str, Any]:
    """Wall time of nop.rollouts(n) on 1 and all threads, in a fresh process each
    (so that peak memory is the run's own), both label kinds at once."""
    import os

    n = 2000 if quick else 20000
    own = robot is not None and robot.source != "bundled:xarm6"
    base_rss = _in_fresh_process(_baseline_child)
    runs = {}
    for threads in sorted({1, os.cpu_count() or 1}):
        runs[threads] = _in_fresh_process(_rollouts_child, n, threads, robot.source if own else None)
    best = runs[max(runs)]
    return {
        "n": n,
        "runs": {str(k): v for k, v in runs.items()},
        "pairs_per_s": n / best["wall_s"],
        "scaling": runs[min(runs)]["wall_s"] / best["wall_s"],
        "memory_ratio": (best["max_rss_bytes"] - base_rss) / best["array_bytes"],
        "speedup_vs_public": n / best["wall_s"] / PUBLIC_BOTH_LABELS_PAIRS_PER_S,
        "target_s": ROLLOUTS_TARGET_S if n == 20000 else None,
    }


def format_table(result: dict[str, Any]) -> str:
    lines = [
        "| benchmark | timer | median | p99 | target | reference | speedup vs reference | vs our numerical | vs our Picard |",
        "| --- | --- | --- | --- | --- | --- | --- | --- | --- |",
    ]
    for r in result["rows"]:
        target = "" if r["target_s"] is None else f"≤ {_fmt(r['target_s'])} {'✓' if r['meets_target'] else '✗'}"
        vs_num = "" if r["speedup_vs_numerical"] is None else f"{r['speedup_vs_numerical']:.3g}×"
        vs_picard = "" if r.get("speedup_vs_picard") is None else f"{r['speedup_vs_picard']:.3g}×"
        vs_ref = "" if r.get("speedup_vs_reference") is None else f"{r['speedup_vs_reference']:.3g}×"
        if vs_ref and r.get("speedup_cross_machine"):
            vs_ref += " (cross-machine)"
        lines.append(
            f"| {r['name']} | {r.get('timer', '')} | {_fmt(r['median_s'])} | {_fmt(r['p99_s'])} | {target} | "
            f"{r['reference']}{'' if r['reference_s'] is None else ': ' + _fmt(r['reference_s'])} | {vs_ref} | {vs_num} | {vs_picard} |"
        )
    sc = result.get("scaling")
    if sc:
        lines.append("")
        lines.append("predictor cost against delay (median per prediction, one core):")
        lines.append("")
        lines.append("| D | " + " | ".join(sc["labels"][key] for key in sc["median_s"]) + " |")
        lines.append("| --- |" + " --- |" * len(sc["median_s"]))
        for i, d in enumerate(sc["delays_s"]):
            cells = [("—" if v[i] is None else _fmt(v[i])) for v in sc["median_s"].values()]
            lines.append(f"| {d:g} s | " + " | ".join(cells) + " |")
        for key, d in sc["faster_than_numerical_from_s"].items():
            lines.append(
                f"{sc['labels'][key]} is faster than our numerical predictor "
                + ("nowhere in the range" if d is None else f"from D ≈ {d:.3g} s")
            )
        if sc.get("note"):
            lines.append(sc["note"])
        lines += [f"— {line}" for line in sc.get("diverged", [])]
        if sc.get("plot"):
            lines.append(f"plot: {', '.join(sc['plot'])}")
    ro = result.get("rollouts")
    if ro:
        lines.append("")
        lines.append(f"rollouts n={ro['n']} (both label kinds):")
        for threads, r in ro["runs"].items():
            lines.append(f"  {threads} thread(s): {r['wall_s']:.2f} s, {ro['n'] / r['wall_s']:,.0f} pairs/s")
        target = f" (target ≤ {ro['target_s']:.0f} s)" if ro["target_s"] else ""
        lines.append(
            f"  scaling 1 → {max(int(k) for k in ro['runs'])} threads: {ro['scaling']:.2f}×; peak memory above an idle interpreter "
            f"{ro['memory_ratio']:.2f}× the arrays; {ro['speedup_vs_public']:.0f}× the public code's throughput{target}"
        )
    p = result["provenance"]
    ort = result.get("onnxruntime", {})
    lines.append("")
    for timer, meaning in result.get("timers", {}).items():
        lines.append(f"timer {timer}: {meaning}")
    lines.append(
        f"dynamics, predictors and closed loop on one core (ONNX Runtime {ort.get('version', '?')}, 1 intra-op thread); "
        f"{p['cpu']}, nop {p['nop_version']} ({p['git_commit'] or 'no git'})"
    )
    profile = p.get("build_profile", "release")
    if profile != "release":
        lines.append(f"the extension is a {profile!r} build, not 'release': rebuild with `make build` before comparing these timings")
    return "\n".join(lines)


#: The operators `inference_paths` times on both inference paths: key, label, predictor name and
#: where the model comes from (a bundled key, or "deeponet": an untrained DeepONet exported here).
INFERENCE_MODELS = (
    ("residual", "residual R̂ (MLP, 53 k parameters)", "residual", "residual"),
    ("deeponet", "DeepONet P̂ (untrained, shipped sizes)", "case2", "deeponet"),
    ("case2", "case2 P̂ (FNO)", "case2", 2),
    ("case1", "case1 M̂ (FNO)", "case1", 1),
)
PATHS = ("onnxruntime", "native")


def _untrained_deeponet(folder: Path) -> Path:
    """A Case 2 DeepONet of `nop.operators.deeponet`'s default sizes for the xArm6 at the paper's
    D, untrained (its cost does not depend on its weights), exported with a card."""
    import torch

    from nop.operators import deeponet
    from nop.operators.export import export_onnx, write_card

    cfg = Config()
    card = _core.ModelCard.load(bundled_model(2)).to_dict()
    torch.manual_seed(0)
    arch = deeponet.DeepONetConfig(nv=6, history=int(round(cfg.delay / cfg.dt)))
    model = deeponet.build(arch).eval()
    path = folder / "deeponet_case2.onnx"
    export_onnx(model, path)
    write_card(
        path,
        {
            "name": path.stem,
            "case": 2,
            "robot": card["robot"],
            "dt": cfg.dt,
            "delay": cfg.delay,
            "delay_steps": arch.history,
            "horizon": card["horizon"],
            "horizon_points": card["horizon_points"],
            "architecture": {"class": "PredictorDeepONet", **arch.to_dict()},
            "note": "untrained DeepONet of the default sizes, for timing only",
        },
    )
    return path


def inference_paths(quick: bool = False, rounds: int = 10, fleet: int = 64, deeponet: bool = True) -> dict[str, Any]:
    """Both inference paths (ONNX Runtime, nop's native evaluator) on the residual R̂, a
    DeepONet, P̂ and M̂ at batch 1, interleaved in one run: per call of the operator
    (`Operator.time`, alternating rounds) and per prediction of its predictor
    (`_core.time_predictors`: the residual's includes its coarse RK4 step), median and p99
    on one core, one ONNX Runtime thread. The DeepONet (none is shipped) is exported untrained
    here, which needs torch and onnxscript; without them its rows say why not. The fleet rows:
    one call on `fleet` rows at once (`Operator.evaluate_rows`, what a vector env's arms would
    share) on each path, its cost per row against a call of one row, timed in the same rounds.
    `deeponet` False leaves the DeepONet out (noted)."""
    import tempfile

    robot = _core.Robot.xarm6()
    cfg = Config()
    rows: list[dict[str, Any]] = []
    notes: list[str] = []
    with tempfile.TemporaryDirectory(prefix="nop-inference-") as tmp, _OneCore():
        models: dict[str, Path] = {}
        for key, _, _, source in INFERENCE_MODELS:
            if source == "deeponet" and not deeponet:
                notes.append("DeepONet left out (deeponet=False)")
            elif source == "deeponet":
                try:
                    models[key] = _untrained_deeponet(Path(tmp))
                except ImportError as e:
                    notes.append(f"DeepONet not measured: exporting it needs torch and onnxscript (pip install 'nop[train]'): {e}")
            else:
                models[key] = bundled_model(source)
        keys = [k for k, *_ in INFERENCE_MODELS if k in models]
        small = {"residual", "deeponet"}
        ops = {(k, p): _core.Operator(models[k], inference=p) for k in keys for p in PATHS}
        cards = {k: ops[(k, "onnxruntime")].card.inference for k in keys}
        calls: dict[tuple[str, str], list[np.ndarray]] = {kp: [] for kp in ops}
        batched: dict[tuple[str, str], list[np.ndarray]] = {kp: [] for kp in ops}
        for round_ in range(rounds):
            for (k, p), op in ops.items():
                n = (500 if quick else 3000) if k in small else (30 if quick else 200)
                calls[(k, p)].append(op.time(samples=max(1, n // rounds), warmup=20 if round_ == 0 else 0))
                nb = (50 if quick else 300) if k in small else (5 if quick else 20)
                batched[(k, p)].append(op.time(samples=max(1, nb // rounds), warmup=2 if round_ == 0 else 0, rows=fleet))
        specs = [(name, str(models[k]), p) for k, _, name, _ in INFERENCE_MODELS if k in models for p in PATHS]
        # The small operators' predictions as many times as their calls; the FNOs' fewer.
        predictions = _core.time_predictors(robot, cfg, specs, 300 if quick else 2000, rounds)
        for (k, label, name, _), i in zip([m for m in INFERENCE_MODELS if m[0] in models], range(0, 2 * len(keys), 2)):
            for j, p in enumerate(PATHS):
                per_call = np.concatenate(calls[(k, p)])
                per_fleet_call = np.concatenate(batched[(k, p)])
                per_prediction = np.asarray(predictions[i + j])
                rows.append(
                    {
                        "model": k,
                        "label": label,
                        "predictor": name,
                        "inference": p,
                        "call_median_s": float(np.median(per_call)),
                        "call_p99_s": float(np.percentile(per_call, 99)),
                        "call_samples": int(per_call.size),
                        "prediction_median_s": float(np.median(per_prediction)),
                        "prediction_p99_s": float(np.percentile(per_prediction, 99)),
                        "prediction_samples": int(per_prediction.size),
                        "fleet_rows": fleet,
                        "fleet_call_median_s": float(np.median(per_fleet_call)),
                        "fleet_call_p99_s": float(np.percentile(per_fleet_call, 99)),
                        "fleet_per_row_median_s": float(np.median(per_fleet_call)) / fleet,
                        "fleet_per_row_vs_batch_1": float(np.median(per_fleet_call)) / fleet / float(np.median(per_call)),
                    }
                )
    by = {(row["model"], row["inference"]): row for row in rows}
    for row in rows:
        ort = by[(row["model"], "onnxruntime")]
        row["call_speedup_vs_onnxruntime"] = ort["call_median_s"] / row["call_median_s"]
        row["prediction_speedup_vs_onnxruntime"] = ort["prediction_median_s"] / row["prediction_median_s"]
    return {
        "rows": rows,
        "card_default": cards,
        "notes": notes,
        "rounds": rounds,
        "timer": "Rust Instant around each call (Operator.time) and each prediction (time_predictors), batch 1, "
        "the paths interleaved round by round, pinned to one core",
        "provenance": provenance(),
    }


def format_inference(r: dict[str, Any]) -> str:
    """`inference_paths`'s table in Markdown."""
    lines = [
        "inference paths at batch 1, one core (median / p99; speedup: ONNX Runtime's median over this path's):",
        "",
        "| operator | path | per call | per call p99 | per prediction | per prediction p99 | speedup per call | per prediction |",
        "| --- | --- | --- | --- | --- | --- | --- | --- |",
    ]
    for row in r["rows"]:
        default = " (card's default)" if r["card_default"].get(row["model"]) == row["inference"] else ""
        lines.append(
            f"| {row['label']} | {row['inference']}{default} | {_fmt(row['call_median_s'])} | {_fmt(row['call_p99_s'])} | "
            f"{_fmt(row['prediction_median_s'])} | {_fmt(row['prediction_p99_s'])} | "
            f"{row['call_speedup_vs_onnxruntime']:.2f}× | {row['prediction_speedup_vs_onnxruntime']:.2f}× |"
        )
    rows_n = r["rows"][0]["fleet_rows"] if r["rows"] else 0
    lines += [
        "",
        f"a fleet's batched call: {rows_n} rows at once (Operator.evaluate_rows), cost per row against batch 1:",
        "",
        f"| operator | path | batch 1, per call | batch {rows_n}, per call (p99) | batch {rows_n}, per row | per row ÷ batch 1 |",
        "| --- | --- | --- | --- | --- | --- |",
    ]
    for row in r["rows"]:
        lines.append(
            f"| {row['label']} | {row['inference']} | {_fmt(row['call_median_s'])} | {_fmt(row['fleet_call_median_s'])} "
            f"({_fmt(row['fleet_call_p99_s'])}) | {_fmt(row['fleet_per_row_median_s'])} | {row['fleet_per_row_vs_batch_1']:.2f} |"
        )
    lines += [f"— {n}" for n in r["notes"]]
    lines.append(f"timer: {r['timer']}; {r['provenance']['cpu']}")
    return "\n".join(lines)


def format_compensator(r: dict[str, Any]) -> str:
    """The compensator's per-call cost from Python as a Markdown table."""
    rows = [
        ("every tick (measure when sampled + command), median", r["tick_median_us"]),
        ("every tick, p99", r["tick_p99_us"]),
        ("command only, median", r["command_only_median_us"]),
        (f"sample ticks ({r['sample_ticks']}), median", r["sample_tick_median_us"]),
        ("sample ticks, p99", r["sample_tick_p99_us"]),
        ("Rust's share per tick, mean", r["rust_mean_per_tick_us"]),
        ("binding overhead per tick, mean", r["binding_overhead_mean_per_tick_us"]),
        ("one prediction (Rust), mean", r["predict_mean_us"]),
    ]
    lines = [
        f"nop.Compensator from Python: {r['predictor']} predictor, {1e3 * r['predictor_step_s']:g} ms step, "
        f"{r['ticks']} ticks of 1 ms, one core",
        "",
        "| call | µs |",
        "| --- | --- |",
    ]
    estimated = r.get("estimated")
    if estimated is None:
        lines += [f"| {name} | {value:.2f} |" for name, value in rows]
        return "\n".join(lines + _format_c_abi(r))
    lo, hi = estimated["delay_range"]
    keys = [
        "tick_median_us",
        "tick_p99_us",
        "command_only_median_us",
        "sample_tick_median_us",
        "sample_tick_p99_us",
        "rust_mean_per_tick_us",
        "binding_overhead_mean_per_tick_us",
        "predict_mean_us",
    ]
    lines[-2:] = [f"| call | told D, µs | estimated in [{lo:g}, {hi:g}] s, µs | ratio |", "| --- | --- | --- | --- |"]
    for (name, value), key in zip(rows, keys):
        other = estimated[key]
        lines.append(f"| {name} | {value:.2f} | {other:.2f} | {other / value:.2f}× |")
    return "\n".join(lines + _format_c_abi(r))


def _format_c_abi(r: dict[str, Any]) -> list[str]:
    """The C caller's lines below the compensator's table (told D), or why it was not measured."""
    c = r.get("c_abi")
    if c is None:
        return []
    if not c["measured"]:
        return ["", f"nop's C ABI from C: not measured ({c['why']})"]
    same = "bit for bit the same as Python's" if c["commands_equal_python"] else "NOT the same as Python's"
    return [
        "",
        f"nop's C ABI from C (told D, the same ticks and measurements, libnop in {c['library']}; commands {same}):",
        "",
        "| call | from C, µs | from Python, µs | Python / C |",
        "| --- | --- | --- | --- |",
        *(
            f"| {name} | {c[key]:.2f} | {r[key]:.2f} | {r[key] / c[key]:.1f}× |"
            for name, key in (
                ("every tick (measure when sampled + command), median", "tick_median_us"),
                ("every tick, p99", "tick_p99_us"),
                ("command only, median", "command_only_median_us"),
                ("sample ticks, median", "sample_tick_median_us"),
            )
        ),
    ]


@dataclass(frozen=True)
class BenchOptions:
    """`nop bench`'s flags: one of the three benchmarks (the full one, ``compensator_only`` or
    ``gym_only``), its size (``quick``) and robot (``urdf``, ``lock``, ``models``); ``pinocchio``
    False leaves the live Pinocchio C++ reference out (reported as not measured)."""

    out: Path | None = Path("out/bench")
    quick: bool = False
    scaling: bool = True
    rollouts: bool = True
    pinocchio: bool = True
    urdf: str | None = None
    models: str | None = None
    compensator_only: bool = False
    gym_only: bool = False
    inference_only: bool = False
    gym_envs: int | None = None
    threads: int | None = None
    lock: dict[str, float] | None = None


@dataclass
class BenchResult(StudyResult):
    """``data``: the rows (``rows``), the scaling study, the rollouts' and the compensator's
    benchmarks, the machine and configuration; or gym.json's / compensator.json's record."""

    @property
    def rows(self) -> list[dict[str, Any]]:
        return list(self.data.get("rows", []))


def run(options: BenchOptions) -> BenchResult:
    """Run the benchmark `options` names and write its files into ``options.out`` (None: none)."""
    from nop.errors import config_error

    path = options.out
    if options.gym_only:
        from nop.studies import gym_bench

        steps, repeats = (300, 2) if options.quick else (1000, 5)
        envs = options.gym_envs or (16 if options.quick else 64)
        gym = gym_bench.run(num_envs=envs, steps=steps, threads=options.threads, repeats=repeats)
        result = BenchResult(gym, gym_bench.format_gym(gym))
        return _written(result, path, {"gym.json": result.to_json()})
    if options.inference_only:
        paths = inference_paths(quick=options.quick)
        result = BenchResult(paths, format_inference(paths))
        return _written(result, path, {"inference.json": result.to_json()})
    if options.compensator_only:
        overhead = compensator_overhead(duration=5.0 if options.quick else 20.0)
        overhead["estimated"] = compensator_overhead(duration=5.0 if options.quick else 20.0, delay_range=ESTIMATED_RANGE)
        result = BenchResult(overhead, format_compensator(overhead))
        return _written(result, path, {"compensator.json": result.to_json()})
    if options.lock and not options.urdf:
        raise config_error("lock", options.lock, "--lock with --urdf PATH (the bundled xArm6 is used as published)")
    robot = _core.Robot.from_urdf(options.urdf, locked_joints=options.lock) if options.urdf else None
    data = measure_all(options.quick, options.scaling, options.rollouts, path, robot, options.models, pinocchio=options.pinocchio)
    text = format_table(data)
    if "inference" in data:
        text += "\n\n" + format_inference(data["inference"])
    if "compensator" in data:
        text += "\n\n" + format_compensator(data["compensator"])
    result = BenchResult(data, text)
    return _written(result, path, {"bench.json": result.to_json(), "bench.md": text + "\n"})


def _written(result: BenchResult, folder: Path | None, files: dict[str, str]) -> BenchResult:
    """`result` with `files` written atomically into `folder` (none without a folder)."""
    if folder is not None:
        for name, text in files.items():
            atomic_write_text(folder / name, text)
            result.files.append(folder / name)
    return result


#: The delay range of the estimating compensator `nop bench` times beside the told one (s).
ESTIMATED_RANGE = (0.05, 0.5)


def compensator_overhead(  # noqa: PLR0913 — the benchmark's documented knobs
    predictor: str = "numerical",
    predictor_step: float = 0.02,
    duration: float = 20.0,
    seed: int = 0,
    cpu: int | None = None,
    delay_range: tuple[float, float] | None = None,
    c_abi: bool = True,
) -> dict[str, Any]:
    """The cost of `nop.Compensator` called from Python, one tick at a time.

    The plant is the xArm6 integrated here (RK4 through `Robot.aba`), its input
    the command of D earlier; measurements with the config's noise arrive on the
    paper's schedule (gaps in [0.02, 0.1] s). Each tick calls ``measure`` (when
    a sample is taken) and ``command``, timed with ``perf_counter_ns`` around
    the two calls only. The Rust side times the same calls itself
    (``time_calls``), so the difference is the binding's overhead: argument
    conversion, the lock, GIL release, the returned array. Pinned to one core
    (`cpu`, default the last one this process may use). Returns medians and p99
    in µs over all ticks and over the sample ticks alone. With `delay_range` the
    compensator estimates the delay within it (the plant's is still the config's).

    With `c_abi` (and no `delay_range`: the C ABI does not estimate delays) the same ticks, with
    the same measurements, run next through nop's C ABI from a C program on the same core
    (`nop.studies.c_abi_ref`): ``c_abi`` holds its medians, whether its commands equal Python's
    bit for bit, or why it was not measured."""
    import os

    cfg = Config(predictor_step=predictor_step, duration=duration)
    robot = _core.Robot.xarm6()
    dt, steps, d, n = cfg.dt, int(round(duration / cfg.dt)), int(round(cfg.delay / cfg.dt)), robot.nv
    rng = np.random.default_rng(seed)
    sample_steps, k = set(), 0
    while k < steps:
        sample_steps.add(k)
        k += int(rng.integers(20, 101))
    comp = _core.Compensator(robot, cfg, predictor=predictor, time_calls=True, delay_range=delay_range)
    x = np.zeros(2 * n)
    hold = np.clip(robot.gravity(x[:n]), -cfg.torque_limit, cfg.torque_limit)
    sent: list[np.ndarray] = []
    sigma = np.concatenate([np.full(n, cfg.noise_std_q), np.full(n, cfg.noise_std_v)])
    allowed = os.sched_getaffinity(0) if hasattr(os, "sched_getaffinity") else None
    if allowed is not None:
        os.sched_setaffinity(0, {cpu if cpu is not None else max(allowed)})
    ticks = np.empty(steps)
    is_sample = np.zeros(steps, dtype=bool)
    # The noise of each measurement, drawn in tick order (the C caller adds the same).
    noise = {k: sigma * rng.standard_normal(2 * n) for k in sorted(sample_steps)}
    try:
        clock = time.perf_counter_ns
        for k in range(steps):
            t = k * dt
            meas = x + noise[k] if k in sample_steps else None
            start = clock()
            if meas is not None:
                comp.measure(t, meas)
            u = comp.command(t)
            ticks[k] = clock() - start
            is_sample[k] = meas is not None
            sent.append(u)
            x = robot.rk4_step(x, sent[k - d] if k >= d else hold, dt)
        from_c = _c_abi_ticks(cfg, steps, noise, n, np.array(sent), is_sample) if c_abi and delay_range is None else None
    finally:
        if allowed is not None:
            os.sched_setaffinity(0, allowed)
    ticks *= 1e-3  # µs
    s = comp.stats
    rust_us = 1e6 * (s["measure_time"]["mean_s"] * s["measure_time"]["calls"] + s["command_time"]["mean_s"] * steps) / steps
    return {
        "predictor": comp.predictor,
        "predictor_step_s": predictor_step,
        "delay_range": list(delay_range) if delay_range else None,
        "ticks": int(steps),
        "sample_ticks": int(is_sample.sum()),
        "tick_median_us": float(np.median(ticks)),
        "tick_p99_us": float(np.percentile(ticks, 99)),
        "command_only_median_us": float(np.median(ticks[~is_sample])),
        "sample_tick_median_us": float(np.median(ticks[is_sample])),
        "sample_tick_p99_us": float(np.percentile(ticks[is_sample], 99)),
        "rust_mean_per_tick_us": rust_us,
        "binding_overhead_mean_per_tick_us": float(ticks.mean() - rust_us),
        "predict_mean_us": 1e6 * s["predict_time"]["mean_s"],
        "timer": "Python perf_counter_ns around measure + command, per tick; Rust's own timers for the Rust share",
        "provenance": provenance(),
        "config": cfg.to_dict(),
        **({"c_abi": from_c} if from_c is not None else {}),
    }


def _c_abi_ticks(cfg: Config, steps: int, noise: dict[int, np.ndarray], n: int, sent: np.ndarray, is_sample: np.ndarray) -> dict[str, Any]:
    """The ticks of `compensator_overhead` through the C ABI from C (`nop.studies.c_abi_ref`): medians
    in µs and whether its commands equal Python's `sent` bit for bit; or why it was not measured."""
    from nop.studies import c_abi_ref

    try:
        build = c_abi_ref.build()
    except c_abi_ref.Unavailable as e:
        return {"measured": False, "why": str(e)}
    try:
        out = c_abi_ref.run(build, cfg.to_json(), steps, noise, n)
    except c_abi_ref.Unavailable as e:
        return {"measured": False, "why": str(e)}
    finally:
        build.close()
    ticks = out["tick_ns"] * 1e-3  # µs
    return {
        "measured": True,
        "tick_median_us": float(np.median(ticks)),
        "tick_p99_us": float(np.percentile(ticks, 99)),
        "command_only_median_us": float(np.median(ticks[~is_sample])),
        "sample_tick_median_us": float(np.median(ticks[is_sample])),
        "commands_equal_python": bool(np.array_equal(out["commands"].view(np.uint64), sent.view(np.uint64))),
        "library": build.libdir,
        "compiler": build.compiler,
        "timer": "C clock_gettime(CLOCK_MONOTONIC) around nop_compensator_measure + nop_compensator_command, per tick",
    }
