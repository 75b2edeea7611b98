"""ONNX-exportable Fourier Neural Operators for the two predictor cases (PyTorch).

Importing this module imports torch; the rest of nop imports it only inside the
functions that need it (`export.export_onnx`, `torch_data`, `bench`'s untrained twins).

The spectral layer works on a fixed 1-D grid of G points with K retained
modes and computes the truncated real DFT with precomputed cos/sin bases, so
every product is a plain MatMul (exports to ONNX; no complex tensors, no FFT):

    X̂ = F x           F = [cos(2πkn/G); −sin(2πkn/G)]     (2K × G): rows a_k = Re X̂_k, b_k = Im X̂_k
    Z = [a; b] W       per mode k, W_k = [W_re | W_im] (W × 2W), stored once
    y = F⁺ Z           F⁺ (G × 4K): the inverse DFT with Re Ŷ = a W_re − b W_im,
                       Im Ŷ = a W_im + b W_re folded into its columns (`mixing_bases`)

which equals ``irfft(rfft(x)[:K] · W, n=G)`` (tested against torch.fft). The ONNX
export folds the rest of the network around these products (`nop.operators.fno_inference`).

Operators (sizes are parameters; defaults follow the paper):

* `PredictorFNO` (Case 2, P̂): measurement X(T_i) (2nv) and input history
  (N × nv) → P_i(0) (2nv). Grid channels: the measurement tiled over the grid,
  the torques, the grid coordinate. FNO blocks, then softmax-attention pooling
  over the grid and an MLP head.
* A delay-input `PredictorFNO` (``OperatorConfig.delay_input``; trained on
  rollouts under a time-varying delay): a third input ``delay`` (B, 1), the
  prediction horizon L·dt in s, with an input history of N_max rows padded as
  `nop.dataset` documents. Two more grid channels: the validity mask
  (1 on the L real rows, 0 on the padding; averaged down when G < N_max) and
  the z-scored horizon, constant over the grid. A constant-delay P̂ has
  neither (its graph is unchanged).
* `TrajectoryFNO` (Case 1, M̂): the same inputs plus the reference over the
  horizon ((H+1) × 3nv, resampled onto the grid as extra channels) → Z over
  [T_i, T_i + h] ((H+1) × 2nv). The latent grid is interpolated G → H+1 points
  (a fixed matrix) and an MLP head maps each point to the state.

Both predict the change from the measurement (the output is measurement +
network), with every input and output normalised inside the module by
statistics fitted on the training data: the module maps raw physical inputs
to physical states, and so does its ONNX export.
"""

from __future__ import annotations

import math
from dataclasses import asdict, dataclass, field
from typing import Any

import torch
from torch import nn

from nop.errors import config_error


def gelu(x: torch.Tensor) -> torch.Tensor:
    """The exact (erf) GELU, written in the order ONNX Runtime fuses into one Gelu or, after a bias
    Add, one BiasGelu node (x·(1 + erf(x/√2))·½); torch's own export orders the products otherwise
    and stays five nodes."""
    return (x * (1.0 + torch.erf(x / math.sqrt(2.0)))) * 0.5


def _modes_and_weights(grid: int, modes: int) -> tuple[torch.Tensor, torch.Tensor]:
    """The angles 2πkn/G (K × G) and the inverse's mode weights c_k (1, 2, …, 2, and 1 for Nyquist), float64."""
    if not 1 <= modes <= grid // 2 + 1:
        raise config_error("modes", modes, f"1 ≤ modes ≤ grid // 2 + 1 = {grid // 2 + 1}")
    n = torch.arange(grid, dtype=torch.float64)
    k = torch.arange(modes, dtype=torch.float64)
    angle = 2 * math.pi * k[:, None] * n[None, :] / grid  # (K, G)
    weight = torch.full((modes,), 2.0, dtype=torch.float64)
    weight[0] = 1.0
    if grid % 2 == 0 and modes == grid // 2 + 1:
        weight[-1] = 1.0  # the Nyquist mode appears once
    return angle, weight


def dft_bases(grid: int, modes: int) -> tuple[torch.Tensor, torch.Tensor]:
    """Forward (2K × G) and inverse (G × 2K) real-DFT bases for K modes on G points
    (forward rows [cos modes; −sin modes], inverse columns in the same order), float32."""
    angle, weight = _modes_and_weights(grid, modes)
    forward = torch.cat([torch.cos(angle), -torch.sin(angle)], dim=0)
    inverse = torch.cat([weight[None, :] * torch.cos(angle.T), -weight[None, :] * torch.sin(angle.T)], dim=1) / grid
    return forward.float(), inverse.float()


