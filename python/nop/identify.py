"""Identify a wrong model from data: least squares on the joint-torque regressor.

The dynamics are linear in the inertial parameters, ``Y(q, q̇, q̈) θ = τ``
(`Robot.joint_torque_regressor`, Pinocchio's convention, `Robot.inertial_parameters`).
A payload, a tool or a wrong link changes the ten parameters of a few bodies; given
torques and states of the real robot, the change Δθ of those bodies solves

    Y_B(q, q̇, q̈) Δθ_B = τ − rnea_nominal(q, q̇, q̈)

in the least-squares sense, stacked over the samples. ``identify`` returns the
estimate, the model with it (`Robot.with_inertial_parameters`, whose physical
consistency check refuses an estimate that is not a rigid body: never projected
silently) and the figures that say how far to trust it (the residual and the
condition number of the stacked regressor: a poorly exciting trajectory gives a
large one).

    plant_run = nop.simulate(robot=plant, model_robot=nominal, ...)   # or your robot's log
    q, v, a, tau = nop.identify.samples_from_run(plant_run)
    fit = nop.identify.identify(nominal, q, v, a, tau)               # the last body by default
    nop.simulate(robot=plant, model_robot=fit.robot)                  # the identified model in the loop

From a robot's log without accelerations, the momentum balance (`identify_log`,
`identify_run`; ``nop identify LOG.npz`` from the shell). **The log format** (``save_log``
writes it, ``load_log`` reads and checks it), one ``.npz`` of:

=================  ==========  ====================================================
array              shape       meaning
=================  ==========  ====================================================
``sample_times``   (S,)        when each measurement was taken, s, on the dt grid
``measurements``   (S, 2nv)    the measured [q, q̇] at those times (noisy is fine)
``applied``        (K, nv)     the input the plant received at every tick from t = 0
``commanded``      (K, nv)     optional: the input sent at every tick from t = 0 (it
                               reaches the plant D later); with it, the delay can be
                               estimated (``nop identify LOG --delay-range LO HI``) or
                               given (``--delay S``) and ``applied`` may be left out
``dt``             ()          the control step, s
``metadata``       () string   JSON: the config, the robot record, who wrote it
=================  ==========  ====================================================

``metadata`` is optional (without it the loop's defaults at ``dt`` are assumed); when
present it is a JSON object whose ``config``, if any, is the loop's `nop.Config` as a
JSON object with the log's ``dt``. A file that is not such a log (truncated or damaged, a
single ``.npy`` array, an array missing or not real numbers, a vector or text ``dt``, a
``metadata`` that is a list) is a ``NopIOError`` naming the file and the array or field;
``nop identify`` prints it as one line and exits with status 2.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from nop import _core
from nop.errors import config_error, shape_error

PARAMETERS_PER_BODY = 10


@dataclass
class Identification:
    """An identified model and how far to trust it."""

    robot: _core.Robot
    """The nominal robot with the identified bodies' parameters replaced."""
    bodies: list[int]
    """The bodies (coordinate indices) whose parameters were estimated."""
    links: list[str]
    delta: np.ndarray
    """Δθ of those bodies, (10·len(bodies),), Pinocchio's parameter order."""
    theta: np.ndarray
    """The whole parameter vector of `robot`, (10nv,)."""
    residual_rms: float
    """RMS of τ − Y θ over the samples after the fit, N·m."""
    nominal_residual_rms: float
    """The same for the nominal model, N·m."""
    condition: float
    """Condition number of the stacked regressor of the estimated bodies (large: poorly excited)."""
    samples: int
    notes: list[str] = field(default_factory=list)

    def to_dict(self) -> dict[str, Any]:
        return {
            "bodies": self.bodies,
            "links": self.links,
            "delta": self.delta.tolist(),
            "residual_rms": self.residual_rms,
            "nominal_residual_rms": self.nominal_residual_rms,
            "condition": self.condition,
            "samples": self.samples,
            "dynamics_hash": self.robot.dynamics_hash,
            "notes": self.notes,
        }


def _rows(x: Any, what: str, nv: int) -> np.ndarray:
    a = np.asarray(x, dtype=np.float64)
    if a.ndim != 2 or a.shape[1] != nv:
        raise shape_error(what, f"(N, {nv})", str(a.shape))
    if not np.all(np.isfinite(a)):
        raise config_error(what, "non-finite values", "finite samples")
    return a


