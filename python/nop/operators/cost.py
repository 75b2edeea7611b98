"""What one evaluation of an exported FNO costs, counted from its architecture.

`operator_cost` counts the floating-point operations (2 per multiply-add) of every
MatMul and convolution in the graph that `nop.operators.export.export_onnx` writes (the folded
form of `nop.operators.fno_inference`) at batch 1, the elementwise work beside them, and the
bytes of its float32 constants (weights, DFT bases, folded tables). A test counts the
same figures from an exported graph's shapes and initializers, so the two cannot drift.

`floor_seconds` turns a cost into the least time one core can take for it: the
larger of the arithmetic at a measured GEMM rate and the weights read once at a
measured weight-streaming rate (``scripts/operator_floor.py`` measures both with
ONNX Runtime on one thread and prints the fraction of the floor the loop reaches).
"""

from __future__ import annotations

from typing import Any


def _arch(architecture: Any) -> dict[str, int]:
    """The sizes of a card's ``architecture`` (a dict) or an `OperatorConfig`."""
    d = architecture if isinstance(architecture, dict) else architecture.to_dict()
    return {k: int(d[k]) for k in ("case", "nv", "history", "grid", "horizon_points", "width", "layers", "modes", "projection", "head")}


def operator_cost(architecture: Any) -> dict[str, Any]:
    """FLOPs and constant bytes of one evaluation (batch 1) of the exported operator.

    Returns ``{"flops": MatMul and Conv FLOPs, "weight_bytes": float32 constants, "parts":
    {part: {"flops", "weights" (floats)}}}`` with parts lift, the spectral layers' forward
    DFT, mode mixing and inverse DFT, pointwise, project and head (all layers summed). The
    elementwise work (bias adds, GELU, softmax) is left out: it is a few percent of the
    arithmetic and runs at memory speed."""
    a = _arch(architecture)
    nv, n, g, hp = a["nv"], a["history"], a["grid"], a["horizon_points"]
    w, k, layers, p, hd = a["width"], a["modes"], a["layers"], a["projection"], a["head"]
    case1 = a["case"] == 1
    parts: dict[str, dict[str, int]] = {}

    def add(part: str, flops: int, weights: int) -> None:
        entry = parts.setdefault(part, {"flops": 0, "weights": 0})
        entry["flops"] += flops
        entry["weights"] += weights

    # Lift: history rows (G × N/G·nv), the measurement row, a constant table (G × W).
    add("lift", 2 * n * nv * w + 2 * 2 * nv * w, n // g * nv * w + 2 * nv * w + g * w)
    if case1:  # reference resampled onto the grid, then lifted
        add("lift", 2 * g * hp * 3 * nv + 2 * g * 3 * nv * w, g * hp + 3 * nv * w)
    add("spectral: forward DFT", 0, 2 * k * g)  # the DFT bases are shared by every layer
    add("spectral: inverse DFT", 0, g * 4 * k)
    for _ in range(layers):
        add("spectral: forward DFT", 2 * 2 * k * g * w, 0)
        add("spectral: mode mixing", 2 * k * 2 * w * 2 * w, k * w * 2 * w)
        add("spectral: inverse DFT", 2 * g * 4 * k * w, 0)
        add("pointwise", 2 * g * w * w, w * w + w)
    add("project", 2 * g * w * p, w * p + p)
    rows = hp if case1 else 1
    if case1:
        add("head", 2 * hp * g * p, hp * g)  # grid → horizon points
    else:
        add("head", 2 * g * p + 2 * g * p, p)  # attention logits, pooling
    add("head", 2 * rows * p * hd + 2 * rows * hd * 2 * nv, p * hd + hd + hd * 2 * nv + 2 * nv)
    return {
        "flops": sum(v["flops"] for v in parts.values()),
        "weight_bytes": 4 * sum(v["weights"] for v in parts.values()),
        "parts": parts,
    }


def floor_seconds(cost: dict[str, Any], gemm_flops_per_second: float, weight_bytes_per_second: float) -> float:
    """The least time one core can take for `cost`: the larger of its MatMul FLOPs at
    `gemm_flops_per_second` and its constants read once at `weight_bytes_per_second`."""
    return max(cost["flops"] / gemm_flops_per_second, cost["weight_bytes"] / weight_bytes_per_second)
