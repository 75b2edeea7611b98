"""Training nop's operators (needs ``nop[train]``: PyTorch), typed:

    from nop.train import FnoTrainOptions, fit_fno
    result = fit_fno(FnoTrainOptions(case=2, data="data.npz", out="models", max_minutes=10))
    result.model, result.metrics["test"]["zscored_mse"]

`fit_fno` trains a Case 1 (M̂) or Case 2 (P̂) operator (FNO or DeepONet; `fit_fno_cases`
several on the same data) and `fit_residual` the residual correction of the coarse numerical
predictor; each returns a `TrainResult`. The options (`nop.train.options`: every field's unit
and default, defined once) are what ``training/train_fno.py`` and ``training/train_residual.py``
parse their flags into. The FNO's training is split by concern: `data` (pairs, split, σ),
`model` (architecture, normalisation, loss), `loop` (schedule, epochs, DDP steps, evaluation),
`distributed` (torchrun's world and collectives), `checkpoint` (atomic, verified, resumable)
and `card` (the model card); `fno` and `residual` hold the runs and their command lines.

Importing this package does not import torch; the ``fit_*`` functions do, when called.
"""

from __future__ import annotations

from collections.abc import Sequence

from nop.train.options import FnoTrainOptions, ResidualTrainOptions, TrainResult

__all__ = ["FnoTrainOptions", "ResidualTrainOptions", "TrainResult", "fit_fno", "fit_fno_cases", "fit_residual"]


def fit_fno(options: FnoTrainOptions) -> TrainResult:
    """Train, evaluate and export one operator (under torchrun, across its ranks)."""
    from nop.train import fno

    return fno.fit(options)


def fit_fno_cases(plans: Sequence[FnoTrainOptions], dry_run: bool = False) -> list[TrainResult]:
    """Train the operators `plans` one after the other on the same data (generated once when
    none is given; what ``train_fno.py --case both`` runs); `dry_run`: print the plan only."""
    from nop.train import fno

    return fno.fit_cases(plans, dry_run)


def fit_residual(options: ResidualTrainOptions) -> TrainResult:
    """Train, evaluate and export one residual operator."""
    from nop.train import residual

    return residual.fit(options)
