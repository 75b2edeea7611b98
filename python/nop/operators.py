"""Trained operators in Python through onnxruntime (the Rust loop uses its own session).

    op = nop.load_operator(case=2)                 # the bundled P̂ for the xArm6
    p0 = op(measurement, input_history)            # (B, 12) or (12,)
"""

from __future__ import annotations

import os
from pathlib import Path
from typing import Any

import numpy as np

from nop import _core
from nop.config import Config
from nop.errors import NopIOError, ShapeError
from nop.export import bundled_model, check_card, io_names, load_card


class OnnxOperator:
    """A self-contained exported operator with its model card."""

    def __init__(self, path: str | os.PathLike[str], threads: int = 1) -> None:
        try:
            import onnxruntime as ort
        except ImportError as e:
            raise ImportError("running exported operators needs onnxruntime: pip install onnxruntime") from e
        self.path = Path(path)
        # The Rust session checks the card against this file and its graph (ModelError).
        from nop.runtime import library_path

        _core.Operator(str(self.path), threads=1, library=library_path())
        self.card = load_card(self.path)
        opts = ort.SessionOptions()
        opts.intra_op_num_threads = threads
        opts.inter_op_num_threads = 1
        try:
            self.session = ort.InferenceSession(str(self.path), sess_options=opts, providers=["CPUExecutionProvider"])
        except Exception as e:  # onnxruntime raises its own exception types
            raise NopIOError(f"{self.path}: onnxruntime cannot load it: {e}") from e
        self.case = int(self.card["case"])
        self.input_names, self.output_names = io_names(self.case)
        got = [i.name for i in self.session.get_inputs()]
        if got != self.input_names:
            raise NopIOError(f"{self.path}: inputs {got}, expected {self.input_names} for case {self.case}")

    def check(self, robot: "_core.Robot | None" = None, config: Config | None = None, horizon: float | None = None) -> "OnnxOperator":
        """Refuse (ConfigError) a model whose card does not match the simulation."""
        robot = robot or _core.Robot.xarm6()
        config = config or Config()
        check_card(self.card, case=self.case, robot_name=robot.name, nv=robot.nv, dt=config.dt, delay=config.delay, horizon=horizon)
        return self

    def __call__(self, *inputs: Any) -> np.ndarray:
        if len(inputs) != len(self.input_names):
            raise ShapeError(f"case {self.case} takes {len(self.input_names)} inputs ({', '.join(self.input_names)}), got {len(inputs)}")
        arrays = [np.asarray(x, dtype=np.float32) for x in inputs]
        single = arrays[0].ndim == 1
        if single:
            arrays = [a[None] for a in arrays]
        io = self.card["io"]
        for name, a in zip(self.input_names, arrays):
            if list(a.shape[1:]) != io[name][1:]:
                raise ShapeError(f"{name} has shape {list(a.shape)}, expected {io[name]}")
            if a.shape[0] != arrays[0].shape[0]:
                raise ShapeError(f"{name} has {a.shape[0]} rows, measurement has {arrays[0].shape[0]}")
        out = self.session.run(None, dict(zip(self.input_names, arrays)))[0]
        if not np.all(np.isfinite(out)):
            from nop.errors import InputError

            raise InputError(f"{self.path}: the output is not finite: the inputs are outside what the float32 operator can represent")
        return out[0] if single else out

    def __repr__(self) -> str:
        return f"OnnxOperator(case={self.case}, path={str(self.path)!r})"


def load_operator(path: str | os.PathLike[str] | None = None, case: int | None = None, threads: int = 1) -> OnnxOperator:
    """Load an exported operator (default: the bundled xArm6 model of `case`)."""
    if path is None:
        if case is None:
            raise ShapeError("pass path= or case=")
        path = bundled_model(case)
    op = OnnxOperator(path, threads=threads)
    if case is not None and op.case != case:
        from nop.errors import ConfigError

        raise ConfigError(f"{path} is a case {op.case} model, expected case {case}")
    return op
