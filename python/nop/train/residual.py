"""Train a residual operator: a network that corrects the coarse numerical predictor.

    python training/train_residual.py                       # the shipped recipe into out/train
    python training/train_residual.py --max-minutes 2 --n 20000 --out /tmp/r

The base is the numerical predictor at RK4 steps of ``--coarse-step`` (moment-
matched stage inputs, `Config.predictor_step`); the network (`nop.operators.residual.
ResidualMLP`) learns P(0) − P_k from the measurement, the pooled input history
and P_k. Training pairs come from `nop.rollouts` over an operating envelope
(reference amplitude, frequency and phases drawn per rollout; ``--amplitude-
range``, ``--frequency-range``), or from ``--data`` (a dataset of `nop.rollouts`).
The loss is the metric: the z-scored MSE of the final prediction (the network's
correction error divided by σ of the labels, per channel).

Writes ``<out>/<name>.onnx`` and its model card (the recipe, the curve, the
accuracy on fresh pairs of the paper's distribution and of the envelope, the
coarse predictor's own accuracy on the same pairs, provenance). Refuses to
overwrite an existing model without ``--overwrite``.
"""

from __future__ import annotations

import argparse
import math
import os
import platform
import sys
import time
from dataclasses import fields
from pathlib import Path
from typing import Any

import numpy as np
import torch

import nop
from nop import _core
from nop.dataset import default_data_config
from nop.machine import provenance
from nop.metrics import SIGMA_TRAINING, accuracy, label_sigma
from nop.operators.export import export_onnx, write_card
from nop.operators.residual import ResidualConfig, ResidualMLP
from nop.train.options import ResidualTrainOptions, TrainResult


def parser() -> argparse.ArgumentParser:
    """The flags of `ResidualTrainOptions`, their defaults read from it."""
    d = ResidualTrainOptions()
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0], formatter_class=argparse.ArgumentDefaultsHelpFormatter)
    p.add_argument("--out", default=d.out, help="folder for the .onnx and its card")
    p.add_argument("--name", default=d.name, help="model file stem")
    p.add_argument("--data", default=d.data, help="a dataset of nop.rollouts (.npz or sharded folder) instead of generating one")
    p.add_argument("--n", type=int, default=d.n, help="training pairs to generate")
    p.add_argument("--seed", type=int, default=d.seed, help="rollout seed of the training pairs")
    p.add_argument(
        "--amplitude-range", type=float, nargs=2, default=d.amplitude_range, metavar=("LO", "HI"), help="reference amplitude, rad"
    )
    p.add_argument(
        "--frequency-range", type=float, nargs=2, default=d.frequency_range, metavar=("LO", "HI"), help="reference frequency, rad/s"
    )
    p.add_argument(
        "--paper-phases", action="store_true", default=d.paper_phases, help="the paper's phases linspace(0, π/2, nv) instead of random ones"
    )
    p.add_argument("--coarse-step", type=float, default=d.coarse_step, help="RK4 step of the base numerical predictor, s")
    p.add_argument("--bins", type=int, default=d.bins, help="windows the input history is averaged over")
    p.add_argument("--width", type=int, default=d.width, help="hidden units per layer")
    p.add_argument("--activation", default=d.activation, choices=("tanh", "gelu", "relu"))
    p.add_argument("--depth", type=int, default=d.depth, help="hidden layers")
    p.add_argument("--lr", type=float, default=d.lr, help="peak learning rate (Adam, cosine decay over the budget)")
    p.add_argument("--weight-decay", type=float, default=d.weight_decay, help="Adam weight decay")
    p.add_argument("--batch-size", type=int, default=d.batch_size)
    p.add_argument("--max-minutes", type=float, default=d.max_minutes, help="training wall-time budget, min")
    p.add_argument("--max-epochs", type=int, default=d.max_epochs)
    p.add_argument("--val-fraction", type=float, default=d.val_fraction)
    p.add_argument("--test-pairs", type=int, default=d.test_pairs, help="fresh pairs (seed --test-seed) for the card's test metrics")
    p.add_argument("--test-seed", type=int, default=d.test_seed)
    p.add_argument("--threads", type=int, default=d.threads, help="torch threads")
    p.add_argument("--overwrite", action="store_true", default=d.overwrite, help="replace an existing model")
    p.add_argument("--quiet", action="store_true", default=d.quiet)
    return p


