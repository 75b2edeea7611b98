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


def save(fig, stem: str | os.PathLike[str]) -> list[Path]:
    """Write `stem`.png and `stem`.pdf atomically (`nop.config.atomic_write_bytes`)."""
    import io

    from nop.config import atomic_write_bytes

    stem = Path(stem)
    written = []
    for ext in ("png", "pdf"):
        final = stem.with_suffix(f".{ext}")
        buf = io.BytesIO()
        fig.savefig(buf, format=ext, dpi=150)
        atomic_write_bytes(final, buf.getvalue())
        written.append(final)
    return written