def identify(
    robot: _core.Robot,
    q: Any,
    v: Any,
    a: Any,
    tau: Any,
    bodies: list[int] | None = None,
    require_physical: bool = True,
) -> Identification:
    """Least-squares estimate of the inertial parameters of `bodies` (default the last one,
    the end effector of a serial arm, where a payload sits) from samples (N, nv) of q, q̇, q̈
    and the joint torques τ of the real robot. Other bodies keep `robot`'s parameters.

    Raises ``ShapeError`` for mismatched samples, ``ConfigError`` for too few samples
    (fewer equations than unknowns) or, with `require_physical`, an estimate that is not a
    physical rigid body (naming the link)."""
    nv = robot.nv
    q, v, a, tau = (_rows(x, name, nv) for x, name in ((q, "q"), (v, "v"), (a, "a"), (tau, "tau")))
    n = q.shape[0]
    if not (v.shape[0] == a.shape[0] == tau.shape[0] == n):
        raise shape_error("v, a, tau", f"{n} rows each (as q)", f"{v.shape[0]}, {a.shape[0]}, {tau.shape[0]}")
    theta0 = robot.inertial_parameters()
    # Bodies, not coordinates: a robot with mimic joints has more bodies than nv.
    nb = theta0.size // PARAMETERS_PER_BODY
    bodies = [nb - 1] if bodies is None else sorted(set(int(b) for b in bodies))
    if not bodies or any(not 0 <= b < nb for b in bodies):
        raise config_error("bodies", bodies, f"body indices in [0, {nb})")
    unknowns = PARAMETERS_PER_BODY * len(bodies)
    if n * nv < unknowns:
        raise config_error("q", f"{n} samples", f"at least {int(np.ceil(unknowns / nv))} samples for {unknowns} unknowns")
    y = robot.joint_torque_regressor(q, v, a)  # (N, nv, 10nv)
    cols = np.concatenate([np.arange(PARAMETERS_PER_BODY * b, PARAMETERS_PER_BODY * (b + 1)) for b in bodies])
    lhs = y[:, :, cols].reshape(-1, unknowns)
    nominal = np.einsum("nij,j->ni", y, theta0)
    rhs = (tau - nominal).reshape(-1)
    delta, *_ = np.linalg.lstsq(lhs, rhs, rcond=None)
    theta = theta0.copy()
    theta[cols] += delta
    links = [robot.link_names[b] for b in bodies]
    # The consistency check is the core's: only the estimated bodies are held to it.
    identified = robot.with_inertial_parameters(theta, require_physical=False)
    flagged = [w for w in identified.warnings if any(f"'{link}'" in w for link in links) and "not a physical rigid body" in w]
    if flagged and require_physical:
        raise config_error(
            "theta", delta.tolist(), f"an estimate that is a physical rigid body: {flagged[0]} (excite the robot more, or fit fewer bodies)"
        )
    residual = rhs - lhs @ delta
    return Identification(
        robot=identified,
        bodies=bodies,
        links=links,
        delta=delta,
        theta=theta,
        residual_rms=float(np.sqrt(np.mean(residual**2))),
        nominal_residual_rms=float(np.sqrt(np.mean(rhs**2))),
        condition=float(np.linalg.cond(lhs)),
        samples=n,
        notes=flagged,
    )


def samples_from_run(run: Any, stride: int = 1, skip: float = 0.0) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """(q, q̇, q̈, τ) from a `nop.SimResult`: the plant's true states and the input it received
    (`u_applied`, held over each step). Over step k the input is constant, so the mean
    acceleration (q̇_{k+1} − q̇_k)/dt at the step's midpoint state is second-order accurate;
    a central difference across two steps would mix two inputs. What a robot's log gives
    after filtering; here without measurement noise. Every `stride`-th step after `skip` s."""
    dt = run.config.dt
    nv = run.u_applied.shape[1]
    q, v = run.x[:, :nv], run.x[:, nv:]
    k0 = int(round(skip / dt))
    idx = np.arange(k0, run.t.size - 1, stride)
    q_mid, v_mid = 0.5 * (q[idx] + q[idx + 1]), 0.5 * (v[idx] + v[idx + 1])
    return q_mid, v_mid, (v[idx + 1] - v[idx]) / dt, run.u_applied[idx]


