"""ONNX export and model cards for the trained operators.

An exported model is self-contained: raw physical inputs in, physical state
out (normalisation inside the graph), with a dynamic batch axis:

=========  ==============================  ======================================
case       inputs                          output
=========  ==============================  ======================================
2 (P̂)      measurement (B, 2nv),           prediction (B, 2nv): P(0) ≈ X(T + D)
           input_history (B, N, nv)
1 (M̂)      measurement (B, 2nv),           horizon (B, H+1, 2nv): Z over [T, T+h]
           input_history (B, N, nv),
           reference (B, H+1, 3nv)
=========  ==============================  ======================================

The model card (JSON beside the ``.onnx``) records how the model was made and
what it is for; `check_card` refuses a model whose card does not match a
simulation.
"""

from __future__ import annotations

import hashlib
import json
import os
from pathlib import Path
from typing import Any

from nop.config import atomic_write_bytes, atomic_write_text
from nop.errors import ConfigError, NopIOError

CARD_FORMAT = "nop-model-card/1"


def io_names(case: int) -> tuple[list[str], list[str]]:
    if case == 2:
        return ["measurement", "input_history"], ["prediction"]
    return ["measurement", "input_history", "reference"], ["horizon"]


def io_shapes(case: int, nv: int, history: int, horizon_points: int) -> dict[str, list[Any]]:
    shapes: dict[str, list[Any]] = {"measurement": ["batch", 2 * nv], "input_history": ["batch", history, nv]}
    if case == 2:
        shapes["prediction"] = ["batch", 2 * nv]
    else:
        shapes["reference"] = ["batch", horizon_points, 3 * nv]
        shapes["horizon"] = ["batch", horizon_points, 2 * nv]
    return shapes


def export_onnx(model, path: str | os.PathLike[str], opset: int = 18) -> Path:
    """Export `model` (a PredictorFNO or TrajectoryFNO, on CPU, eval mode) atomically,
    with torch's `torch.export`-based ONNX exporter (``dynamo=True``; needs onnxscript,
    part of ``nop[train]``) and a dynamic batch axis named ``batch``."""
    import logging
    import warnings

    import torch

    cfg = model.cfg
    model = model.cpu().eval()
    inputs, outputs = io_names(cfg.case)
    # torch.export specialises a dimension of size 1, so the example batch has two rows.
    example = [torch.zeros(2, 2 * cfg.nv), torch.zeros(2, cfg.history, cfg.nv)]
    if cfg.case == 1:
        example.append(torch.zeros(2, cfg.horizon_points, 3 * cfg.nv))
    batch = torch.export.Dim("batch")
    registration = logging.getLogger("torch.onnx._internal.exporter._registration")
    level = registration.level
    registration.setLevel(logging.ERROR)  # "torchvision is not installed. Skipping torchvision::nms" and the like
    try:
        with warnings.catch_warnings():
            # Every input's batch axis is the one Dim: the exporter notes that it names the axis once.
            warnings.filterwarnings("ignore", message=r".*axis name: batch will not be used")
            program = torch.onnx.export(
                model,
                tuple(example),
                input_names=inputs,
                output_names=outputs,
                dynamic_shapes=[{0: batch}] * len(example),
                opset_version=opset,
                dynamo=True,
                verbose=False,
            )
    finally:
        registration.setLevel(level)
    path = Path(path)
    atomic_write_bytes(path, program.model_proto.SerializeToString())
    return path


def sha256(path: str | os.PathLike[str]) -> str:
    return hashlib.sha256(Path(path).read_bytes()).hexdigest()


def card_path(model_path: str | os.PathLike[str]) -> Path:
    return Path(model_path).with_suffix(".json")


def write_card(model_path: str | os.PathLike[str], card: dict[str, Any]) -> Path:
    card = {"format": CARD_FORMAT, **card, "onnx_sha256": sha256(model_path)}
    path = card_path(model_path)
    atomic_write_text(path, json.dumps(card, indent=2) + "\n")
    return path


def load_card(model_path: str | os.PathLike[str]) -> dict[str, Any]:
    """Read the card beside a model and check that it describes this very file."""
    model_path = Path(model_path)
    path = card_path(model_path)
    if not model_path.exists():
        raise NopIOError(f"{model_path}: no such model file")
    try:
        card = json.loads(path.read_text())
    except FileNotFoundError as e:
        raise NopIOError(f"{model_path} has no model card ({path} is missing)") from e
    except json.JSONDecodeError as e:
        raise NopIOError(f"{path} is not valid JSON: {e}") from e
    if card.get("format") != CARD_FORMAT:
        raise NopIOError(f"{path}: format {card.get('format')!r}, expected {CARD_FORMAT!r}")
    if card.get("onnx_sha256") != sha256(model_path):
        raise NopIOError(f"{path} does not describe {model_path} (sha256 differs): the model or its card was replaced")
    return card


def check_card(card: dict[str, Any], *, case: int, robot_name: str, nv: int, dt: float, delay: float, horizon: float | None = None) -> None:
    """Raise `ConfigError` when a model card does not match the simulation it would serve."""

    def fail(field: str, have: Any, want: Any) -> None:
        err = ConfigError(f"model card {field} = {have!r}, but the simulation needs {want!r}")
        err.field, err.value, err.expected = field, repr(have), repr(want)
        raise err

    if card["case"] != case:
        fail("case", card["case"], case)
    if card["robot"]["name"] != robot_name:
        fail("robot", card["robot"]["name"], robot_name)
    if card["robot"]["nv"] != nv:
        fail("state size (nv)", card["robot"]["nv"], nv)
    if abs(card["dt"] - dt) > 1e-12:
        fail("dt", card["dt"], dt)
    if abs(card["delay"] - delay) > 1e-12:
        fail("delay", card["delay"], delay)
    if case == 1 and horizon is not None and abs(card["horizon"] - horizon) > 1e-12:
        fail("horizon", card["horizon"], horizon)


def bundled_model(case: int) -> Path:
    """The trained xArm6 model shipped with nop for `case` (1 or 2)."""
    if case not in (1, 2):
        raise ConfigError(f"case = {case!r}: expected 1 or 2")
    path = Path(__file__).resolve().parent / "models" / f"xarm6_case{case}.onnx"
    if not path.exists():
        raise NopIOError(f"the bundled model {path} is missing (train it with training/train_fno.py --case {case})")
    return path
