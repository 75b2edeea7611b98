"""Residual operators: a network that corrects a coarse numerical predictor (PyTorch).

Importing this module imports torch.

The coarse numerical predictor P_k (RK4 at steps of k plant steps, the
moment-matched stage inputs of `Config.predictor_step`) is cheap and already
accurate; its error P(0) − P_k is small and smooth in the inputs. A residual
operator R̂ learns that error:

    Ẑ(T_i) = P_k(X, U) + R̂(X, U, P_k(X, U))

`ResidualMLP` is a multilayer perceptron on

* the measurement X(T_i) (2nv) and the coarse prediction P_k (2nv), each
  z-scored with statistics of the training data;
* the input history U (N × nv) averaged over `bins` equal windows (a fixed
  (bins × N) matrix, so one MatMul), z-scored;

and returns the correction (2nv) in physical units. Everything, pooling and
normalisation included, is inside the module, so its ONNX export maps raw
inputs to the correction (I/O contract ``ModelCard.io_contract(2, nv, N, 0,
residual=True)``: ``measurement``, ``input_history``, ``coarse_prediction`` →
``correction``). The loop adds the correction to its own float64 P_k
(`nop_core::sim::ResidualPredictor`).
"""

from __future__ import annotations

from dataclasses import asdict, dataclass
from typing import Any

import torch
from torch import nn

from nop.errors import config_error
from nop.operators.fno import Normalizer


@dataclass
class ResidualConfig:
    """Sizes of a residual operator; recorded in its model card.

    nv: joints. history: N, inputs in the delay line. coarse_step: the base
    predictor's RK4 step, s. bins: windows the input history is averaged over
    (must divide N). width, depth: hidden units per layer and hidden layers.
    activation: "tanh", "gelu" or "relu" (tanh: smooth, one ONNX node).
    """

    nv: int
    history: int
    coarse_step: float
    bins: int = 20
    width: int = 128
    depth: int = 3
    activation: str = "tanh"

    def to_dict(self) -> dict[str, Any]:
        return asdict(self)

    def validate(self) -> None:
        for name in ("nv", "history", "bins", "width", "depth"):
            value = getattr(self, name)
            if not isinstance(value, int) or value < 1:
                raise config_error(name, value, "an integer ≥ 1")
        if self.history % self.bins:
            raise config_error("bins", self.bins, f"a divisor of the input history length N = {self.history}")
        if self.activation not in ACTIVATIONS:
            raise config_error("activation", self.activation, f"one of {sorted(ACTIVATIONS)}")
        if not self.coarse_step > 0:
            raise config_error("coarse_step", self.coarse_step, "a step > 0 s")


ACTIVATIONS = {"tanh": nn.Tanh, "gelu": nn.GELU, "relu": nn.ReLU}


def pooling_matrix(history: int, bins: int) -> torch.Tensor:
    """(bins × N): row b averages inputs b·N/bins … (b+1)·N/bins − 1."""
    per = history // bins
    pool = torch.zeros(bins, history)
    for b in range(bins):
        pool[b, b * per : (b + 1) * per] = 1.0 / per
    return pool


class ResidualMLP(nn.Module):
    """(measurement (B, 2nv), input_history (B, N, nv), coarse_prediction (B, 2nv)) → correction (B, 2nv)."""

    def __init__(self, cfg: ResidualConfig) -> None:
        super().__init__()
        cfg.validate()
        self.cfg = cfg
        w = 2 * cfg.nv
        self.register_buffer("pool", pooling_matrix(cfg.history, cfg.bins))
        self.norm_measurement = Normalizer(w)
        self.norm_coarse = Normalizer(w)
        self.norm_history = Normalizer(cfg.bins * cfg.nv)
        self.norm_out = Normalizer(w)
        layers: list[nn.Module] = []
        size = 2 * w + cfg.bins * cfg.nv
        for _ in range(cfg.depth):
            layers += [nn.Linear(size, cfg.width), ACTIVATIONS[cfg.activation]()]
            size = cfg.width
        layers.append(nn.Linear(size, w))
        self.net = nn.Sequential(*layers)

    def pooled(self, history: torch.Tensor) -> torch.Tensor:
        """(B, N, nv) → (B, bins·nv): window means, window-major."""
        return torch.matmul(self.pool, history).flatten(1)

    @torch.no_grad()
    def fit_normalization(self, measurement: torch.Tensor, history: torch.Tensor, coarse: torch.Tensor, correction: torch.Tensor) -> None:
        self.norm_measurement.fit(measurement)
        self.norm_coarse.fit(coarse)
        self.norm_history.fit(self.pooled(history))
        self.norm_out.fit(correction)

    def forward_normalized(self, measurement: torch.Tensor, history: torch.Tensor, coarse: torch.Tensor) -> torch.Tensor:
        features = torch.cat(
            [self.norm_measurement.encode(measurement), self.norm_coarse.encode(coarse), self.norm_history.encode(self.pooled(history))],
            dim=1,
        )
        return self.net(features)

    def forward(self, measurement: torch.Tensor, history: torch.Tensor, coarse: torch.Tensor) -> torch.Tensor:
        return self.norm_out.decode(self.forward_normalized(measurement, history, coarse))

    def folded(self) -> FoldedResidualMLP:
        """The same function with the normalisations folded into the first and last
        layers and the pooling as a window mean: the graph that is exported."""
        return FoldedResidualMLP(self)


class FoldedResidualMLP(nn.Module):
    """`ResidualMLP` as exported: a window mean of the input history, one concat, then
    Linear/activation layers whose first and last absorb the input and output
    normalisations (W/σ, b − Wμ/σ; σ_out·W, σ_out·b + μ_out), folded in float64."""

    def __init__(self, source: ResidualMLP) -> None:
        super().__init__()
        self.cfg = cfg = source.cfg
        self.per = cfg.history // cfg.bins
        linears = [m for m in source.net if isinstance(m, nn.Linear)]
        with torch.no_grad():
            mean = torch.cat([n.mean for n in (source.norm_measurement, source.norm_coarse, source.norm_history)]).double()
            std = torch.cat([n.std for n in (source.norm_measurement, source.norm_coarse, source.norm_history)]).double()
            first = nn.Linear(linears[0].in_features, linears[0].out_features)
            w = linears[0].weight.double() / std
            first.weight.copy_(w.float())
            first.bias.copy_((linears[0].bias.double() - w @ mean).float())
            last = nn.Linear(linears[-1].in_features, linears[-1].out_features)
            s_out, m_out = source.norm_out.std.double(), source.norm_out.mean.double()
            last.weight.copy_((linears[-1].weight.double() * s_out[:, None]).float())
            last.bias.copy_((linears[-1].bias.double() * s_out + m_out).float())
        layers = list(source.net)  # depth ≥ 1: the first and last Linear differ
        layers[0], layers[-1] = first, last
        self.net = nn.Sequential(*layers)

    def forward(self, measurement: torch.Tensor, history: torch.Tensor, coarse: torch.Tensor) -> torch.Tensor:
        pooled = history.reshape(history.shape[0], self.cfg.bins, self.per, self.cfg.nv).mean(2).flatten(1)
        return self.net(torch.cat([measurement, coarse, pooled], dim=1))
