"""ONNX export of the trained operators, their model cards, the bundled models.

An exported model is self-contained: raw physical inputs in, physical state
out (normalisation inside the graph), with a dynamic batch axis. Its I/O
contract (``ModelCard.io_contract``) and its card (``ModelCard``: format,
fields, checks) are defined once, in nop-core:

=========  ==============================  ======================================
case       inputs                          output
=========  ==============================  ======================================
2 (P̂)      measurement (B, 2nv),           prediction (B, 2nv): P(0) ≈ X(T + D)
           input_history (B, N, nv)
           [delay (B, 1), s: a delay-input   (X(T + delay) under a varying delay;
           P̂, its history N_max rows]        card field ``delay_input``)
1 (M̂)      measurement (B, 2nv),           horizon (B, H+1, 2nv): Z over [T, T+h]
           input_history (B, N, nv),
           reference (B, H+1, 3nv)
=========  ==============================  ======================================
"""

from __future__ import annotations

import os
import re
from pathlib import Path
from typing import Any

from nop import _core
from nop.config import atomic_write_bytes
from nop.errors import io_error

ModelCard = _core.ModelCard


def export_onnx(model, path: str | os.PathLike[str], opset: int = 18) -> Path:
    """Export `model` atomically: a PredictorFNO, TrajectoryFNO or PredictorDeepONet in its
    inference form (`nop.operators.fno_inference.fold`: the fewest MatMuls, normalisation folded in),
    a residual operator as given (train_residual.py passes `ResidualMLP.folded()`), any
    other module with a ``cfg`` (case, nv, history, horizon_points) as it is; with
    torch's `torch.export`-based ONNX exporter (``dynamo=True``; needs onnxscript, part
    of ``nop[train]``) and a dynamic batch axis named ``batch``."""
    import logging
    import warnings

    import torch

    from nop.operators.fno_inference import fold, has_folded_form

    cfg = model.cfg
    model = fold(model) if has_folded_form(model) else model.cpu().eval()
    if getattr(cfg, "coarse_step", None) is not None:  # a residual operator (nop.operators.residual)
        contract = ModelCard.io_contract(2, cfg.nv, cfg.history, 0, residual=True)
    else:
        contract = ModelCard.io_contract(
            cfg.case,
            cfg.nv,
            cfg.history,
            cfg.horizon_points,
            getattr(cfg, "states", None),
            delay_input=bool(getattr(cfg, "delay_input", False)),
        )
    inputs = [name for name, _ in contract["inputs"]]
    outputs = [contract["output"][0]]
    # torch.export specialises a dimension of size 1, so the example batch has two rows.
    example = tuple(torch.zeros(2, *shape[1:]) for _, shape in contract["inputs"])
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
                example,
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


def write_card(model_path: str | os.PathLike[str], fields: dict[str, Any]) -> ModelCard:
    """Write the card beside `model_path` (``.onnx`` → ``.json``): `fields` plus
    the format, I/O contract and sha256 that nop-core adds and checks."""
    return ModelCard.write(Path(model_path), fields)


def reseal_card(path: str | os.PathLike[str]) -> ModelCard:
    """Re-seal a card edited on purpose (``nop card reseal PATH``): its ``card_sha256``
    set to the digest nop-core computes over its contents as they are now; the fields
    are checked first. A card whose seal does not match is otherwise a ``ModelError``."""
    return ModelCard.reseal(Path(path))


def model_stem(robot: _core.Robot) -> str:
    """The file stem of a robot's models, ``<stem>_case<case>.onnx``: its name with every
    character outside [A-Za-z0-9_.-] replaced by ``_`` (what train_fno.py writes and
    ``nop demo --models`` looks for)."""
    return re.sub(r"[^A-Za-z0-9_.-]", "_", robot.name) or "robot"


def model_for(robot: _core.Robot, case: int | str, models: str | os.PathLike[str] | None = None) -> Path:
    """The case-`case` model of `robot` in the folder `models`: ``<models>/<stem>_case<case>.onnx``
    (``<stem>_residual.onnx`` for case ``"residual"``); without a folder the bundled model (the
    xArm6's). Its card is checked where it is used."""
    if models is None:
        return bundled_model(case)
    suffix = "residual" if case == "residual" else f"case{case}"
    return Path(models) / f"{model_stem(robot)}_{suffix}.onnx"


def models_that_fit(robot: _core.Robot, config: Any, models: str | os.PathLike[str] | None = None) -> tuple[dict[int, Path], list[str]]:
    """The case 1 and 2 models of `robot` (``model_for``) whose cards fit the robot (joint
    names, dynamics hash) and `config` (dt, D), by case; and a note for each one left out."""
    from nop.errors import ConfigError, ModelError, NopIOError

    found, notes = {}, []
    for case in (1, 2):
        path = model_for(robot, case, models)
        try:
            if not path.is_file():
                raise io_error(path, f"no case-{case} model for {robot.name} there")
            ModelCard.load(path).check(robot, config, case)
            found[case] = path
        except (ConfigError, ModelError, NopIOError) as e:
            notes.append(f"case {case} left out: {e}")
    return found, notes


def bundled_optional(name: str) -> Path | None:
    """The bundled model `name` (a key ``bundled_model`` takes), or None when this installation ships none."""
    from nop.errors import NopIOError

    try:
        return bundled_model(name)
    except NopIOError:
        return None


def bundled_model(case: int | str) -> Path:
    """The trained xArm6 model shipped with nop for `case`: 1 (M̂) or 2 (P̂), the paper's
    operators; ``"case1_envelope"`` or ``"case2_envelope"``, the same operators trained over
    the operating envelope of references (their cards' ``envelope``); ``"residual"``, the
    correction of the coarse numerical predictor. The table of bundled models, and the
    predictors' lookup of their default model, are the core's (``_core.bundled_model``)."""
    return Path(_core.bundled_model(case))