def identify_log(
    robot: _core.Robot,
    config: Any,
    sample_times: Any,
    measurements: Any,
    applied: Any,
    adapt: bool | dict[str, Any] | None = None,
    max_prior_fraction: float | None = None,
    momentum_window: float | None = None,
) -> dict[str, Any]:
    """Identify from a robot's log with no accelerations: `measurements` (S, 2nv) of
    [q, q̇], sparse and noisy, taken at `sample_times` (S, s, on the grid of
    ``config.dt``), and `applied` (K, nv), the inputs the plant received at every tick
    from t = 0 (the commands D earlier, exactly known). The estimator is online
    adaptation's (`nop_core::sim::adaptation`, the momentum balance) run once over the
    log, each balance over at least `momentum_window` s (default the core's
    ``DEFAULT_IDENTIFY_MOMENTUM_WINDOW``, 0.2 s: the measurements inside a balance enter
    only its integral, which cuts the errors-in-variables bias of the noisy q̇; 0: every
    interval); `adapt` says what to estimate (default: a point-mass payload on the last
    link; ``{"damping": True}``, ``{"scaled_links": ["*"]}``, ...).

    Returns ``robot`` (`robot` with the estimate written in, as online adaptation writes
    it: physical bodies, the dampings applied; the model to run the loop on), ``names``,
    ``nominal``, ``estimate``, ``standard_errors`` (inflated by
    √``variance_factor`` when that is above 1), ``variance_factor`` (Σ νᵀS⁻¹ν / (Σ nv − P)
    of the innovations: near 1 when the assumed noise holds), ``prior_fraction`` (posterior
    over prior σ) and ``condition`` (of the information the log added, in prior units).
    A parameter the log leaves undetermined (posterior σ above `max_prior_fraction` of the prior's, default the core's 0.5) is a
    ``ConfigError`` on field ``excitation`` naming it, with the condition number."""
    return _core.identify_log(
        robot,
        config,
        list(map(float, np.asarray(sample_times).ravel())),
        measurements,
        applied,
        adapt,
        max_prior_fraction,
        momentum_window,
    )


def identify_run(
    run: Any,
    robot: _core.Robot,
    adapt: bool | dict[str, Any] | None = None,
    max_prior_fraction: float | None = None,
    momentum_window: float | None = None,
) -> dict[str, Any]:
    """`identify_log` on a `nop.SimResult` (or anything with its fields ``config``,
    ``sample_times``, ``x_meas`` and ``u_applied``): what the controller's log holds,
    the noisy measurements at their sample times and the inputs applied. `robot` is the
    nominal model (the prior). A log without one of those fields is a ``ConfigError``
    naming it."""
    for name in ("config", "sample_times", "x_meas", "u_applied"):
        if getattr(run, name, None) is None:
            raise config_error(name, "missing", f"a log with {name} (the measurements at their sample times and the inputs applied)")
    dt = run.config.dt
    ticks = np.rint(np.asarray(run.sample_times, dtype=np.float64) / dt).astype(np.int64)
    x_meas = np.asarray(run.x_meas, dtype=np.float64)
    if ticks.size and (ticks.max() >= x_meas.shape[0] or ticks.min() < 0):
        raise shape_error("x_meas", f"rows up to the last sample tick {int(ticks.max())}", str(x_meas.shape))
    return identify_log(robot, run.config, ticks * dt, x_meas[ticks], run.u_applied, adapt, max_prior_fraction, momentum_window)


LOG_FORMAT = "nop-log/1"
LOG_ARRAYS = ("sample_times", "measurements", "dt")
#: The inputs of a log: at least one of them (see the format above).
LOG_INPUTS = ("applied", "commanded")


def save_log(run: Any, path: str | Path, robot: _core.Robot | None = None) -> Path:
    """Write the log `identify_log` needs from a `nop.SimResult` (or anything with its
    ``config``, ``sample_times``, ``x_meas``, ``u_applied`` and ``robot``), atomically, in the
    format above; returns the path. The robot it was recorded on (`robot`, else ``run.robot``;
    the plant) goes into ``metadata.robot`` (else the run's ``joint_names``): `identify_file`
    refuses to fit it with another robot's model."""
    import io
    import json

    from nop.config import atomic_write_bytes

    dt = run.config.dt
    ticks = np.rint(np.asarray(run.sample_times, dtype=np.float64) / dt).astype(np.int64)
    metadata = log_metadata(run, robot)
    buffer = io.BytesIO()
    np.savez(
        buffer,
        sample_times=ticks * dt,
        measurements=np.asarray(run.x_meas, dtype=np.float64)[ticks],
        applied=np.asarray(run.u_applied, dtype=np.float64),
        commanded=np.asarray(run.u_cmd, dtype=np.float64),
        dt=np.float64(dt),
        metadata=np.array(json.dumps(metadata)),
    )
    path = Path(path)
    atomic_write_bytes(path, buffer.getvalue())
    return path