def mixing_bases(grid: int, modes: int) -> tuple[torch.Tensor, torch.Tensor]:
    """The bases of `SpectralConv1d`'s three-MatMul form, float64:

    * forward (2K × G): `dft_bases`' forward, rows [Re X̂_0 … Re X̂_K−1; Im X̂_0 … Im X̂_K−1], so that
      ``(F x).reshape(B, 2, K, W)`` holds the real parts a and the imaginary parts b of every mode;
    * inverse (G × 4K): the inverse DFT with the complex product folded in. The mixing gives, per
      part c ∈ {a, b} and mode k, c·[W_re | W_im], rows ordered (c, k, ·Re|·Im); since
      Re Ŷ = a·W_re − b·W_im and Im Ŷ = a·W_im + b·W_re, y = Σ_k c_re[g, k] Re Ŷ_k + c_im[g, k] Im Ŷ_k
      is one product with columns (c_re, c_im) per mode for the a rows and (c_im, −c_re) for the b rows."""
    angle, weight = _modes_and_weights(grid, modes)
    forward = torch.cat([torch.cos(angle), -torch.sin(angle)], dim=0)
    c_re = weight[None, :] * torch.cos(angle.T) / grid  # (G, K)
    c_im = -weight[None, :] * torch.sin(angle.T) / grid
    rows_a = torch.stack([c_re, c_im], dim=2).reshape(grid, 2 * modes)
    rows_b = torch.stack([c_im, -c_re], dim=2).reshape(grid, 2 * modes)
    return forward, torch.cat([rows_a, rows_b], dim=1)


class SpectralConv1d(nn.Module):
    """Truncated-DFT spectral convolution on a fixed grid, channels last: (B, G, W) → (B, G, W).

    Three MatMuls, no per-mode split, stack or slicing (see `mixing_bases`): ``F x`` (B, 2K, W),
    then per mode [a; b] · [W_re | W_im] (K, W, 2W), read as (B, 4K, W), then ``F⁺ ·``. Each
    complex weight is stored and read once. `nop.operators.fno_inference` exports the same products with
    the mixing as a grouped convolution."""

    def __init__(self, width: int, modes: int, grid: int) -> None:
        super().__init__()
        self.width, self.modes, self.grid = width, modes, grid
        fwd, inv = mixing_bases(grid, modes)
        self.register_buffer("forward_basis", fwd.float(), persistent=False)
        self.register_buffer("inverse_basis", inv.float(), persistent=False)
        scale = 1.0 / (width * width)
        self.weight_real = nn.Parameter(scale * torch.rand(modes, width, width))
        self.weight_imag = nn.Parameter(scale * torch.rand(modes, width, width))

    def stacked_weight(self) -> torch.Tensor:
        """(K, W, 2W): [Re | Im], each complex weight stored once."""
        return torch.cat([self.weight_real, self.weight_imag], dim=2)

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        k, w = self.modes, self.width
        coeff = torch.matmul(self.forward_basis, x).reshape(-1, 2, k, w)  # (B, a|b, K, W)
        b = coeff.shape[0]
        # One batched product per mode over every sample's a and b rows: (K, 2B, W) · (K, W, 2W).
        z = torch.matmul(coeff.permute(2, 0, 1, 3).reshape(k, 2 * b, w), self.stacked_weight())
        z = z.reshape(k, b, 2, 2 * w).permute(1, 2, 0, 3).reshape(b, 4 * k, w)  # rows (a|b, K, ·Re|·Im)
        return torch.matmul(self.inverse_basis, z)  # (B, G, W)

    def forward_fft(self, x: torch.Tensor) -> torch.Tensor:
        """The same operator with torch.fft and complex weights (reference for tests)."""
        xf = torch.fft.rfft(x.transpose(1, 2), dim=-1)[..., : self.modes]  # (B, W, K)
        wc = torch.complex(self.weight_real, self.weight_imag)  # (K, Win, Wout)
        yf = torch.einsum("bik,kio->bok", xf, wc)
        return torch.fft.irfft(yf, n=self.grid, dim=-1).transpose(1, 2)


class FNOBlock(nn.Module):
    """act(spectral(x) + pointwise(x))."""

    def __init__(self, width: int, modes: int, grid: int, activate: bool = True) -> None:
        super().__init__()
        self.spectral = SpectralConv1d(width, modes, grid)
        self.pointwise = nn.Linear(width, width)
        self.act = nn.GELU() if activate else nn.Identity()

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        return self.act(self.spectral(x) + self.pointwise(x))


class Normalizer(nn.Module):
    """Per-channel affine normalisation with stored statistics (baked into exports)."""

    def __init__(self, channels: int) -> None:
        super().__init__()
        self.register_buffer("mean", torch.zeros(channels))
        self.register_buffer("std", torch.ones(channels))

    def fit(self, data: torch.Tensor) -> None:
        flat = data.reshape(-1, data.shape[-1]).double()
        self.mean.copy_(flat.mean(0).float())
        self.std.copy_(flat.std(0).clamp_min(1e-8).float())

    def encode(self, x: torch.Tensor) -> torch.Tensor:
        return (x - self.mean) / self.std

    def decode(self, x: torch.Tensor) -> torch.Tensor:
        return x * self.std + self.mean


