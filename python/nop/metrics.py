"""The accuracy of a predictor against its labels: the z-scored MSE (the paper's headline
figure), the relative L2 error and the largest error, defined here once.

σ, the scale of the z-scored MSE, is an explicit argument: which labels it comes from is the
caller's choice and every report names it (a ``"sigma"`` field). The callers' choices:

* training (`nop.train.fno`): σ per label component of the training split, unbiased (ddof 1),
  floored at 1e-8, over every rank under DDP (:data:`SIGMA_TRAINING_UNBIASED`);
* the residual training (`nop.train.residual`): σ per component of the training split's
  labels, ddof 0 (:data:`SIGMA_TRAINING`);
* `nop pareto` and `nop mismatch`: σ per component of the evaluation labels themselves,
  ddof 0 (:data:`SIGMA_EVALUATION`).

Two ways to the same figures: :func:`accuracy` on whole arrays (NumPy), and :class:`ErrorSums`
for batches and ranks (NumPy arrays or torch tensors), whose sums combine across processes.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from typing import Any

import numpy as np

SIGMA_TRAINING_UNBIASED = "per-component std of the training split's labels (ddof 1, at least 1e-8; every rank's pairs under DDP)"
SIGMA_TRAINING = "per-component std of the training split's labels (ddof 0)"
SIGMA_EVALUATION = "per-component std of the evaluation labels themselves (ddof 0)"


def label_sigma(label: np.ndarray, ddof: int = 0) -> np.ndarray:
    """σ of every label component (the last axis) over all the other axes."""
    label = np.asarray(label)
    return label.reshape(-1, label.shape[-1]).std(axis=0, ddof=ddof)


def zscored_mse(prediction: np.ndarray, label: np.ndarray, sigma: np.ndarray) -> float:
    """Mean over samples and components of ((prediction − label) / σ)², σ per component."""
    return float(np.mean(((np.asarray(prediction) - label) / sigma) ** 2))


def relative_l2(prediction: np.ndarray, label: np.ndarray) -> float:
    """‖prediction − label‖ / ‖label‖ over every sample and component."""
    return float(np.linalg.norm(np.asarray(prediction) - label) / np.linalg.norm(label))


def max_abs_error(prediction: np.ndarray, label: np.ndarray) -> float:
    """The largest |prediction − label| of any component, in the labels' units."""
    return float(np.abs(np.asarray(prediction) - label).max())


def accuracy(prediction: np.ndarray, label: np.ndarray, sigma: np.ndarray) -> dict[str, float]:
    """``zscored_mse``, ``relative_l2`` and ``max_abs_error`` of `prediction` against `label`."""
    return {
        "zscored_mse": zscored_mse(prediction, label, sigma),
        "relative_l2": relative_l2(prediction, label),
        "max_abs_error": max_abs_error(prediction, label),
    }


Reduce = Callable[[list[float], float], tuple[list[float], float]]


class ErrorSums:
    """The figures of :func:`accuracy` accumulated batch by batch: sums of squares, counts and
    the running maximum, which `reduce` (for example an all-reduce over ranks) combines before
    :meth:`result`. Works on NumPy arrays and torch tensors alike (their sums are taken as
    Python floats)."""

    def __init__(self) -> None:
        self.squared_z = 0.0
        self.squared_error = 0.0
        self.squared_label = 0.0
        self.count = 0
        self.worst = 0.0

    def add(self, prediction: Any, label: Any, sigma: Any) -> None:
        err = prediction - label
        self.squared_z += float(((err / sigma) ** 2).sum())
        self.worst = max(self.worst, float(abs(err).max()))
        self.squared_error += float((err**2).sum())
        self.squared_label += float((label**2).sum())
        self.count += math.prod(err.shape)

    def result(self, reduce: Reduce | None = None) -> dict[str, float]:
        """The three figures; `reduce(sums, worst)` first combines the partial sums (DDP)."""
        sums, worst = [self.squared_z, self.squared_error, self.squared_label, float(self.count)], self.worst
        if reduce is not None:
            sums, worst = reduce(sums, worst)
        squared_z, squared_error, squared_label, count = sums
        return {"zscored_mse": squared_z / count, "relative_l2": math.sqrt(squared_error / squared_label), "max_abs_error": worst}