def log_metadata(run: Any, robot: _core.Robot | None = None) -> dict[str, Any]:
    """A log's ``metadata`` for `run` (`save_log`'s, and `nop.logs.write`'s bag's): the
    format, the run's config, who wrote it, and the robot it was recorded on (`robot`, else
    ``run.robot``; else the run's ``joint_names``)."""
    from nop.machine import provenance
    from nop.simulation import describe_robot

    metadata: dict[str, Any] = {"format": LOG_FORMAT, "config": run.config.to_dict(), **provenance()}
    robot = robot if robot is not None else getattr(run, "robot", None)
    if robot is not None:
        metadata["robot"] = describe_robot(robot)
    elif getattr(run, "joint_names", None) is not None:
        metadata["robot"] = {"joint_names": list(run.joint_names)}
    return metadata


def load_log(path: str | Path) -> dict[str, Any]:
    """A log of the format above: its arrays, ``dt`` as a float and ``metadata`` as a dict.
    A file that is not one (truncated, not a zip, a single ``.npy`` array), an array missing,
    unreadable or not real numbers, a ``dt`` that is not one finite number > 0, or a
    ``metadata`` that is not a JSON object (with ``config`` an object) is a `NopIOError`
    naming the file and the array or field (`check_log`)."""
    import zipfile

    from nop.errors import io_error

    unreadable = (OSError, ValueError, EOFError, KeyError, zipfile.BadZipFile)
    try:
        f = np.load(path, allow_pickle=False)
    except unreadable as e:
        raise io_error(path, f"not a readable .npz log ({e})") from e
    if not isinstance(f, np.lib.npyio.NpzFile):
        raise io_error(path, f"holds one array (a .npy), not a .npz log ({_LOG_HINT})")
    with f:
        log: dict[str, Any] = {}
        for name in (*LOG_ARRAYS, *LOG_INPUTS, "metadata"):
            if name not in f.files:
                continue
            try:
                log[name] = f[name]
            except unreadable as e:
                raise io_error(path, f"{name}: unreadable ({type(e).__name__}: {e}); the file is damaged or truncated") from e
    _missing(path, log)
    log["metadata"] = _log_metadata(path, log.get("metadata"))
    return check_log(log, path)


_LOG_HINT = f"a log holds {list(LOG_ARRAYS)} and 'applied' or 'commanded'; nop.identify.save_log writes one"


def _missing(source: str | Path, log: dict[str, Any]) -> None:
    from nop.errors import io_error

    missing = [a for a in LOG_ARRAYS if a not in log]
    if not any(a in log for a in LOG_INPUTS):
        missing.append("applied")
    if missing:
        raise io_error(source, f"lacks {missing} ({_LOG_HINT})")


def check_log(log: dict[str, Any], source: str | Path) -> dict[str, Any]:
    """`log` (the format above as a dict: `load_log`'s, or `nop.logs.read`'s from a bag) checked
    as a log, with ``dt`` as a float; `source` is the file named in its errors. The one check of
    the format: an array missing or not real numbers, rows that do not match, a ``dt`` that is
    not one finite number > 0, or a ``metadata`` that is not a dict (with ``config`` a dict) is
    a `NopIOError` naming `source` and the array or field."""
    from nop.errors import io_error

    _missing(source, log)
    for name in (*LOG_ARRAYS, *LOG_INPUTS):
        if name in log:
            log[name] = np.asarray(log[name])
            kind = log[name].dtype.kind
            if kind not in "iuf":
                raise io_error(source, f"{name}: real numbers expected, got an array of dtype {log[name].dtype}")
    times, measurements = log["sample_times"], log["measurements"]
    if times.ndim != 1:
        raise io_error(source, f"sample_times: shape (S,) expected, got {times.shape}")
    if measurements.ndim != 2 or measurements.shape[0] != times.size:
        raise io_error(source, f"measurements: shape ({times.size}, 2nv), one row per sample time, expected, got {measurements.shape}")
    for name in (n for n in LOG_INPUTS if n in log):
        inputs = log[name]
        if inputs.ndim != 2 or 2 * inputs.shape[1] != measurements.shape[1]:
            raise io_error(
                source, f"{name}: shape (K, {measurements.shape[1] // 2}), nv per tick as [q, q̇] has 2nv, expected, got {inputs.shape}"
            )
    dt = np.asarray(log["dt"])
    if dt.shape != () or not np.isfinite(dt) or not dt > 0:
        got = f"shape {dt.shape}" if dt.shape != () else f"{dt.item()!r}"
        raise io_error(source, f"dt: one finite number > 0 (the control step, s) expected, got {got}")
    log["dt"] = float(dt)
    metadata = log.get("metadata", {})
    if not isinstance(metadata, dict):
        raise io_error(source, f"metadata: a JSON object expected, got a {type(metadata).__name__}")
    config = metadata.get("config")
    if config is not None and not isinstance(config, dict):
        raise io_error(source, f"metadata.config: a JSON object (nop.Config.to_dict) expected, got a {type(config).__name__}")
    log["metadata"] = metadata
    return log