@dataclass
class OperatorConfig:
    """Sizes of an operator; recorded in its model card."""

    case: int = 2
    nv: int = 6  # input components (a robot's joints)
    state_dim: int = 0  # state components; 0 means a robot's 2nv
    history: int = 200  # N, inputs in the delay line
    grid: int = 200  # G, FNO grid points (the history is averaged down to G when smaller)
    horizon_points: int = 51  # H + 1 (Case 1)
    width: int = 64
    layers: int = 4
    modes: int = 16
    projection: int = 128
    head: int = 128
    delay_input: bool = False  # Case 2 under a varying delay: takes the horizon `delay` (B, 1), s
    dt: float = 0.0  # s, the step of the history rows (the delay-input mask needs it; else unused)
    extra: dict[str, Any] = field(default_factory=dict)

    def to_dict(self) -> dict[str, Any]:
        return asdict(self)

    @property
    def states(self) -> int:
        """State components n of the measurement and the prediction (2nv for a robot)."""
        return self.state_dim or 2 * self.nv


def paper_config(case: int, **overrides: Any) -> OperatorConfig:
    """The paper's sizes: P̂ width 64, 4 layers, 16 modes; M̂ width 128, 4 layers, 32 modes."""
    base = OperatorConfig(case=2) if case == 2 else OperatorConfig(case=1, width=128, modes=32)
    for key, value in overrides.items():
        setattr(base, key, value)
    return base


