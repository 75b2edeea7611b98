"""The model card of a trained operator: its recipe, data, curve, metrics (with their σ),
hardware and provenance, written beside the ONNX export."""

from __future__ import annotations

import os
import platform

import torch

import nop
from nop.machine import provenance
from nop.operators import fno
from nop.train.checkpoint import Progress
from nop.train.options import FnoTrainOptions


def model_name(args: FnoTrainOptions) -> str:
    family = "" if getattr(args, "family", "fno") == "fno" else f"_{args.family}"
    return args.name or f"{getattr(args, 'robot_name', 'xarm6')}_case{args.case}{family}"


def weights_sha256(model) -> str:
    """sha256 of the model's parameters and buffers (the ranks' agreement check)."""
    import hashlib

    h = hashlib.sha256()
    for k, v in sorted(model.state_dict().items()):
        h.update(k.encode())
        h.update(v.detach().cpu().contiguous().numpy().tobytes())
    return h.hexdigest()


def envelope_of(options: dict) -> dict:
    """The card's operating envelope (read by nop-core's ModelCard: the guard and `nop envelope`):
    the reference amplitudes and frequencies the training rollouts drew from."""
    return {"amplitude": list(options["amplitude_range"]), "frequency": list(options["frequency_range"])}


def model_card(  # noqa: PLR0913 — everything a card records, from the run that made it
    args: FnoTrainOptions,
    model,
    ocfg: fno.OperatorConfig,
    ds: nop.Dataset,
    data_source: dict,
    data_seconds: float,
    progress: Progress,
    metrics: dict,
    batch: int,
    device,
    distributed: dict | None = None,
) -> dict:
    """Everything about how the model was made, for the card beside the .onnx."""
    cfg_sim, history, points = ds.config, ds.input_history.shape[1], ds.horizon.shape[1]
    return {
        "name": model_name(args),
        "case": args.case,
        "operator": "M̂ (trajectory over the horizon)" if args.case == 1 else "P̂ (predictor P(0))",
        **({"system": ds.metadata["system"]} if "system" in ds.metadata else {"robot": ds.metadata["robot"]}),
        "dt": cfg_sim.dt,
        "delay": cfg_sim.delay,
        "delay_steps": history,
        "horizon": (points - 1) * cfg_sim.dt,
        "horizon_points": points,
        "architecture": {"class": type(model).__name__, **ocfg.to_dict(), "parameters": sum(p.numel() for p in model.parameters())},
        # A delay-input P̂: its history's N_max rows and the delay variation of its data (nop-core adds the padding).
        **(
            {"delay_input": {"max_delay_steps": history, "variation": cfg_sim.delay_variation}}
            if getattr(ocfg, "delay_input", False)
            else {}
        ),
        "envelope": envelope_of(ds.metadata["options"]),
        "dataset": {
            "source": data_source,
            "n": (distributed or {}).get("pairs", len(ds)),
            "config": ds.metadata["config"],
            "options": ds.metadata["options"],
            "seed": ds.metadata["seed"],
            "labels": ds.metadata.get("labels"),
            # A DAgger aggregate's record (`nop.train.dagger`): its iteration, loops and the model that ran them.
            **({"dagger": ds.metadata["dagger"]} if "dagger" in ds.metadata else {}),
            "nop_version": ds.metadata.get("nop_version"),
            "git_commit": ds.metadata.get("git_commit"),
        },
        "training": {
            "recipe": {k: v for k, v in vars(args).items() if k not in ("quiet", "dry_run", "overwrite", "robot_name")},
            "batch_size": batch,
            "optimizer": "Adam",
            "schedule": f"linear warm-up {args.warmup:g} epochs, cosine to 0 over {args.epochs} epochs or {args.max_minutes} min, "
            "whichever ends first",
            "loss": "MSE of the normalised change from the measurement"
            + ("" if args.loss == "change" else ", channel-weighted to the z-scored MSE (--loss zscored)"),
            "epochs_run": len(progress.history),
            "stop_reason": progress.stop_reason,
            "best_validation_loss": progress.best,
            "train_seconds": progress.train_seconds,
            "data_seconds": data_seconds,
            "device": str(device),
            "torch": torch.__version__,
            "threads": torch.get_num_threads(),
            "world_size": 1,
            "resumes": progress.resumes,
            **(distributed or {}).get("training", {}),
        },
        "metrics": metrics,
        "metric_note": "zscored_mse: mean over samples and channels of ((prediction − label) / σ_label)², σ_label per channel "
        "on the training split (the paper's 'validation error'); relative_l2: ‖prediction − label‖ / ‖label‖; "
        "max_abs_error in rad or rad/s.",
        "hardware": {
            "cpu": provenance()["cpu"],
            "cpu_count": os.cpu_count(),
            "platform": platform.platform(),
            "gpu": torch.cuda.get_device_name(0) if device.type == "cuda" else None,
        },
        "provenance": provenance(),
        "history": progress.history,
    }
