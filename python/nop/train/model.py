"""The operator to train: its architecture from the command line over the paper's sizes,
its normalisation fitted on the training split (over every rank under DDP) and the loss."""

from __future__ import annotations

from typing import Any

import torch

import nop
from nop.operators import deeponet, fno
from nop.train.data import Split
from nop.train.distributed import all_sum
from nop.train.options import ARCHITECTURE_KEYS, FnoTrainOptions
from nop.train.options import FAMILIES as FAMILIES


def loss_fn(model, xs, y, case: int) -> torch.Tensor:
    """MSE of the network's normalised output against the normalised change from the
    measurement, each channel weighted by `model.loss_weights` when set (`--loss zscored`)."""
    out = (getattr(model, "compiled_forward", None) or model.forward_normalized)(*xs)
    base = xs[0] if case == 2 else xs[0][:, None, :]
    return torch.mean(weighted(model, (out - model.norm_out.encode(y - base)) ** 2))


def weighted(model, sq: torch.Tensor) -> torch.Tensor:
    """Squared errors times the channel weights of `--loss zscored` (unchanged without them)."""
    weights = getattr(model, "loss_weights", None)
    return sq if weights is None else sq * weights


def set_loss_weights(model, label_std: torch.Tensor, kind: str) -> None:
    """`--loss zscored`: weight channel c by (σ_change,c / σ_label,c)², scaled to mean 1, so
    that the loss is the z-scored MSE (the metric) up to a constant. The weights are a plain
    attribute, not a buffer: the exported graph does not change."""
    if kind == "change":
        model.loss_weights = None
        return
    w = (model.norm_out.std.detach().cpu().double() / label_std.detach().cpu().double()) ** 2
    model.loss_weights = (w / w.mean()).float()


def fit_normalization_global(model, data: Split, case: int) -> None:
    """`fit_normalization` with the moments of the training pairs of every rank (float64)."""
    m, h = data.train_in[0], data.train_in[1]
    base = m if case == 2 else m[:, None, :]
    fits = [(model.norm_x, m), (model.norm_u, h)] + ([(model.norm_r, data.train_in[2])] if case == 1 else [])
    if getattr(model.cfg, "delay_input", False):
        fits.append((model.norm_d, data.train_in[2]))
    fits.append((model.norm_out, data.train_y - base))
    for norm, x in fits:
        flat = x.reshape(-1, x.shape[-1]).double()
        tot = all_sum([float(flat.shape[0]), *flat.sum(0).tolist()])
        count, mean = tot[0], torch.tensor(tot[1:], dtype=torch.float64) / tot[0]
        sq = torch.tensor(all_sum(((flat - mean) ** 2).sum(0).tolist()), dtype=torch.float64)
        norm.mean.copy_(mean.float())
        norm.std.copy_((sq / max(count - 1, 1)).sqrt().clamp_min(1e-8).float())


def build_model(args: FnoTrainOptions, ds: nop.Dataset, data: Split) -> tuple[torch.nn.Module, Any]:
    """The operator with the paper's sizes under the command line's, normalisation fitted on the training split;
    and its configuration (`fno.OperatorConfig`, or `deeponet.DeepONetConfig` with --family deeponet)."""
    overrides = {k: getattr(args, k) for k in ARCHITECTURE_KEYS if getattr(args, k) is not None}
    history = ds.input_history.shape[1]
    # A system's states need not be [q, q̇]: state_dim from the data (0 keeps a robot's 2nv).
    states = 0 if "system" not in ds.metadata else int(ds.measurement.shape[1])
    delay_input = getattr(ds, "delay", None) is not None
    if getattr(args, "family", "fno") == "deeponet":
        if args.case != 2 or "modes" in overrides or states or delay_input:
            raise SystemExit(
                "train_fno.py: --family deeponet is a Case 2 operator of a robot (--case 2) under a constant delay and has no --modes"
            )
        dcfg = deeponet.DeepONetConfig(nv=ds.nv, history=history, horizon_points=ds.horizon.shape[1], **overrides)
        model = deeponet.build(dcfg)
        model.fit_normalization(data.train_in[0], data.train_in[1], data.train_y)  # (measurement, history): case 2
        return model, dcfg
    ocfg = fno.paper_config(args.case, nv=ds.nv, state_dim=states, history=history, horizon_points=ds.horizon.shape[1], **overrides)
    if delay_input:
        ocfg.delay_input, ocfg.dt = True, float(ds.config.dt)
    if "grid" not in overrides:
        ocfg.grid = history
    model = fno.build(ocfg)
    model.fit_normalization(*data.train_in, data.train_y)
    return model, ocfg