def coarse(robot, config, coarse_step: float, measurement: np.ndarray, history: np.ndarray) -> np.ndarray:
    """P_k for every pair, from the core's numerical predictor at RK4 steps of `coarse_step`."""
    nv = robot.nv
    out = _core.predict_pairs(
        robot,
        config.replace(predictor_step=coarse_step),
        "numerical",
        np.ascontiguousarray(measurement, dtype=np.float64),
        np.ascontiguousarray(history, dtype=np.float64).reshape(-1, nv),
        threads=1,
    )
    return np.asarray(out["prediction"], dtype=np.float64)


class Pairs:
    """Inputs and labels of one set of pairs, float64 in NumPy and float32 tensors."""

    def __init__(self, ds, robot, coarse_step: float) -> None:
        self.measurement = np.asarray(ds.measurement, dtype=np.float64)
        self.history = np.asarray(ds.input_history, dtype=np.float64)
        self.label = np.asarray(ds.prediction, dtype=np.float64)
        self.coarse = coarse(robot, ds.config, coarse_step, self.measurement, self.history)
        f = lambda a: torch.as_tensor(a, dtype=torch.float32)  # noqa: E731
        self.tensors = [f(self.measurement), f(self.history), f(self.coarse)]
        # The target in float64 first: label and coarse agree to ~1e-3, float32 would round their difference.
        self.correction = f(self.label - self.coarse)

    def __len__(self) -> int:
        return self.label.shape[0]

    def take(self, idx: np.ndarray) -> tuple[list[torch.Tensor], torch.Tensor]:
        i = torch.as_tensor(idx)
        return [t[i] for t in self.tensors], self.correction[i]

    def subset(self, idx: np.ndarray) -> Pairs:
        """The pairs `idx`, without recomputing their coarse predictions."""
        sub = object.__new__(Pairs)
        sub.measurement, sub.history, sub.label, sub.coarse = (a[idx] for a in (self.measurement, self.history, self.label, self.coarse))
        sub.tensors, sub.correction = self.take(idx)
        return sub


@torch.no_grad()
def predict(model, pairs: Pairs, batch: int = 4096) -> np.ndarray:
    """P_k + R̂ in float64, as the loop forms it."""
    model.eval()
    out = [model(*(t[s : s + batch] for t in pairs.tensors)).double().numpy() for s in range(0, len(pairs), batch)]
    return pairs.coarse + np.concatenate(out)


def train(args: ResidualTrainOptions, model, data: Pairs, train_idx: np.ndarray, val_idx: np.ndarray, sigma: np.ndarray, say) -> dict:
    """Adam, cosine learning rate over the wall-time budget; the best validation weights are kept."""
    weight = torch.as_tensor(1.0 / sigma, dtype=torch.float32) * model.norm_out.std  # network units → z-scored error
    opt = torch.optim.Adam(model.parameters(), lr=args.lr, weight_decay=args.weight_decay)
    rng = np.random.default_rng(args.seed)
    budget = args.max_minutes * 60.0
    val_x, val_y = data.take(val_idx)
    best, best_state, history = math.inf, None, []
    start = time.perf_counter()
    epoch = 0
    while epoch < args.max_epochs:
        model.train()
        order = rng.permutation(train_idx)
        total = 0.0
        for s in range(0, len(order), args.batch_size):
            frac = min((time.perf_counter() - start) / budget, 1.0)
            for g in opt.param_groups:
                g["lr"] = args.lr * 0.5 * (1 + math.cos(math.pi * frac))
            xs, y = data.take(order[s : s + args.batch_size])
            err = (model.forward_normalized(*xs) - model.norm_out.encode(y)) * weight
            loss = torch.mean(err**2)
            opt.zero_grad(set_to_none=True)
            loss.backward()
            opt.step()
            total += float(loss.detach()) * len(y)
        epoch += 1
        model.eval()
        with torch.no_grad():
            val = float(torch.mean(((model.forward_normalized(*val_x) - model.norm_out.encode(val_y)) * weight) ** 2))
        seconds = time.perf_counter() - start
        history.append({"epoch": epoch, "train": total / len(order), "validation": val, "seconds": round(seconds, 2)})
        if val < best:
            best, best_state = val, {k: v.clone() for k, v in model.state_dict().items()}
        if epoch == 1 or epoch % 10 == 0:
            say(f"epoch {epoch:4d}  train z-MSE {total / len(order):.3e}  val {val:.3e}  best {best:.3e}  {seconds:6.0f} s")
        if seconds >= budget:
            break
    model.load_state_dict(best_state)
    return {"epochs_run": epoch, "best_validation": best, "train_seconds": time.perf_counter() - start, "history": history}


