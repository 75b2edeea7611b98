"""The inference form of a trained FNO: the same function, folded into the fewest
MatMuls, for ONNX export (`nop.operators.export.export_onnx` exports this form).

The training modules (`nop.operators.fno.PredictorFNO`, `TrajectoryFNO`) keep every step
separate so that the normalisers can be fitted and every parameter trained. At
batch 1 an ONNX Runtime node costs about as much as a small MatMul, so the
export folds, in float64 and then rounds once to float32:

* the input normalisers, the history pooling and the grid coordinate into the
  lifting layer: ``u`` (B, N, nv) is viewed as (B, G, (N/G)·nv) (G rows of N/G
  consecutive inputs) and lifted by one MatMul whose weight repeats the lift's
  history columns N/G times, divided by N/G and by the inputs' std; the
  measurement, tiled over the grid in training, is lifted once (B, 1, W) and
  broadcast; every constant (means, the coordinate column, the bias) is one
  (G, W) table;
* Case 1's reference resampling onto the grid, then its lift, as two MatMuls;
* the output normaliser into the last layer of the head, and the residual
  ``measurement +`` as a broadcast Add;
* the attention logit's bias is dropped (a softmax is invariant to it);
* a delay-input P̂'s two extra channels: the mask (row times against the
  ``delay`` input, a Less, pooled when G < N_max) and the horizon's
  normaliser, folded into one (1, W) row each and the constant table.

Every spectral layer is `SpectralConv1d`'s three-MatMul form (no per-mode
split, stack or transpose) with its [Re | Im] weights stored stacked. Reshapes
name every axis but the batch (``-1``), so the graph carries no shape plumbing.
The cost of this form, counted per evaluation, is `nop.operators.cost.operator_cost`."""

from __future__ import annotations

import torch
from torch import nn

from nop.errors import config_error
from nop.operators.deeponet import FoldedDeepONet, PredictorDeepONet
from nop.operators.fno import PredictorFNO, TrajectoryFNO, mixing_bases
from nop.operators.fno import gelu as gelu


def _f32(x: torch.Tensor) -> torch.Tensor:
    return x.detach().to(torch.float32).contiguous()


class _FoldedBlock(nn.Module):
    """One FNO block: act(F⁺ · mix(F h) + h W_p + b_p), channels last.

    The mode mixing is a grouped 1×1 convolution, one group per mode, on an image of
    height 2 (the parts a and b of `mixing_bases`) and K·W channels: ONNX Runtime runs it
    in its blocked NCHWc layout, about twice as fast at batch 1 as a batched MatMul (which
    repacks every mode's weights on each call). The coefficients (B, 2, K·W) are that image
    channels last, and the conv's output is read back channels last: the two transposes
    are ones ONNX Runtime folds into the conv's layout reorders."""

    def __init__(self, block) -> None:
        super().__init__()
        s = block.spectral
        self.modes, self.width = k, w = s.modes, s.width
        # Output channel (mode, ·Re|·Im, out), input channel `in`: the stacked (K, W, 2W) weight transposed.
        self.register_buffer("mixing", _f32(s.stacked_weight().permute(0, 2, 1).reshape(k * 2 * w, w, 1, 1)))
        self.register_buffer("pointwise", _f32(block.pointwise.weight.T))  # (W, W)
        self.register_buffer("bias", _f32(block.pointwise.bias))
        self.activate = not isinstance(block.act, nn.Identity)

    def forward(self, h: torch.Tensor, forward_basis: torch.Tensor, inverse_basis: torch.Tensor) -> torch.Tensor:
        k, w = self.modes, self.width
        image = torch.matmul(forward_basis, h).reshape(-1, 2, 1, k * w).permute(0, 3, 1, 2)  # NHWC → NCHW
        z = nn.functional.conv2d(image, self.mixing, groups=k)  # (B, (mode, ·Re|·Im, out), a|b, 1)
        z = z.permute(0, 2, 3, 1).reshape(-1, 4 * k, w)  # rows (a|b, mode, ·Re|·Im), columns out
        y = (torch.matmul(inverse_basis, z) + torch.matmul(h, self.pointwise)) + self.bias
        return gelu(y) if self.activate else y