def _log_metadata(path: str | Path, raw: np.ndarray | None) -> dict[str, Any]:
    """A log file's ``metadata``: a 0-d string array of a JSON object (``{}`` without one);
    `check_log` checks its fields."""
    import json

    from nop.errors import io_error

    if raw is None:
        return {}
    if raw.shape != () or raw.dtype.kind != "U":
        raise io_error(path, f"metadata: one JSON string expected, got an array of dtype {raw.dtype} and shape {raw.shape}")
    try:
        metadata = json.loads(str(raw))
    except ValueError as e:
        raise io_error(path, f"metadata: not JSON ({e})") from e
    if not isinstance(metadata, dict):
        raise io_error(path, f"metadata: a JSON object expected, got a {type(metadata).__name__}")
    return metadata


def identify_delay(
    robot: _core.Robot,
    config: Any,
    sample_times: Any,
    measurements: Any,
    commanded: Any,
    delay_range: tuple[float, float],
    per_input: bool = False,
    delay_options: dict[str, Any] | None = None,
) -> dict[str, Any]:
    """The input delay of a log within `delay_range` (s), one or one per input
    (`per_input`): `measurements` (S, 2nv) taken at `sample_times` (S, s) and the inputs
    `commanded` (K, nv) sent at every tick from t = 0, on `robot`, the model the loop
    believed in. The online estimator (`nop_core::sim::delay_estimate`) run over the whole
    log without forgetting, twice (the second run from the first's estimate). Before the
    first command the plant is taken to hold the gravity torque at the first measurement.

    Returns ``delays`` and ``standard_errors`` (s, one or nv), ``intervals`` (scored) and
    the ``options``. Bad input is a nop error naming the argument."""
    measurements = np.asarray(measurements, dtype=np.float64)
    nv = robot.nv
    initial = (
        list(robot.gravity(measurements[0, :nv]))
        if measurements.ndim == 2 and measurements.shape[1:] == (2 * nv,) and len(measurements)
        else None
    )
    return _core.identify_delay(
        robot,
        config,
        list(map(float, np.asarray(sample_times).ravel())),
        measurements,
        commanded,
        delay_range,
        per_input=per_input,
        delay_options=delay_options,
        initial=initial,
    )


def applied_from_commanded(commanded: Any, delays: Any, dt: float, initial: Any) -> np.ndarray:
    """The inputs the plant received, (K, nv), when `commanded` (K, nv) reached it `delays`
    later (s: one, or one per input; rounded to whole ticks); `initial` (nv) before."""
    commanded = np.asarray(commanded, dtype=np.float64)
    steps = np.broadcast_to(np.rint(np.asarray(delays, dtype=np.float64) / dt).astype(np.int64), (commanded.shape[1],))
    applied = np.empty_like(commanded)
    for c, n in enumerate(steps):
        applied[:n, c] = initial[c]
        applied[n:, c] = commanded[: len(commanded) - n, c]
    return applied


def _check_robot(path: str | Path, recorded: Any, robot: _core.Robot) -> None:
    """The log's recorded robot (``metadata.robot``) against the model: name and joints."""
    from nop.errors import config_error, io_error

    if recorded is None:
        return
    if not isinstance(recorded, dict):
        raise io_error(path, f"metadata.robot: a JSON object (nop.simulation.describe_robot) expected, got a {type(recorded).__name__}")
    name, joints = recorded.get("name"), recorded.get("joint_names")
    differs = (name is not None and name != robot.name) or (joints is not None and list(joints) != list(robot.joint_names))
    if differs:
        raise config_error(
            "robot",
            robot.name,
            f"the robot {path} was recorded on: {name or '(unnamed)'} with joints {joints} (metadata.robot), "
            f"not {robot.name} with joints {list(robot.joint_names)}; fit it with that robot's model, or pass "
            "other_robot=True (nop identify --other-robot) to fit it anyway",
        )