def _training_data(args: ResidualTrainOptions) -> tuple[Any, dict[str, Any], Any]:
    """The pairs (``--data``, or generated over the envelope), their source and the robot whose
    model the coarse predictor runs on (a plant's data: the nominal robot)."""
    robot = nop.Robot.xarm6()
    if args.data:
        ds = nop.Dataset.load(args.data) if not Path(args.data).is_dir() else nop.Dataset.open(args.data).load()
        source: dict[str, Any] = {"path": str(args.data)}
        # The coarse predictor runs on the model the loop's predictors use (a plant's data: the nominal robot).
        robot = nop.dataset.robot_for(ds.metadata)
    else:
        ds = nop.rollouts(
            n=args.n,
            seed=args.seed,
            robot=robot,
            progress=not args.quiet,
            amplitude_range=(args.amplitude_range[0], args.amplitude_range[1]),
            frequency_range=(args.frequency_range[0], args.frequency_range[1]),
            random_phases=not args.paper_phases,
        )
        source = {"generated": True}
    return ds, source, robot


def _test_metrics(args: ResidualTrainOptions, model: Any, robot: Any, sigma: np.ndarray, say: Any) -> dict[str, Any]:
    """Accuracy on fresh pairs: the paper's distribution (what nop pareto measures) and the envelope;
    for --data, a test set has to come from the same source (the caller measures it)."""
    tests: dict[str, Any] = {}
    envelope: dict[str, Any] = {
        "amplitude_range": tuple(args.amplitude_range),
        "frequency_range": tuple(args.frequency_range),
        "random_phases": True,
    }
    plan: tuple[tuple[str, dict[str, Any]], ...] = () if args.data else (("test", {}), ("test_envelope", envelope))
    for label, kwargs in plan:
        fresh = Pairs(
            nop.rollouts(n=args.test_pairs, seed=args.test_seed, robot=robot, config=default_data_config(), progress=False, **kwargs),
            robot,
            args.coarse_step,
        )
        tests[label] = {**accuracy(predict(model, fresh), fresh.label, sigma), "n": len(fresh), "seed": args.test_seed}
        tests[label]["coarse_alone"] = accuracy(fresh.coarse, fresh.label, sigma)
        say(f"{label}: z-MSE {tests[label]['zscored_mse']:.3e} (coarse alone {tests[label]['coarse_alone']['zscored_mse']:.3e})")
    return tests


def _data_record(ds: Any, n: int, source: dict[str, Any]) -> dict[str, Any]:
    """The card's ``envelope`` and ``dataset``: what the correction was trained on."""
    return {
        # The reference distribution of the training data: what the correction has seen.
        "envelope": {
            "amplitude": list(ds.metadata["options"]["amplitude_range"]),
            "frequency": list(ds.metadata["options"]["frequency_range"]),
            "random_phases": bool(ds.metadata["options"]["random_phases"]),
        },
        "dataset": {
            "source": source,
            "n": n,
            "config": ds.metadata["config"],
            "options": ds.metadata["options"],
            "seed": ds.metadata["seed"],
            "labels": ds.metadata.get("labels"),
            **({"dagger": ds.metadata["dagger"]} if "dagger" in ds.metadata else {}),
            "git_commit": ds.metadata.get("git_commit"),
        },
    }


def main(argv: list[str] | None = None) -> int:
    """``train_residual.py``: flags → `ResidualTrainOptions`, `fit`; the exit status."""
    args = parser().parse_args(argv)
    return fit(ResidualTrainOptions(**{f.name: getattr(args, f.name) for f in fields(ResidualTrainOptions)})).exit_code