class _FoldedBackbone(nn.Module):
    """Lift (normalisers, pooling, coordinate folded), blocks, projection: → (B, G, P)."""

    def __init__(self, model, reference: bool) -> None:
        super().__init__()
        cfg = model.cfg
        nv, g, n = cfg.nv, cfg.grid, cfg.history
        self.grid, self.per_row = g, (n // g) * nv
        lift = model.backbone.lift
        wl = lift.weight.detach().double().T  # (channels + 1, W): rows [x (states), u (nv), (r (3nv)), coordinate]
        mx, sx = model.norm_x.mean.double(), model.norm_x.std.double()
        mu, su = model.norm_u.mean.double(), model.norm_u.std.double()
        states = cfg.states  # 2nv for a robot, a system's own state size otherwise
        wx, wu = wl[:states], wl[states : states + nv]
        coord = model.backbone.coordinate.reshape(-1).double()
        constant = coord[:, None] * wl[-1][None, :] + lift.bias.detach().double()
        constant = constant - (mx / sx) @ wx - (mu / su) @ wu
        self.delay_input = bool(getattr(cfg, "delay_input", False))
        if self.delay_input:
            # Channels after the history: the mask, then the z-scored horizon (`PredictorFNO`'s order).
            wm, wd = wl[states + nv], wl[states + nv + 1]
            md, sd = model.norm_d.mean.double(), model.norm_d.std.double()
            constant = constant - (md / sd) * wd[None, :]
            self.pool = n // g
            self.register_buffer("row_time", _f32(model.row_time.reshape(1, n, 1)))
            self.register_buffer("lift_mask", _f32(wm[None, :]))  # (1, W)
            self.register_buffer("lift_delay", _f32(wd[None, :] / sd))  # (1, W)
        self.register_buffer("lift_measurement", _f32(wx / sx[:, None]))  # (2nv, W)
        self.register_buffer("lift_history", _f32((wu / (su[:, None] * (n // g))).repeat(n // g, 1)))  # ((N/G)·nv, W)
        if reference:
            mr, sr = model.norm_r.mean.double(), model.norm_r.std.double()
            wr = wl[states + nv : states + 4 * nv]
            to_grid = model.to_grid.double()
            constant = constant - to_grid.sum(1)[:, None] * ((mr / sr) @ wr)[None, :]
            self.register_buffer("to_grid", _f32(to_grid))  # (G, H+1)
            self.register_buffer("lift_reference", _f32(wr / sr[:, None]))  # (3nv, W)
        self.register_buffer("lift_constant", _f32(constant))  # (G, W)
        fwd, inv = mixing_bases(g, cfg.modes)  # the same for every layer: stored once
        self.register_buffer("forward_basis", _f32(fwd))
        self.register_buffer("inverse_basis", _f32(inv))
        self.blocks = nn.ModuleList(_FoldedBlock(b) for b in model.backbone.blocks)
        proj = model.backbone.project[0]
        self.register_buffer("project", _f32(proj.weight.T))
        self.register_buffer("project_bias", _f32(proj.bias))

    def forward(
        self, measurement_row: torch.Tensor, history: torch.Tensor, reference: torch.Tensor | None = None, delay: torch.Tensor | None = None
    ) -> torch.Tensor:
        h = torch.matmul(history.reshape(-1, self.grid, self.per_row), self.lift_history)
        h = h + (torch.matmul(measurement_row, self.lift_measurement) + self.lift_constant)
        if reference is not None:
            h = h + torch.matmul(torch.matmul(self.to_grid, reference), self.lift_reference)
        if delay is not None:
            d = delay.reshape(-1, 1, 1)
            mask = (self.row_time < d).to(h.dtype)  # (B, N, 1)
            if self.pool > 1:
                mask = mask.reshape(-1, self.grid, self.pool).mean(dim=2, keepdim=True)
            h = h + (torch.matmul(mask, self.lift_mask) + torch.matmul(d, self.lift_delay))
        for block in self.blocks:
            h = block(h, self.forward_basis, self.inverse_basis)
        return gelu(torch.matmul(h, self.project) + self.project_bias)


class _FoldedHead(nn.Module):
    """Linear, GELU, Linear with the output normaliser folded into the last layer."""

    def __init__(self, head, norm_out) -> None:
        super().__init__()
        std, mean = norm_out.std.double(), norm_out.mean.double()
        self.register_buffer("w1", _f32(head[0].weight.T))
        self.register_buffer("b1", _f32(head[0].bias))
        self.register_buffer("w2", _f32(head[2].weight.detach().double().T * std[None, :]))
        self.register_buffer("b2", _f32(head[2].bias.detach().double() * std + mean))

    def forward(self, h: torch.Tensor) -> torch.Tensor:
        return torch.matmul(gelu(torch.matmul(h, self.w1) + self.b1), self.w2) + self.b2


class FoldedPredictor(nn.Module):
    """The inference form of a `PredictorFNO` (P̂): same inputs, same output."""

    def __init__(self, model: PredictorFNO) -> None:
        super().__init__()
        self.cfg = model.cfg
        self.backbone = _FoldedBackbone(model, reference=False)
        self.register_buffer("attention", _f32(model.attention.weight.T))  # (P, 1); its bias cancels in the softmax
        self.head = _FoldedHead(model.head, model.norm_out)

    def forward(self, measurement: torch.Tensor, history: torch.Tensor, delay: torch.Tensor | None = None) -> torch.Tensor:
        x = measurement.unsqueeze(1)  # (B, 1, 2nv)
        h = self.backbone(x, history, delay=delay)  # (B, G, P)
        weights = torch.softmax(torch.matmul(h, self.attention).reshape(-1, 1, self.cfg.grid), dim=2)  # (B, 1, G)
        pooled = torch.matmul(weights, h)  # (B, 1, P)
        return (x + self.head(pooled)).reshape(-1, self.cfg.states)


class FoldedTrajectory(nn.Module):
    """The inference form of a `TrajectoryFNO` (M̂): same inputs, same output."""

    def __init__(self, model: TrajectoryFNO) -> None:
        super().__init__()
        self.cfg = model.cfg
        self.backbone = _FoldedBackbone(model, reference=True)
        self.register_buffer("to_horizon", _f32(model.to_horizon))  # (H+1, G)
        self.head = _FoldedHead(model.head, model.norm_out)

    def forward(self, measurement: torch.Tensor, history: torch.Tensor, reference: torch.Tensor) -> torch.Tensor:
        x = measurement.unsqueeze(1)  # (B, 1, 2nv)
        h = self.backbone(x, history, reference)  # (B, G, P)
        return x + self.head(torch.matmul(self.to_horizon, h))  # (B, H+1, 2nv)


def has_folded_form(model: nn.Module) -> bool:
    """Whether `fold` knows `model`'s family (`export_onnx` exports other modules as they are)."""
    return isinstance(model, (PredictorFNO, TrajectoryFNO, PredictorDeepONet))


def fold(model: nn.Module) -> nn.Module:
    """The inference form of a trained `PredictorFNO`, `TrajectoryFNO` or
    `nop.operators.deeponet.PredictorDeepONet` (on CPU, float32)."""
    model = model.cpu().float().eval()
    if isinstance(model, PredictorDeepONet):
        return FoldedDeepONet(model).eval()
    if isinstance(model, PredictorFNO):
        return FoldedPredictor(model).eval()
    if isinstance(model, TrajectoryFNO):
        return FoldedTrajectory(model).eval()
    raise config_error("model", type(model).__name__, "a PredictorFNO, TrajectoryFNO or PredictorDeepONet")
