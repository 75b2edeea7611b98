"""A DeepONet predictor for Case 2 (P̂), with the Case 2 FNO's I/O contract (PyTorch).

A DeepONet writes the operator's output at a query point s as branch(inputs) · trunk(s).
For P(0) there is one query point, s = 0, so the trunk is one fixed vector and
branch · trunk is one linear layer after the branch: the trunk is absent here, and the
Case 2 DeepONet is its branch network, an MLP on

* the measurement X(T_i) (2nv), normalised, and
* the input history averaged into G bins of N/G consecutive inputs (G·nv), normalised,

predicting the change P(0) − X(T_i), like `nop.operators.fno.PredictorFNO`. Its normalisers and its
`forward_normalized`/`forward` are those of the FNO, so `training/train_fno.py --family
deeponet` trains it unchanged and `nop.operators.export.export_onnx` exports it with the same
inputs and output (``measurement``, ``input_history`` → ``prediction``): the loop runs it
as ``predictor="case2", model=path`` with no change in Rust.
"""

from __future__ import annotations

from dataclasses import asdict, dataclass, field
from typing import Any

import torch
from torch import nn

from nop.errors import config_error
from nop.operators.fno import Normalizer, gelu


@dataclass
class DeepONetConfig:
    """Sizes of a Case 2 DeepONet; recorded in its model card."""

    case: int = 2
    nv: int = 6
    history: int = 200  # N, inputs in the delay line
    grid: int = 20  # G, bins the history is averaged into (a divisor of N)
    horizon_points: int = 51  # H + 1 (kept for the card; Case 2 does not use it)
    width: int = 256  # hidden width of the branch
    layers: int = 3  # hidden layers of the branch
    extra: dict[str, Any] = field(default_factory=dict)

    def to_dict(self) -> dict[str, Any]:
        return asdict(self)


class PredictorDeepONet(nn.Module):
    """Case 2, P̂: (measurement (B, 2nv), input_history (B, N, nv)) → P(0) (B, 2nv)."""

    def __init__(self, cfg: DeepONetConfig) -> None:
        super().__init__()
        if cfg.case != 2:
            raise config_error("case", cfg.case, "2 (the DeepONet predicts P(0), Case 2)")
        if cfg.grid < 1 or cfg.history % cfg.grid:
            raise config_error("grid", cfg.grid, f"a divisor of the history length N = {cfg.history}")
        if cfg.layers < 1 or cfg.width < 1:
            raise config_error("layers" if cfg.layers < 1 else "width", min(cfg.layers, cfg.width), "≥ 1")
        self.cfg = cfg
        nv = cfg.nv
        self.norm_x = Normalizer(2 * nv)
        self.norm_u = Normalizer(nv)
        self.norm_out = Normalizer(2 * nv)  # of the change P(0) − measurement
        sizes = [2 * nv + cfg.grid * nv] + [cfg.width] * cfg.layers
        blocks: list[nn.Module] = []
        for a, b in zip(sizes[:-1], sizes[1:]):
            blocks += [nn.Linear(a, b), nn.GELU()]
        self.branch = nn.Sequential(*blocks, nn.Linear(cfg.width, 2 * nv))

    def fit_normalization(self, measurement: torch.Tensor, history: torch.Tensor, prediction: torch.Tensor) -> None:
        self.norm_x.fit(measurement)
        self.norm_u.fit(history)
        self.norm_out.fit(prediction - measurement)

    def forward_normalized(self, measurement: torch.Tensor, history: torch.Tensor) -> torch.Tensor:
        """The network's output in normalised units (what the loss sees)."""
        cfg = self.cfg
        pooled = history.reshape(-1, cfg.grid, cfg.history // cfg.grid, cfg.nv).mean(dim=2)  # (B, G, nv)
        features = torch.cat([self.norm_x.encode(measurement), self.norm_u.encode(pooled).reshape(-1, cfg.grid * cfg.nv)], dim=1)
        return self.branch(features)

    def forward(self, measurement: torch.Tensor, history: torch.Tensor) -> torch.Tensor:
        return measurement + self.norm_out.decode(self.forward_normalized(measurement, history))


class FoldedDeepONet(nn.Module):
    """The inference form of a `PredictorDeepONet` (what `nop.operators.export.export_onnx` writes):
    the input normalisers folded into the first layer, the output normaliser into the last,
    the erf GELU in the order ONNX Runtime fuses with the bias (`nop.operators.fno.gelu`)."""

    def __init__(self, model: PredictorDeepONet) -> None:
        super().__init__()
        cfg = self.cfg = model.cfg
        nv, g = cfg.nv, cfg.grid
        linears = [m for m in model.branch if isinstance(m, nn.Linear)]
        first = linears[0]
        w = first.weight.detach().double().T  # (2nv + G·nv, width): rows [x, pooled u (bin-major)]
        mx, sx = model.norm_x.mean.double(), model.norm_x.std.double()
        mu, su = model.norm_u.mean.double().repeat(g), model.norm_u.std.double().repeat(g)
        wx, wu = w[: 2 * nv], w[2 * nv :]
        f32 = lambda t: t.detach().to(torch.float32).contiguous()  # noqa: E731
        self.register_buffer("first_measurement", f32(wx / sx[:, None]))
        self.register_buffer("first_history", f32(wu / su[:, None]))
        self.register_buffer("first_bias", f32(first.bias.detach().double() - (mx / sx) @ wx - (mu / su) @ wu))
        self.hidden_layers = len(linears) - 2
        for i, m in enumerate(linears[1:-1]):
            self.register_buffer(f"hidden_{i}_weight", f32(m.weight.T))
            self.register_buffer(f"hidden_{i}_bias", f32(m.bias))
        last, std, mean = linears[-1], model.norm_out.std.double(), model.norm_out.mean.double()
        self.register_buffer("last_weight", f32(last.weight.detach().double().T * std[None, :]))
        self.register_buffer("last_bias", f32(last.bias.detach().double() * std + mean))

    def forward(self, measurement: torch.Tensor, history: torch.Tensor) -> torch.Tensor:
        cfg = self.cfg
        pooled = history.reshape(-1, cfg.grid, cfg.history // cfg.grid, cfg.nv).mean(dim=2).reshape(-1, cfg.grid * cfg.nv)
        h = gelu((torch.matmul(pooled, self.first_history) + torch.matmul(measurement, self.first_measurement)) + self.first_bias)
        for i in range(self.hidden_layers):
            h = gelu(torch.matmul(h, getattr(self, f"hidden_{i}_weight")) + getattr(self, f"hidden_{i}_bias"))
        return measurement + (torch.matmul(h, self.last_weight) + self.last_bias)


def build(cfg: DeepONetConfig) -> PredictorDeepONet:
    return PredictorDeepONet(cfg)