class _Backbone(nn.Module):
    def __init__(self, cfg: OperatorConfig, in_channels: int) -> None:
        super().__init__()
        if cfg.history % cfg.grid:
            raise config_error("grid", cfg.grid, f"a divisor of the history length N = {cfg.history}")
        self.cfg = cfg
        self.register_buffer("coordinate", torch.linspace(0.0, 1.0, cfg.grid)[None, :, None], persistent=False)
        self.lift = nn.Linear(in_channels + 1, cfg.width)
        self.blocks = nn.ModuleList(FNOBlock(cfg.width, cfg.modes, cfg.grid, activate=i < cfg.layers - 1) for i in range(cfg.layers))
        self.project = nn.Sequential(nn.Linear(cfg.width, cfg.projection), nn.GELU())

    def pool_history(self, u: torch.Tensor) -> torch.Tensor:
        """(B, N, nv) → (B, G, nv) by averaging consecutive inputs."""
        n, g = self.cfg.history, self.cfg.grid
        if g == n:
            return u
        return u.reshape(u.shape[0], g, n // g, u.shape[2]).mean(dim=2)

    def forward(self, channels: torch.Tensor) -> torch.Tensor:
        b = channels.shape[0]
        coord = self.coordinate.expand(b, -1, -1)
        h = self.lift(torch.cat([channels, coord], dim=2))
        for block in self.blocks:
            h = block(h)
        return self.project(h)  # (B, G, P)


def _interpolation_matrix(src: int, dst: int) -> torch.Tensor:
    """(dst × src) linear interpolation between uniform grids with the same end points."""
    pos = torch.linspace(0, src - 1, dst, dtype=torch.float64)
    lo = pos.floor().long().clamp(max=src - 2) if src > 1 else torch.zeros(dst, dtype=torch.long)
    frac = pos - lo
    m = torch.zeros(dst, src, dtype=torch.float64)
    if src == 1:
        m[:, 0] = 1
        return m.float()
    m[torch.arange(dst), lo] = 1 - frac
    m[torch.arange(dst), lo + 1] += frac
    return m.float()


class PredictorFNO(nn.Module):
    """Case 2, P̂: (measurement (B, n), input_history (B, N, m)) → P(0) (B, n); a robot's
    n = 2nv, m = nv, any system's its own (`OperatorConfig.state_dim`, `nv`)."""

    def __init__(self, cfg: OperatorConfig) -> None:
        super().__init__()
        self.cfg = cfg
        nv, states = cfg.nv, cfg.states
        self.norm_x = Normalizer(states)
        self.norm_u = Normalizer(nv)
        self.norm_out = Normalizer(states)  # of the change P(0) − measurement
        extra = 0
        if cfg.delay_input:
            if not cfg.dt > 0:
                raise config_error("dt", cfg.dt, "the history's step dt > 0, s (a delay-input operator masks the padding with it)")
            self.norm_d = Normalizer(1)
            # Row i of the history is a real input iff (i + ½)·dt < delay (i < L = delay/dt, robust to rounding).
            self.register_buffer("row_time", ((torch.arange(cfg.history, dtype=torch.float64) + 0.5) * cfg.dt).float(), persistent=False)
            extra = 2
        self.backbone = _Backbone(cfg, states + nv + extra)
        self.attention = nn.Linear(cfg.projection, 1)
        self.head = nn.Sequential(nn.Linear(cfg.projection, cfg.head), nn.GELU(), nn.Linear(cfg.head, states))

    def fit_normalization(self, measurement: torch.Tensor, history: torch.Tensor, *rest: torch.Tensor) -> None:
        """From the training pairs: (measurement, history, prediction), or with the delay
        input (measurement, history, delay, prediction). The padded rows count in the
        history's statistics as they are (the newest real input repeated)."""
        if self.cfg.delay_input:
            delay, prediction = rest
            self.norm_d.fit(delay)
        else:
            (prediction,) = rest
        self.norm_x.fit(measurement)
        self.norm_u.fit(history)
        self.norm_out.fit(prediction - measurement)

    def delay_mask(self, delay: torch.Tensor) -> torch.Tensor:
        """(B, 1) horizons, s → (B, G, 1): the share of real rows in each grid cell."""
        mask = (self.row_time[None, :, None] < delay[:, None, :]).to(delay.dtype)  # (B, N, 1)
        return self.backbone.pool_history(mask)

    def forward_normalized(self, measurement: torch.Tensor, history: torch.Tensor, delay: torch.Tensor | None = None) -> torch.Tensor:
        """The network's output in normalised units (what the loss sees)."""
        g = self.cfg.grid
        xn = self.norm_x.encode(measurement)
        un = self.norm_u.encode(self.backbone.pool_history(history))
        parts = [xn[:, None, :].expand(-1, g, -1), un]
        if self.cfg.delay_input:
            if delay is None:
                raise config_error("delay", None, "the horizon (B, 1), s: this P̂ takes the delay as an input")
            parts += [self.delay_mask(delay), self.norm_d.encode(delay)[:, None, :].expand(-1, g, -1)]
        channels = torch.cat(parts, dim=2)
        h = self.backbone(channels)
        weights = torch.softmax(self.attention(h), dim=1)  # (B, G, 1)
        pooled = (weights * h).sum(dim=1)
        return self.head(pooled)

    def forward(self, measurement: torch.Tensor, history: torch.Tensor, delay: torch.Tensor | None = None) -> torch.Tensor:
        return measurement + self.norm_out.decode(self.forward_normalized(measurement, history, delay))


class TrajectoryFNO(nn.Module):
    """Case 1, M̂: (measurement (B, 2nv), input_history (B, N, nv), reference (B, H+1, 3nv))
    → Z over the horizon (B, H+1, 2nv)."""

    def __init__(self, cfg: OperatorConfig) -> None:
        super().__init__()
        self.cfg = cfg
        nv = cfg.nv
        self.norm_x = Normalizer(2 * nv)
        self.norm_u = Normalizer(nv)
        self.norm_r = Normalizer(3 * nv)
        self.norm_out = Normalizer(2 * nv)  # of Z_s − measurement
        self.backbone = _Backbone(cfg, 6 * nv)
        self.register_buffer("to_grid", _interpolation_matrix(cfg.horizon_points, cfg.grid), persistent=False)
        self.register_buffer("to_horizon", _interpolation_matrix(cfg.grid, cfg.horizon_points), persistent=False)
        self.head = nn.Sequential(nn.Linear(cfg.projection, cfg.head), nn.GELU(), nn.Linear(cfg.head, 2 * nv))

    def fit_normalization(self, measurement, history, reference, horizon) -> None:
        self.norm_x.fit(measurement)
        self.norm_u.fit(history)
        self.norm_r.fit(reference)
        self.norm_out.fit(horizon - measurement[:, None, :])

    def forward_normalized(self, measurement, history, reference) -> torch.Tensor:
        g = self.cfg.grid
        xn = self.norm_x.encode(measurement)
        un = self.norm_u.encode(self.backbone.pool_history(history))
        rn = torch.matmul(self.to_grid, self.norm_r.encode(reference))  # (B, G, 3nv)
        channels = torch.cat([xn[:, None, :].expand(-1, g, -1), un, rn], dim=2)
        h = self.backbone(channels)  # (B, G, P)
        h = torch.matmul(self.to_horizon, h)  # (B, H+1, P)
        return self.head(h)

    def forward(self, measurement, history, reference) -> torch.Tensor:
        return measurement[:, None, :] + self.norm_out.decode(self.forward_normalized(measurement, history, reference))


def build(cfg: OperatorConfig) -> nn.Module:
    if cfg.case == 2:
        return PredictorFNO(cfg)
    if cfg.case == 1:
        return TrajectoryFNO(cfg)
    raise config_error("case", cfg.case, "1 or 2")
