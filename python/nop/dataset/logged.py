"""Training pairs from a logged closed loop: the states a loop really visited, each labelled
with the state the plant really reached one delay later.

A run of the loop (`nop.simulate`, or a real robot's log with the same arrays) records
at every step k the true state X(t_k), the commanded input u_k and, under a constant
delay of N steps, the input that reached the plant, ``u_applied[k] = u_cmd[k − N]``.
At step k the delay line holds ``u_cmd[k − N : k]`` (the inputs the plant receives
at steps k … k + N − 1, oldest first), and the plant's true future is X(t_{k+N}).
So every step k ≥ N with k + N inside the run is a Case 2 pair

    measurement = X(t_k) + noise,  input_history = u_cmd[k − N : k],  prediction = X(t_{k+N}),

labelled by the plant itself: no model, no integration, the same labels
``nop.rollouts(robot=plant, model_robot=...)`` gives (the plant's true future), but at
the states *this* loop visits. That is what DAgger aggregates (`nop.train.dagger`).

The pairs have no Case 1 labels (the flow under the controller over the horizon is not
what the logged loop did): their ``horizon`` and ``reference`` arrays have zero points,
and such a dataset trains Case 2 only.
"""

from __future__ import annotations

from typing import Any

import numpy as np

from nop.dataset.format import Dataset
from nop.errors import config_error


def pairs_from_run(
    run: Any,
    *,
    stride: int,
    noise_std: tuple[float, float],
    seed: int,
    rollout: int,
    metadata: dict[str, Any],
) -> Dataset:
    """The Case 2 pairs of one logged run (module doc): steps k = N, N + stride, … with
    k + N < K, the measurement X(t_k) plus Gaussian noise of σ = `noise_std` (q, q̇ components;
    rad, rad/s) drawn from `seed`, the delay line ``u_cmd[k − N : k]`` and the label X(t_{k+N}).

    `run` has the arrays of `nop.SimResult` (``x`` (K, 2nv), ``u_cmd`` (K, nv), ``t`` (K,)),
    ``delay_steps`` N and ``horizon_steps`` (empty for a constant delay). `rollout` is stored
    as the pairs' rollout index, `metadata` as the dataset's. A varying delay, a stride < 1
    or a run shorter than 2N + 1 steps is a `ConfigError`."""
    if isinstance(stride, bool) or not isinstance(stride, (int, np.integer)) or stride < 1:
        raise config_error("stride", stride, "a positive number of steps between pairs")
    if len(getattr(run, "horizon_steps", ())) > 0:
        raise config_error("delay_variation", "varying", "a constant delay: a logged run's pairs are labelled N steps ahead, N fixed")
    x, u, t = np.asarray(run.x, dtype=np.float64), np.asarray(run.u_cmd, dtype=np.float64), np.asarray(run.t, dtype=np.float64)
    big_n, steps = int(run.delay_steps), x.shape[0]
    if big_n < 1 or steps < 2 * big_n + 1:
        raise config_error("run", f"{steps} steps", f"at least 2N + 1 = {2 * big_n + 1} steps (N = {big_n}) to hold one pair")
    nv = u.shape[1]
    if x.shape != (steps, 2 * nv) or u.shape[0] != steps or t.shape != (steps,):
        raise config_error("run", f"x {x.shape}, u_cmd {u.shape}, t {t.shape}", f"({steps}, 2nv), ({steps}, nv), ({steps},)")
    ks = np.arange(big_n, steps - big_n, stride)
    sigma = np.concatenate([np.full(nv, float(noise_std[0])), np.full(nv, float(noise_std[1]))])
    noise = np.random.default_rng(seed).standard_normal((ks.size, 2 * nv)) * sigma
    history = np.stack([u[k - big_n : k] for k in ks]) if ks.size else np.zeros((0, big_n, nv))
    return Dataset(
        measurement=x[ks] + noise,
        input_history=history,
        prediction=x[ks + big_n].copy(),
        horizon=np.zeros((ks.size, 0, 2 * nv)),
        reference=np.zeros((ks.size, 0, 3 * nv)),
        time=t[ks].copy(),
        rollout=np.full(ks.size, rollout, dtype=np.uint32),
        metadata=metadata,
    )


def case2_only(ds: Dataset, metadata: dict[str, Any]) -> Dataset:
    """`ds` without its Case 1 labels (zero horizon points), to be aggregated with logged pairs."""
    pairs = len(ds)
    return Dataset(
        measurement=np.asarray(ds.measurement, dtype=np.float64),
        input_history=np.asarray(ds.input_history, dtype=np.float64),
        prediction=np.asarray(ds.prediction, dtype=np.float64),
        horizon=np.zeros((pairs, 0, ds.measurement.shape[1])),
        reference=np.zeros((pairs, 0, 3 * ds.nv)),
        time=np.asarray(ds.time),
        rollout=np.asarray(ds.rollout, dtype=np.uint32),
        metadata=metadata,
    )
