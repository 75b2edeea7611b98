"""PyTorch bridge for `nop.Dataset` (the only module of nop.dataset that imports torch)."""

from __future__ import annotations

from typing import Any


def to_tensor_dataset(ds: Any, case: int, dtype: Any = None):
    """Case 2: (measurement, input_history) → prediction; Case 1: (measurement,
    input_history, reference) → horizon. Tensors share memory with the arrays
    when the dtype allows."""
    try:
        import torch
    except ImportError as e:  # pragma: no cover - exercised only without torch
        raise ImportError("Dataset.to_torch needs PyTorch: pip install torch") from e
    from torch.utils.data import TensorDataset

    dtype = dtype or torch.float32
    t = lambda a: torch.as_tensor(a).to(dtype)  # noqa: E731
    if case == 2:
        return TensorDataset(t(ds.measurement), t(ds.input_history), t(ds.prediction))
    if case == 1:
        return TensorDataset(t(ds.measurement), t(ds.input_history), t(ds.reference), t(ds.horizon))
    from nop.errors import config_error

    raise config_error("case", case, "1 (trajectory operator M̂) or 2 (predictor operator P̂)")
