"""DAgger for the learned predictors: train them on the states their own loop visits.

A predictor trained on rollouts of the nominal loop (the "expert" data: the exact
numerical predictor in the loop) meets other states once it is itself in the loop,
and its errors there compound (Ross et al., "A reduction of imitation learning and
structured prediction to no-regret online learning", AISTATS 2011). DAgger closes that
gap. Iteration i ≥ 1:

1. run the closed loop on the plant with the current learned predictor, ``loops`` times
   (seeds ``seed + (i − 1)·loops + j``: never the seed a study evaluates on);
2. label every visited state with the plant's true future, read from the run itself
   (`nop.dataset.logged.pairs_from_run`: X(t_{k+N}) after the inputs in the line);
3. retrain from scratch on the aggregate (the expert data plus every iteration's pairs)
   with the same recipe and time budget.

**The expert takes over where the learner fails** (``guard``, default on for the
predictors a guard can check, Case 1 and Case 2): the collection loops run the guarded
predictor (``"case2+guard"``), which falls back to the exact numerical predictor at a
sample where the learned prediction disagrees with the coarse numerical one. That is
DAgger's mixture of learner and expert (its β), decided per state rather than per
episode, as in HG-DAgger (Kelly et al., ICRA 2019): the loop stays bounded, so a learner
that diverges on its own still visits — and is labelled at — the states where it starts
to fail, instead of a few before a blow-up. The number of fallbacks per loop is recorded.
A collection loop that diverges anyway still teaches: it is run again up to 1 s before
its divergence and those states are kept; its divergence is recorded. The function is independent of
the operator kind: `train` makes a model from a dataset, `evaluate` scores it.
"""

from __future__ import annotations

import hashlib
import tempfile
from collections.abc import Callable
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from nop.config import Config
from nop.dataset.format import Dataset, concatenate
from nop.dataset.logged import case2_only, pairs_from_run
from nop.errors import DivergenceError, config_error


def guarded(predictor: str) -> str | None:
    """The guarded form of `predictor` among the core's names (``nop.PREDICTORS``), if it has one."""
    from nop import _core

    return next((p for p in _core.PREDICTORS if p.startswith(f"{predictor}+")), None)


@dataclass(frozen=True)
class DaggerOptions:
    """How DAgger aggregates.

    Attributes:
        iterations: retrainings on the aggregate after the initial model (default 2).
        loops: closed loops on the plant per iteration (default 8).
        seed: the first collection loop's seed (default 100; evaluation loops use others).
        stride: steps between two pairs of a logged loop (default 20, as `nop.rollouts`).
        cut_before_divergence: s of a diverged loop dropped before its divergence (default 1.0).
        guard: collect with the guarded predictor where one exists (module doc; default True).
    """

    iterations: int = 2
    loops: int = 8
    seed: int = 100
    stride: int = 20
    cut_before_divergence: float = 1.0
    guard: bool = True

    def validate(self) -> None:
        for name in ("iterations", "loops", "stride"):
            value = getattr(self, name)
            if isinstance(value, bool) or not isinstance(value, int) or value < 1:
                raise config_error(name, value, "a positive integer")
        if isinstance(self.seed, bool) or not isinstance(self.seed, int) or self.seed < 0:
            raise config_error("seed", self.seed, "a non-negative integer")
        if not self.cut_before_divergence >= 0.0:
            raise config_error("cut_before_divergence", self.cut_before_divergence, "seconds ≥ 0")


@dataclass
class DaggerIteration:
    """One iteration: the model trained on the aggregate, what its collection loops did,
    and ``evaluation``, what `evaluate` said of the model."""

    iteration: int
    model: str
    model_sha256: str
    pairs_added: int
    pairs_total: int
    collection: list[dict[str, Any]] = field(default_factory=list)
    evaluation: dict[str, Any] = field(default_factory=dict)

    def to_dict(self) -> dict[str, Any]:
        return asdict(self)


def _sha256(path: Path) -> str:
    return hashlib.sha256(Path(path).read_bytes()).hexdigest()


