"""The paper's four panels for one or more closed-loop results (matplotlib).

fig = nop.studies.plots.figure({"Numerical": r1, "Case 2": r2})
nop.studies.plots.save(fig, "out/figure")        # out/figure.png and out/figure.pdf
"""

from __future__ import annotations

import os
from collections.abc import Mapping, Sequence
from pathlib import Path

import numpy as np

from nop.simulation import SimResult

_STYLES = [("tab:green", ":", "o"), ("tab:blue", "-", "^"), ("tab:orange", "--", "s"), ("tab:red", "-.", "D"), ("tab:purple", "-", "v")]


def _as_mapping(results: SimResult | Sequence[SimResult] | Mapping[str, SimResult]) -> dict[str, SimResult]:
    if isinstance(results, SimResult):
        return {results.predictor: results}
    if isinstance(results, Mapping):
        return dict(results)
    return {
        f"{r.predictor} ({i})" if [s.predictor for s in results].count(r.predictor) > 1 else r.predictor: r for i, r in enumerate(results)
    }


def moving_average(x: np.ndarray, window: int) -> np.ndarray:
    """Centred moving average over `window` samples (shrinking at the ends)."""
    if window <= 1 or x.size == 0:
        return x
    c = np.concatenate([[0.0], np.cumsum(x)])
    half = window // 2
    lo = np.clip(np.arange(x.size) - half, 0, x.size)
    hi = np.clip(np.arange(x.size) + window - half, 0, x.size)
    return (c[hi] - c[lo]) / (hi - lo)


def figure(results, joint: int | None = None, tracking_window: float = 10.0, prediction_window: float = 1.0, smoothing: float = 0.25):
    """The paper's four panels:

    (a) tracking of one joint against the desired trajectory; `joint` is a 0-based
        index, default the last joint (nv − 1), which the paper plots (its code's
        `tracking_joint_idx = nq − 1`, captioned "joint 5" counting from 0);
    (b) the measurement schedules;
    (c) the state tracking error |X − X_d| over q and q̇, as a centred moving
        average over `smoothing` seconds (the paper's 0.25 s; 0 for the raw error);
        near the ends the window is cut to the samples that exist, so the first
        and last 0.125 s average over fewer samples;
    (d) the paper's prediction error ‖Ẑ_q(t) − q(t + D)‖ over the joint positions,
        as its code computes it, over the first `prediction_window` seconds."""
    import matplotlib

    matplotlib.use("Agg", force=False)
    import matplotlib.pyplot as plt

    runs = _as_mapping(results)
    fig, axes = plt.subplots(2, 2, figsize=(11, 5.8), constrained_layout=True)
    (ax_a, ax_b), (ax_c, ax_d) = axes
    first = next(iter(runs.values()))
    nv = first.u_cmd.shape[1]
    joint = nv - 1 if joint is None else int(joint)
    k_track = first.t <= tracking_window
    ax_a.plot(first.t[k_track], first.x_des[k_track, joint], "k-.", label="Desired")
    for i, (name, r) in enumerate(runs.items()):
        color, ls, marker = _STYLES[i % len(_STYLES)]
        k = r.t <= tracking_window
        ax_a.plot(r.t[k], r.x[k, joint], color=color, ls=ls, label=name)
        window = int(round(smoothing / r.config.dt)) if smoothing > 0 else 1
        ax_c.plot(r.t[k], moving_average(r.tracking_error, window)[k], color=color, ls=ls, label=name)
        err = r.position_prediction_error
        kp = r.t[: err.size] <= prediction_window
        ax_d.plot(r.t[: err.size][kp], err[kp], color=color, ls=ls, label=name)
        s = r.sample_times[r.sample_times <= prediction_window]
        ax_b.plot(s, np.full(s.size, -i), marker=marker, ls="none", color=color, mfc="none")
        d = r.dropped_times[r.dropped_times <= prediction_window]
        if d.size:
            ax_b.plot(d, np.full(d.size, -i), marker="x", ls="none", color="gray")
        ax_b.axhline(-i, color="lightgray", lw=1, zorder=0)
    ax_b.set_yticks([-i for i in range(len(runs))], list(runs))
    ax_b.set_ylim(-len(runs) + 0.5, 0.5)
    ax_a.set(title=f"(a) Joint {joint} tracking (0-based: joint {joint + 1} of {nv})", ylabel="Angle [rad]", xlim=(0, tracking_window))
    ax_b.set(title="(b) Measurement schedule", xlim=(0, prediction_window))
    ax_c.set(
        title="(c) State tracking error" + (f" ({smoothing:g} s centred moving average)" if smoothing > 0 else ""),
        xlabel="Time [s]",
        ylabel=r"$|X(t) - X_{des}(t)|$",
        xlim=(0, tracking_window),
    )
    ax_d.set(
        title="(d) Prediction error, joint positions", xlabel="Time [s]", ylabel=r"$\|\hat Z_q(t) - q(t+D)\|$", xlim=(0, prediction_window)
    )
    for ax in axes.flat:
        ax.grid(alpha=0.3)
    ax_a.legend(loc="lower right", fontsize=8)
    return fig


