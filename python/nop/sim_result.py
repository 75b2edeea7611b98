"""`SimResult`, the record of one closed-loop run (nop's own loop, `nop.simulation`, or MuJoCo's,
`nop.adapters.mujoco_plant`), and what every loop records beside it: `describe_robot`, and a given
reference as arrays (`reference_arrays`)."""

from __future__ import annotations

import json
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from nop import _core
from nop.config import Config

Robot = _core.Robot
Sampling = _core.Sampling


@dataclass
class SimResult:
    """One closed-loop run. Arrays have K = duration/dt rows, row k at t_k = k·dt;
    states are [q, q̇] (2nv columns), inputs nv columns."""

    t: np.ndarray
    x: np.ndarray
    x_meas: np.ndarray
    z: np.ndarray
    x_des: np.ndarray
    u_cmd: np.ndarray
    u_applied: np.ndarray
    sample_times: np.ndarray
    dropped_times: np.ndarray
    predictor_seconds: np.ndarray
    tracking_error: np.ndarray
    position_prediction_error: np.ndarray
    state_prediction_error: np.ndarray
    predictor: str
    notes: list[str]
    delay_steps: int
    horizon_steps: np.ndarray
    """With a time-varying delay (`Config.delay_variation`), the prediction horizon σ_k − k
    of each row in steps: Ẑ(t_k) predicts X(t_k + horizon_steps[k]·dt); with ``delay_range``,
    the estimate's whole steps at row k (the longest per input), the horizon the prediction
    errors are taken at; empty for a constant, told delay (horizon `delay_steps`)."""
    config: Config
    sampling: Sampling
    seed: int
    metadata: dict[str, Any] = field(default_factory=dict)
    predictor_stats: dict[str, float] = field(default_factory=dict)
    """Counts and figures from the predictor, by name: for a guarded one ("case2+guard")
    guard_samples, guard_fallbacks (samples the exact numerical predictor replaced the
    neural one), guard_threshold, guard_check_steps, guard_max_disagreement,
    guard_outside_envelope (1 when the reference is outside the model card's envelope)."""
    predictor_series: dict[str, np.ndarray] = field(default_factory=dict)
    """Per-sample series from the predictor: for a guarded one guard_disagreement, the max-norm
    difference between the neural and the coarse numerical prediction (rad, rad/s)."""
    adaptation: dict[str, Any] | None = None
    """With ``adapt=``: the online estimates. ``names`` (P parameters: ``link.m``,
    ``link.mcx`` … ``link.Izz`` in Pinocchio's order, then ``joint.damping``), ``nominal``
    (P), ``t`` (S measurement times, s), ``estimates`` (S × P, nominal + change after
    each), ``standard_errors`` (P, at the end), the counts ``updates``, ``rejected``,
    ``projected``, ``skipped`` and the ``options``."""
    delay_estimate: dict[str, Any] | None = None
    """With ``delay_range=``: the delay's estimate at each measurement. ``t`` (S), ``estimates``
    and ``standard_errors`` (S, G) in s (G = 1, or one per input with ``per_input``), ``truth``
    (S, G: the plant's delay then), the counts ``updates``, ``skipped``, ``changes`` and the
    ``options``."""
    joint_names: list[str] = field(default_factory=list)
    """The robot's joints in coordinate order: column j of q, q̇ and the inputs is joint_names[j]
    (Pinocchio's order; state columns are [q in this order, q̇ in this order])."""

    def metrics(self, skip: float = 0.0, until: float | None = None) -> dict[str, float]:
        """Errors over t in [skip, until) (until: the end of the run by default), plus the
        median and p99 predictor latency in ms over the whole run:

        - tracking error |X(t) − X_d(t)| over q and q̇ (the paper's panel c);
        - position prediction error ‖Ẑ_q(t) − q(t + D)‖ over the joint positions only:
          the paper's prediction error, as its evaluation code computes panel d;
        - state prediction error ‖Ẑ(t) − X(t + D)‖ over q and q̇ (what panel d's label says).

        The prediction errors exist for t ≤ duration − D (the last D seconds have no future);
        with a time-varying delay they compare Ẑ(t_k) with X at the arrival time of the
        input commanded at t_k (`horizon_steps`)."""
        k0 = int(round(skip / self.config.dt))
        k1 = None if until is None else int(round(until / self.config.dt))
        track = self.tracking_error[k0:k1]
        pos, state = self.position_prediction_error[k0:k1], self.state_prediction_error[k0:k1]
        rms = lambda a: float(np.sqrt(np.mean(a**2))) if a.size else float("nan")  # noqa: E731
        peak = lambda a: float(a.max()) if a.size else float("nan")  # noqa: E731
        lat = self.predictor_seconds * 1e3
        return {
            "rms_tracking_error": rms(track),
            "max_tracking_error": peak(track),
            "rms_position_prediction_error": rms(pos),
            "max_position_prediction_error": peak(pos),
            "rms_state_prediction_error": rms(state),
            "max_state_prediction_error": peak(state),
            "predictor_median_ms": float(np.median(lat)) if lat.size else float("nan"),
            "predictor_p99_ms": float(np.percentile(lat, 99)) if lat.size else float("nan"),
            "samples": int(self.sample_times.size),
        }

    def __repr__(self) -> str:
        m = self.metrics()
        return (
            f"SimResult(predictor={self.predictor!r}, K={self.t.size}, samples={self.sample_times.size}, "
            f"rms_tracking_error={m['rms_tracking_error']:.4g}, rms_position_prediction_error={m['rms_position_prediction_error']:.4g})"
        )


def describe_robot(robot: Robot) -> dict[str, Any]:
    """Name, joints in coordinate order, the hash of its dynamics parameters, where its
    description came from and the changes from it (recorded in artefacts)."""
    return {
        "name": robot.name,
        "nv": robot.nv,
        "joint_names": list(robot.joint_names),
        "dynamics_hash": robot.dynamics_hash,
        "source": robot.source,
        "modifications": [json.loads(m) for m in robot.modifications],
        # The joints held fixed (Robot.from_urdf(locked_joints=)), only where there are any.
        **({"locked_joints": dict(robot.locked_joints)} if robot.locked_joints else {}),
        # The joints that follow another (URDF <mimic>), no coordinates, only where there are any.
        **({"mimic_joints": robot.mimic_joints} if robot.mimic_joints else {}),
    }


def reference_arrays(reference: Any, dt: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """A given reference as (q_d, q̇_d, q̈_d), each (rows, nv): the missing derivatives by
    finite differences at `dt`; a shape that is none of these is a `nop.ShapeError`."""
    from nop.errors import shape_error

    parts = list(reference) if isinstance(reference, tuple) else [reference]
    if not 1 <= len(parts) <= 3:
        raise shape_error("reference", "q_d, or (q_d, q̇_d) or (q_d, q̇_d, q̈_d)", f"a tuple of {len(parts)} arrays")
    try:
        parts = [np.asarray(r, dtype=np.float64) for r in parts]
    except (TypeError, ValueError) as e:
        raise shape_error("reference", "real arrays", f"{e}") from e
    for name, part in zip(("q_d", "q̇_d", "q̈_d"), parts):
        if part.ndim != 2 or part.shape[0] < 2:
            raise shape_error(f"reference {name}", "(rows, nv): one row per step dt", str(part.shape))
    q = parts[0]
    v = parts[1] if len(parts) > 1 else np.gradient(q, dt, axis=0)
    a = parts[2] if len(parts) > 2 else np.gradient(v, dt, axis=0)
    return q, v, a