def collect(  # noqa: PLR0913 — keyword-only: the loop on the plant, its model and where its pairs go
    *,
    plant: Any,
    nominal: Any,
    config: Config,
    sampling: Any,
    predictor: str,
    model: Path,
    seeds: list[int],
    options: DaggerOptions,
    noise_std: tuple[float, float],
    first_rollout: int,
    metadata: dict[str, Any],
) -> tuple[list[Dataset], list[dict[str, Any]]]:
    """The loops of one iteration with `predictor` (`model`'s operator) on the plant, and the
    pairs they visited; per loop its seed, the seconds kept and its divergence (None)."""
    from nop.simulation import simulate

    parts, records = [], []
    big_n = config.delay_steps
    running = (guarded(predictor) if options.guard else None) or predictor
    for j, seed in enumerate(seeds):
        kwargs = dict(robot=plant, model_robot=nominal, predictor=running, model=str(model), sampling=sampling, seed=seed)
        record: dict[str, Any] = {"seed": seed, "predictor": running, "diverged": None, "seconds": config.duration}
        try:
            run = simulate(config=config, **kwargs)
        except DivergenceError as e:
            record["diverged"] = str(e)
            keep = float(e.time) - options.cut_before_divergence
            record["seconds"] = max(keep, 0.0)
            if keep < (2 * big_n + 1) * config.dt:
                records.append(record)
                continue
            try:
                run = simulate(config=config.replace(duration=keep), **kwargs)
            except DivergenceError as again:
                record["diverged_again"] = str(again)
                records.append(record)
                continue
        part = pairs_from_run(run, stride=options.stride, noise_std=noise_std, seed=seed, rollout=first_rollout + j, metadata=metadata)
        record["pairs"] = len(part)
        if "guard_samples" in run.predictor_stats:
            record["guard_fallbacks"] = int(run.predictor_stats["guard_fallbacks"])
            record["guard_samples"] = int(run.predictor_stats["guard_samples"])
        parts.append(part)
        records.append(record)
    return parts, records


def dagger(  # noqa: PLR0913 — the plant, the model, the expert data, the loop, the trainer and the scorer
    *,
    plant: Any,
    nominal: Any,
    data: Dataset,
    model: Path,
    predictor: str,
    config: Config,
    sampling: Any,
    train: Callable[[Path, int], Path],
    evaluate: Callable[[Path], dict[str, Any]],
    options: DaggerOptions = DaggerOptions(),
) -> list[DaggerIteration]:
    """DAgger (module doc) from `model`, trained on the expert pairs `data` (the plant's true
    futures under the nominal loop), with `predictor` ("case2" or "residual") in the loop of
    `config` and `sampling` on `plant` (the controller's model `nominal`).

    ``train(dataset_path, iteration)`` returns the new model's path; ``evaluate(model_path)``
    its figures, recorded per iteration. Returns one `DaggerIteration` per retraining."""
    options.validate()
    if config.delay_variation.get("kind", "constant") != "constant":
        raise config_error("delay_variation", config.delay_variation.get("kind"), "a constant delay (DAgger's logged pairs)")
    data_config = data.config
    noise_std = (data_config.noise_std_q, data_config.noise_std_v)
    base_metadata = dict(data.metadata)
    aggregate = [case2_only(data, base_metadata)]
    next_rollout = int(np.max(data.rollout)) + 1 if len(data) else 0
    iterations: list[DaggerIteration] = []
    current = Path(model)
    for i in range(1, options.iterations + 1):
        seeds = [options.seed + (i - 1) * options.loops + j for j in range(options.loops)]
        metadata = {
            **base_metadata,
            "labels": "the plant's true future states: the expert rollouts, then the DAgger loops' own logs",
            "options": {**base_metadata["options"], "horizon": 0.0},
            "dagger": {
                "iteration": i,
                "predictor": predictor,
                "options": asdict(options),
                "loop_config": config.to_dict(),
                "sampling": sampling.to_dict(),
                "noise_std": list(noise_std),
                "collected_with": {"path": str(current), "sha256": _sha256(current)},
            },
        }
        parts, records = collect(
            plant=plant,
            nominal=nominal,
            config=config,
            sampling=sampling,
            predictor=predictor,
            model=current,
            seeds=seeds,
            options=options,
            noise_std=noise_std,
            first_rollout=next_rollout,
            metadata=metadata,
        )
        next_rollout += options.loops
        aggregate += parts
        merged = concatenate(aggregate, metadata)
        with tempfile.TemporaryDirectory() as tmp:
            path = merged.save(Path(tmp) / f"dagger{i}.npz")
            current = train(path, i)
        iterations.append(
            DaggerIteration(
                iteration=i,
                model=str(current),
                model_sha256=_sha256(current),
                pairs_added=sum(len(p) for p in parts),
                pairs_total=len(merged),
                collection=records,
                evaluation=evaluate(current),
            )
        )
    return iterations