SOURCE_KEY = "Source"
"""The PNG text field of a results figure that names its data: ``sha256:<digest>`` of the JSON
it was drawn from (`source_digest`), so a test can tell a figure older than its data."""


def source_digest(data: bytes) -> str:
    """``sha256:<hex>`` of the JSON bytes a figure is drawn from."""
    import hashlib

    return "sha256:" + hashlib.sha256(data).hexdigest()


def figure_source(png: str | os.PathLike[str]) -> str | None:
    """The `SOURCE_KEY` a PNG written by `save` records (None when it has none)."""
    from PIL import Image

    with Image.open(png) as im:
        return im.text.get(SOURCE_KEY) if hasattr(im, "text") else None


def save(fig, stem: str | os.PathLike[str], source: bytes | None = None, formats: tuple[str, ...] = ("png", "pdf")) -> list[Path]:
    """Write `stem`.png and `stem`.pdf atomically (`nop.config.atomic_write_bytes`); with
    `source` (the JSON bytes the figure is drawn from) the PNG records its digest
    (`SOURCE_KEY`)."""
    import io

    from nop.config import atomic_write_bytes

    stem = Path(stem)
    written = []
    for ext in formats:
        final = stem.with_suffix(f".{ext}")
        buf = io.BytesIO()
        metadata = {SOURCE_KEY: source_digest(source)} if (source is not None and ext == "png") else None
        fig.savefig(buf, format=ext, dpi=150, metadata=metadata)
        atomic_write_bytes(final, buf.getvalue())
        written.append(final)
    return written


def place_labels(ax, points: list[tuple[float, float, str]], fontsize: float = 7) -> None:
    """Annotate each (x, y, text) of `ax` (data coordinates, after its scales and limits are
    set) at the first of a few offsets around its point whose box lies inside the axes and
    overlaps no label placed before it and no other point: neighbours' labels never sit on one
    another (when no offset is clear, the first inside the axes)."""
    fig = ax.figure
    fig.canvas.draw()
    renderer = fig.canvas.get_renderer()
    marks = [ax.transData.transform((x, y)) for x, y, _ in points]
    placed: list[tuple[float, float, float, float]] = []
    offsets = [(5, 4), (5, -11), (-5, 4), (-5, -11), (5, 14), (5, -21), (-5, 14), (-5, -21), (5, 24), (5, -31)]
    scale = fig.dpi / 72.0

    def box(i: int, dx: float, dy: float, w: float, h: float) -> tuple[float, float, float, float]:
        px, py = marks[i]
        x0 = px + dx * scale if dx >= 0 else px + dx * scale - w
        y0 = py + dy * scale
        return (x0, y0, x0 + w, y0 + h)

    frame = ax.get_window_extent(renderer)

    def inside(b: tuple[float, float, float, float]) -> bool:
        return frame.x0 <= b[0] and b[2] <= frame.x1 and frame.y0 <= b[1] and b[3] <= frame.y1

    def clear(b: tuple[float, float, float, float], own: int) -> bool:
        if not inside(b):
            return False
        if any(not (b[2] < o[0] or o[2] < b[0] or b[3] < o[1] or o[3] < b[1]) for o in placed):
            return False
        return all(not (b[0] - 3 <= mx <= b[2] + 3 and b[1] - 3 <= my <= b[3] + 3) for j, (mx, my) in enumerate(marks) if j != own)

    for i, (x, y, text) in enumerate(points):
        probe = ax.annotate(text, (x, y), fontsize=fontsize)
        extent = probe.get_window_extent(renderer)
        probe.remove()
        w, h = extent.width, extent.height
        choice = next(
            (o for o in offsets if clear(box(i, *o, w, h), i)),
            next((o for o in offsets if inside(box(i, *o, w, h))), offsets[0]),
        )
        placed.append(box(i, *choice, w, h))
        ax.annotate(text, (x, y), textcoords="offset points", xytext=choice, fontsize=fontsize, ha="left" if choice[0] >= 0 else "right")