def identify_file(  # noqa: PLR0913 — the log's identification and its delay's
    path: str | Path | dict[str, Any],
    robot: _core.Robot,
    adapt: bool | dict[str, Any] | None = None,
    max_prior_fraction: float | None = None,
    momentum_window: float | None = None,
    delay_range: tuple[float, float] | None = None,
    per_input: bool = False,
    delay: float | None = None,
    other_robot: bool = False,
) -> dict[str, Any]:
    """`identify_log` on a log file (`load_log`), or on a log already read (a dict of the same
    arrays: `nop.logs.read`'s from a bag, checked by `check_log`), with the config it records (or the
    defaults at its dt). A recorded config that is not one, or whose dt is not the log's,
    is a `NopIOError` naming the file and the field. A log whose recorded robot
    (``metadata.robot``: its name or joint names) is not `robot`'s is a `ConfigError`
    naming both, unless `other_robot` (``nop identify --other-robot``): a model of another
    robot fits nonsense (a negative payload) with no other sign. Its dynamics hash is not
    compared: the log's plant differs from the model by what is identified.

    With `delay_range` (s) the log's input delay is estimated first from its ``commanded``
    inputs (`identify_delay`, one per input with `per_input`), and the inputs the plant
    received are the commands that many ticks earlier; with `delay` (s) it is given. The
    result then has ``delay``: ``delays``, ``standard_errors``, ``intervals`` (or the given
    delay). Without either, the log's ``applied`` inputs are used."""
    from nop.errors import ConfigError, config_error, io_error

    if isinstance(path, dict):
        # A log already read (nop.logs.read: a bag), named in errors by the file it came from.
        metadata = path.get("metadata")
        bag = metadata.get("bag") if isinstance(metadata, dict) else None
        log, path = path, str(bag["path"]) if isinstance(bag, dict) and "path" in bag else "the log"
        log = check_log(log, path)
    else:
        log = load_log(path)
    if not other_robot:
        _check_robot(path, log["metadata"].get("robot"), robot)
    recorded = log["metadata"].get("config")
    try:
        config = _core.Config.from_dict(recorded) if recorded else _core.Config(dt=log["dt"])
    except ConfigError as e:
        raise io_error(path, f"{'metadata.config' if recorded else 'dt'}: {e}") from e
    if config.dt != log["dt"]:
        raise io_error(path, f"dt: {log['dt']} s differs from the recorded config's (metadata.config.dt = {config.dt} s)")
    found: dict[str, Any] | None = None
    if delay_range is not None or delay is not None:
        if "commanded" not in log:
            raise io_error(path, "commanded: the inputs as sent are needed to estimate or apply a delay (the log holds only 'applied')")
        if delay_range is not None and delay is not None:
            raise config_error("delay", delay, "None with delay_range (the delay is either estimated or given)")
        nv = robot.nv
        initial = robot.gravity(log["measurements"][0, :nv])
        if delay_range is not None:
            found = identify_delay(robot, config, log["sample_times"], log["measurements"], log["commanded"], delay_range, per_input)
            delays = found["delays"]
        else:
            if not (isinstance(delay, (int, float)) and np.isfinite(delay) and delay >= 0):
                raise config_error("delay", delay, "a finite delay ≥ 0 s")
            delays = np.float64(delay)
            found = {"delays": np.atleast_1d(delays), "standard_errors": np.zeros(1), "intervals": 0, "given": True}
        applied = applied_from_commanded(log["commanded"], delays, config.dt, initial)
    elif "applied" in log:
        applied = log["applied"]
    else:
        raise io_error(path, "applied: absent; with only 'commanded' inputs give the delay (--delay S) or its range (--delay-range LO HI)")
    fit = identify_log(robot, config, log["sample_times"], log["measurements"], applied, adapt, max_prior_fraction, momentum_window)
    if found is not None:
        fit["delay"] = found
    return fit


__all__ = [
    "Identification",
    "applied_from_commanded",
    "check_log",
    "identify",
    "identify_delay",
    "identify_file",
    "identify_log",
    "identify_run",
    "load_log",
    "log_metadata",
    "save_log",
    "samples_from_run",
]