def fit(args: ResidualTrainOptions) -> TrainResult:
    """Train, evaluate and export one residual operator (`nop.train.fit_residual`)."""
    say = (lambda *a: None) if args.quiet else (lambda *a: print(*a, flush=True))
    out = Path(args.out)
    onnx = out / f"{args.name}.onnx"
    if onnx.exists() and not args.overwrite:
        raise nop.errors.config_error("out", str(onnx), "a path without a model (pass --overwrite to replace it)")
    torch.set_num_threads(args.threads)
    torch.manual_seed(args.seed)
    t0 = time.perf_counter()
    ds, source, robot = _training_data(args)
    data = Pairs(ds, robot, args.coarse_step)
    data_seconds = time.perf_counter() - t0
    say(f"data: {len(data)} pairs and their coarse predictions ({data_seconds:.0f} s)")
    rng = np.random.default_rng(args.seed)
    order = rng.permutation(len(data))
    n_val = max(1, int(args.val_fraction * len(data)))
    val_idx, train_idx = order[:n_val], order[n_val:]
    sigma = label_sigma(data.label[train_idx])  # SIGMA_TRAINING
    cfg = ResidualConfig(robot.nv, data.history.shape[1], args.coarse_step, args.bins, args.width, args.depth, args.activation)
    model = ResidualMLP(cfg)
    ti = torch.as_tensor(train_idx)
    model.fit_normalization(*(t[ti] for t in data.tensors), data.correction[ti])
    n_params = sum(p.numel() for p in model.parameters())
    say(f"ResidualMLP {cfg.to_dict()}: {n_params:,} parameters; budget {args.max_minutes:g} min on {args.threads} thread(s)")
    result = train(args, model, data, train_idx, val_idx, sigma, say)

    tests = _test_metrics(args, model, robot, sigma, say)
    val = predict(model, data.subset(val_idx))
    validation = accuracy(val, data.label[val_idx], sigma)

    out.mkdir(parents=True, exist_ok=True)
    export_onnx(model.folded(), onnx)
    cfg_sim = ds.config
    card = write_card(
        onnx,
        {
            "name": args.name,
            "case": 2,
            "operator": f"residual: numerical predictor at {args.coarse_step * 1000:g} ms RK4 steps + R̂ (ResidualMLP)",
            "residual": {"base": "numerical", "coarse_step": args.coarse_step},
            # A small MLP at batch 1: nop's native evaluator runs it at under half ONNX Runtime's
            # cost per call (`nop bench --inference`; docs/guide/inference.md).
            "inference": "native",
            "robot": ds.metadata["robot"],
            "dt": cfg_sim.dt,
            "delay": cfg_sim.delay,
            "delay_steps": data.history.shape[1],
            "horizon": 0.0,
            "horizon_points": 1,
            "architecture": {"class": "ResidualMLP", **cfg.to_dict(), "parameters": n_params},
            **_data_record(ds, len(data), source),
            "training": {
                "recipe": {k: v for k, v in vars(args).items() if k not in ("quiet", "overwrite")},
                "optimizer": "Adam",
                "schedule": f"cosine from {args.lr:g} to 0 over {args.max_minutes:g} min; best validation weights kept",
                "loss": "z-scored MSE of the final prediction P_k + R̂ against the label P(0) (σ of the training labels)",
                "data_seconds": data_seconds,
                "torch": torch.__version__,
                "threads": args.threads,
                **{k: v for k, v in result.items() if k != "history"},
            },
            "metrics": {"sigma": SIGMA_TRAINING, "validation": validation, **tests, "label_sigma": sigma.tolist()},
            "metric_note": "zscored_mse: mean over samples and channels of ((prediction − label) / σ_label)², σ_label per channel "
            "on the training split (label_sigma); prediction = coarse numerical P_k + correction; "
            "coarse_alone: P_k by itself on the same pairs.",
            "hardware": {"cpu": provenance()["cpu"], "cpu_count": os.cpu_count(), "platform": platform.platform(), "gpu": None},
            "provenance": provenance(),
            "history": result["history"],
        },
    )
    say(f"wrote {onnx} and its card (sha256 {card.onnx_sha256[:12]}…)")
    return TrainResult(
        name=args.name,
        model=onnx,
        card=card.to_dict(),
        metrics=card.to_dict()["metrics"],
        epochs_run=result["epochs_run"],
        stop_reason="epochs" if result["epochs_run"] >= args.max_epochs else f"time budget of {args.max_minutes} min reached",
        train_seconds=result["train_seconds"],
    )


if __name__ == "__main__":
    sys.exit(main())
