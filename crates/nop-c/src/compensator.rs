//! Compensators: nop's `Compensator` built from a robot, a config and a
//! predictor name exactly as Python's `nop.Compensator(robot, config,
//! predictor=...)` builds it (the same checks, guard rule, predictor,
//! reference and options), so that the same measurements give the same
//! commands bit for bit; then measure, command, predict, record, stats.

use std::ffi::c_char;
use std::path::PathBuf;
use std::sync::Mutex;

use nop_core::params::Params;
use nop_core::sim::predictor::registry::{self, ModelSource, PREDICTORS};
use nop_core::sim::{CallTimes, Compensator, CompensatorOptions, CompensatorStats, DelayEstimateOptions, Predictor, Reference};

use crate::handle::Table;
use crate::status::{guard, input, name, output, write, Checked, NopStatus};

/// `guard` of [`nop_compensator_new`]: the neural predictors ("case1",
/// "case2") are guarded, the classical ones not (Python's `guard=None`).
pub const NOP_GUARD_DEFAULT: i32 = -1;
/// `guard`: no guard (Python's `guard=False`).
pub const NOP_GUARD_OFF: i32 = 0;
/// `guard`: a guard; a classical predictor refuses it (Python's `guard=True`).
pub const NOP_GUARD_ON: i32 = 1;

type Inner = Compensator<'static, Box<dyn Predictor + Send>>;

/// A compensator's object: the core's compensator behind its lock, and its sizes.
pub(crate) struct State {
    inner: Mutex<Inner>,
    nv: usize,
}

/// A compensator: the delay line of the inputs sent, the predictor, the flow
/// of Ẑ between measurements and the computed-torque controller of one loop.
/// Opaque: copy it by value; zero is none.
///
/// Thread-compatible: use one compensator from one thread at a time (one per
/// control thread); distinct compensators run in parallel without sharing
/// anything but the read-only handle tables. Calls on one compensator from
/// two threads at once are safe (its lock serialises them) but make no
/// sense for a loop and wait for each other.
#[repr(C)]
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub struct NopCompensator {
    /// The handle (not a pointer): 0 is none.
    pub id: u64,
}

pub(crate) static COMPENSATORS: Table<State> = Table::new(3, "compensator");

/// The wall time of one kind of call.
#[repr(C)]
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct NopCallTimes {
    /// Calls timed.
    pub calls: u64,
    /// Their total, s.
    pub total_seconds: f64,
    /// The longest, s.
    pub max_seconds: f64,
    /// The latest, s.
    pub last_seconds: f64,
}

impl From<CallTimes> for NopCallTimes {
    fn from(t: CallTimes) -> Self {
        NopCallTimes { calls: t.calls, total_seconds: t.total_seconds, max_seconds: t.max_seconds, last_seconds: t.last_seconds }
    }
}

/// What a compensator has seen and done since it was made or reset (the
/// fields of Python's `Compensator.stats`, the predictor's own counts aside).
#[repr(C)]
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct NopStats {
    /// Measurements used (on time or late).
    pub measurements: u64,
    /// Of those, the late ones (taken before the current tick), replayed.
    pub late_measurements: u64,
    /// Measurements ignored: older than the newest one used.
    pub stale_measurements: u64,
    /// Measurements ignored: older than `max_measurement_age`.
    pub expired_measurements: u64,
    /// Measurements taken after the current tick, kept for their tick.
    pub early_measurements: u64,
    /// Inputs commanded or recorded.
    pub commands: u64,
    /// Ticks with no command (after the first), whose input was held.
    pub held_ticks: u64,
    /// `measure` calls (with the option `time_calls`, the default).
    pub measure_time: NopCallTimes,
    /// `command` calls (with `time_calls`).
    pub command_time: NopCallTimes,
    /// The predictor's evaluations (always timed).
    pub predict_time: NopCallTimes,
}

impl From<&CompensatorStats> for NopStats {
    fn from(s: &CompensatorStats) -> Self {
        NopStats {
            measurements: s.measurements,
            late_measurements: s.late_measurements,
            stale_measurements: s.stale_measurements,
            expired_measurements: s.expired_measurements,
            early_measurements: s.early_measurements,
            commands: s.commands,
            held_ticks: s.held_ticks,
            measure_time: s.measure_time.into(),
            command_time: s.command_time.into(),
            predict_time: s.predict_time.into(),
        }
    }
}

/// Run `f` on the compensator `handle` names, under its lock.
fn with<T>(handle: NopCompensator, f: impl FnOnce(&mut Inner, usize) -> Checked<T>) -> Checked<T> {
    let state = COMPENSATORS.get(handle.id)?;
    // A panic inside a call cannot leave the state torn: every call checks before it mutates.
    let mut inner = state.inner.lock().unwrap_or_else(|p| p.into_inner());
    f(&mut inner, state.nv)
}

fn guard_of(guard: i32) -> Checked<Option<bool>> {
    match guard {
        NOP_GUARD_DEFAULT => Ok(None),
        NOP_GUARD_OFF => Ok(Some(false)),
        NOP_GUARD_ON => Ok(Some(true)),
        other => Err(nop_core::NopError::config("guard", other, "NOP_GUARD_DEFAULT (-1), NOP_GUARD_OFF (0) or NOP_GUARD_ON (1)").into()),
    }
}

/// Make a compensator for `robot` (the model the controller and the
/// predictor believe in) under `config`, as Python's `nop.Compensator(robot,
/// config, predictor=..., model=..., guard=..., max_measurement_age=...,
/// time_calls=...)`: its reference is the config's sinusoid.
///
/// - `predictor`: a name of `nop.PREDICTORS` ("none", "numerical", "picard",
///   "case1", "case2", "residual", "case1+guard", "case2+guard"); NULL:
///   "numerical".
/// - `model`: the operator (.onnx with its card beside it) of a neural
///   predictor; NULL: the bundled one in `models_dir`.
/// - `models_dir`: the folder of nop's bundled models (`python/nop/models` in
///   the source tree or an installed package); NULL: none, so a neural
///   predictor needs `model`. ONNX Runtime is found as nop-core finds it
///   (`ORT_DYLIB_PATH`, then the active virtual environment's onnxruntime).
/// - `guard`: `NOP_GUARD_DEFAULT`, `NOP_GUARD_OFF` or `NOP_GUARD_ON`.
/// - `options_json`: a JSON object of `nop.CompensatorOptions` fields
///   (`max_measurement_age` s, `time_calls`), NUL-terminated; NULL: the defaults.
///
/// Errors: `NOP_STATUS_CONFIG_ERROR` (an unknown predictor, a config that
/// does not fit the robot, a bad guard or option), `NOP_STATUS_MODEL_ERROR`
/// / `IO_ERROR` / `RUNTIME_ERROR` (a neural model that cannot be used),
/// `NOP_STATUS_INVALID_HANDLE`. `*out` is zero on failure.
///
/// # Safety
/// `predictor`, `model`, `models_dir` and `options_json` are NULL or
/// NUL-terminated strings; `out` points at a writable `NopCompensator`.
#[no_mangle]
pub unsafe extern "C" fn nop_compensator_new(
    robot: crate::robot::NopRobot,
    config: crate::config::NopConfig,
    predictor: *const c_char,
    model: *const c_char,
    models_dir: *const c_char,
    guard: i32,
    options_json: *const c_char,
    out: *mut NopCompensator,
) -> NopStatus {
    self::guard("nop_compensator_new", || unsafe {
        write(out, NopCompensator::default(), "out")?;
        let robot = crate::robot::robot(robot)?;
        let config = (*crate::config::config(config)?).clone();
        let predictor = name(predictor, "predictor")?.unwrap_or("numerical");
        let model = name(model, "model")?.map(PathBuf::from);
        let bundled = name(models_dir, "models_dir")?.map(PathBuf::from);
        let options = match name(options_json, "options_json")? {
            None => CompensatorOptions::default(),
            Some(text) => CompensatorOptions::from_json(text)?,
        };
        config.validate(&robot)?;
        let name = registry::with_guard_default(predictor, guard_of(guard)?)?;
        let source = ModelSource { model, bundled, threads: 1, library: None, inference: None };
        let made = registry::make_predictor(&name, PREDICTORS, &config, &source)?;
        let reference = Reference::from_config(&config, &robot);
        let nv = robot.nv();
        let inner = Compensator::shared(robot, &config, Some(reference), made.predictor, &options)?;
        let id = COMPENSATORS.insert(State { inner: Mutex::new(inner), nv });
        out.write(NopCompensator { id });
        Ok(())
    })
}

/// A measurement `x` = [q, q̇] (`x_len` = 2nv) taken at time `t` (s) has
/// arrived. `*used` (when `used` is not NULL): whether it was used (or kept
/// for its tick); a stale or expired one is ignored and counted. Bad input
/// (length, non-finite values, a time before 0 or too far ahead) is an
/// error that changes nothing. Allocates nothing.
///
/// # Safety
/// `x` points at `x_len` readable doubles; `used` is NULL or writable.
#[no_mangle]
pub unsafe extern "C" fn nop_compensator_measure(c: NopCompensator, t: f64, x: *const f64, x_len: usize, used: *mut bool) -> NopStatus {
    guard("nop_compensator_measure", || {
        with(c, |inner, nv| unsafe {
            let x = input(x, x_len, 2 * nv, "x")?;
            let was_used = inner.measure(t, x)?;
            if !used.is_null() {
                write(used, was_used, "used")?;
            }
            Ok(())
        })
    })
}

/// The input to send at time `t` (s), once per control tick, into `u`
/// (`u_len` = nv): u = κ(Ẑ, t + D) against the reference. Two commands in
/// one tick, or a time before the current tick, are `NOP_STATUS_INPUT_ERROR`
/// and change nothing; a tick with no command holds the previous input.
/// Allocates nothing.
///
/// # Safety
/// `u` points at `u_len` writable doubles.
#[no_mangle]
pub unsafe extern "C" fn nop_compensator_command(c: NopCompensator, t: f64, u: *mut f64, u_len: usize) -> NopStatus {
    guard("nop_compensator_command", || {
        with(c, |inner, nv| unsafe {
            let u = output(u, u_len, nv, "u")?;
            u.copy_from_slice(inner.command(t)?);
            Ok(())
        })
    })
}

/// The input to send at time `t` against the setpoint `desired` = [q_d,
/// q̇_d, q̈_d] (`desired_len` = 3nv) at the time Ẑ predicts, t + D, into `u`
/// (`u_len` = nv).
///
/// # Safety
/// `desired` points at `desired_len` readable doubles, `u` at `u_len` writable ones.
#[no_mangle]
pub unsafe extern "C" fn nop_compensator_command_to(
    c: NopCompensator,
    t: f64,
    desired: *const f64,
    desired_len: usize,
    u: *mut f64,
    u_len: usize,
) -> NopStatus {
    guard("nop_compensator_command_to", || {
        with(c, |inner, nv| unsafe {
            let desired = input(desired, desired_len, 3 * nv, "desired")?;
            let u = output(u, u_len, nv, "u")?;
            u.copy_from_slice(inner.command_to(t, desired)?);
            Ok(())
        })
    })
}

/// Predict-only mode (your own controller): Ẑ(t) ≈ X(t + D) into `z`
/// (`z_len` = 2nv), before `nop_compensator_record` of the same tick.
///
/// # Safety
/// `z` points at `z_len` writable doubles.
#[no_mangle]
pub unsafe extern "C" fn nop_compensator_predict(c: NopCompensator, t: f64, z: *mut f64, z_len: usize) -> NopStatus {
    guard("nop_compensator_predict", || {
        with(c, |inner, nv| unsafe {
            let z = output(z, z_len, 2 * nv, "z")?;
            z.copy_from_slice(inner.predict(t)?);
            Ok(())
        })
    })
}

/// Predict-only mode: record the input `u` (`u_len` = nv) your controller sent at time `t`.
///
/// # Safety
/// `u` points at `u_len` readable doubles.
#[no_mangle]
pub unsafe extern "C" fn nop_compensator_record(c: NopCompensator, t: f64, u: *const f64, u_len: usize) -> NopStatus {
    guard("nop_compensator_record", || {
        with(c, |inner, nv| unsafe {
            let u = input(u, u_len, nv, "u")?;
            Ok(inner.record(t, u)?)
        })
    })
}

/// The input that holds the plant at the state `x` (2nv) into `u` (nv):
/// gravity compensation at q, clipped at the torque limits; what the delay
/// line holds before t = 0 by default (the first measurement's).
///
/// # Safety
/// `x` points at `x_len` readable doubles, `u` at `u_len` writable ones.
#[no_mangle]
pub unsafe extern "C" fn nop_compensator_holding_input(
    c: NopCompensator,
    x: *const f64,
    x_len: usize,
    u: *mut f64,
    u_len: usize,
) -> NopStatus {
    guard("nop_compensator_holding_input", || {
        with(c, |inner, nv| unsafe {
            let x = input(x, x_len, 2 * nv, "x")?;
            let u = output(u, u_len, nv, "u")?;
            u.copy_from_slice(&inner.holding_input_at(x)?);
            Ok(())
        })
    })
}

/// The input held before t = 0 (`u_len` = nv): what the plant received
/// before the compensator started; only before the first measure, command
/// or record (or after a reset).
///
/// # Safety
/// `u` points at `u_len` readable doubles.
#[no_mangle]
pub unsafe extern "C" fn nop_compensator_set_initial_input(c: NopCompensator, u: *const f64, u_len: usize) -> NopStatus {
    guard("nop_compensator_set_initial_input", || {
        with(c, |inner, nv| unsafe {
            let u = input(u, u_len, nv, "u")?;
            Ok(inner.set_initial_input(u)?)
        })
    })
}

/// Estimate the plant's input delay online while compensating it, as
/// Python's `nop.Compensator(..., delay_range=(lo, hi), per_input=...,
/// delay_options=...)`: the config's `delay` is the first guess, and
/// `options_json` is a JSON object of `nop.describe_delay_options()` fields
/// (`min_delay` and `max_delay` s, the range; `per_input`; `memory` s; ...),
/// NUL-terminated; NULL: the defaults (0.05–0.5 s, one delay for all inputs).
/// With `per_input` each input has its own delay, and
/// [`nop_compensator_command`] returns what to send now (each input's
/// command held N_max − N_c ticks). Only before the first measure, command or
/// record call (or after a reset).
///
/// Errors: `NOP_STATUS_CONFIG_ERROR` naming the field (an unknown field, a
/// range that is empty, negative, beyond the config's `max_delay_steps`, or
/// does not hold the first guess; a varying delay; a predictor that cannot
/// follow a changing delay), `NOP_STATUS_INPUT_ERROR` after the loop has
/// started. Nothing changes on an error.
///
/// # Safety
/// `options_json` is NULL or a NUL-terminated string.
#[no_mangle]
pub unsafe extern "C" fn nop_compensator_estimate_delay(c: NopCompensator, options_json: *const c_char) -> NopStatus {
    guard("nop_compensator_estimate_delay", || {
        with(c, |inner, _| unsafe {
            let options = match name(options_json, "options_json")? {
                None => DelayEstimateOptions::default(),
                Some(text) => DelayEstimateOptions::from_json(text)?,
            };
            Ok(inner.estimate_delay(&options)?)
        })
    })
}

/// The current delay estimate, s, into `estimate` (`len` values: one, or
/// one per input with `per_input`: see [`nop_compensator_delay_groups`]), and
/// when not NULL its standard error, s, into `standard_error` and whether
/// each is determined (standard error below `determined_below`) into
/// `determined` (`len` each). Without excitation an estimate holds its first
/// guess and says it is not determined. `NOP_STATUS_INPUT_ERROR` when the
/// compensator does not estimate its delay. Allocates nothing.
///
/// # Safety
/// `estimate` points at `len` writable doubles; `standard_error` and
/// `determined` are NULL or point at `len` writable doubles / bools.
#[no_mangle]
pub unsafe extern "C" fn nop_compensator_delay_estimate(
    c: NopCompensator,
    estimate: *mut f64,
    standard_error: *mut f64,
    determined: *mut bool,
    len: usize,
) -> NopStatus {
    guard("nop_compensator_delay_estimate", || {
        with(c, |inner, _| unsafe {
            let e = estimator(inner)?;
            let groups = e.groups();
            for (o, v) in output(estimate, len, groups, "estimate")?.iter_mut().zip(e.estimate_seconds()) {
                *o = v;
            }
            if !standard_error.is_null() {
                for (o, v) in output(standard_error, len, groups, "standard_error")?.iter_mut().zip(e.standard_error_seconds()) {
                    *o = v;
                }
            }
            if !determined.is_null() {
                for (o, v) in output(determined, len, groups, "determined")?.iter_mut().zip(e.determined()) {
                    *o = v;
                }
            }
            Ok(())
        })
    })
}

/// How many delays the compensator estimates, into `*out`: nv with
/// `per_input`, else 1 (the `len` of [`nop_compensator_delay_estimate`]).
/// `NOP_STATUS_INPUT_ERROR` when it does not estimate its delay.
///
/// # Safety
/// `out` points at a writable `size_t`.
#[no_mangle]
pub unsafe extern "C" fn nop_compensator_delay_groups(c: NopCompensator, out: *mut usize) -> NopStatus {
    guard("nop_compensator_delay_groups", || with(c, |inner, _| unsafe { write(out, estimator(inner)?.groups(), "out") }))
}

fn estimator(inner: &Inner) -> Checked<&nop_core::sim::DelayEstimator> {
    inner.delay_estimator().ok_or_else(|| {
        nop_core::NopError::input("delay_estimate", "a compensator that estimates its delay: call nop_compensator_estimate_delay first")
            .into()
    })
}

/// Back to the state after construction (counts zeroed, Ẑ unset).
#[no_mangle]
pub extern "C" fn nop_compensator_reset(c: NopCompensator) -> NopStatus {
    guard("nop_compensator_reset", || with(c, |inner, _| Ok(inner.reset()?)))
}

/// The counts and call timings now, into `*out`.
///
/// # Safety
/// `out` points at a writable `NopStats`.
#[no_mangle]
pub unsafe extern "C" fn nop_compensator_stats(c: NopCompensator, out: *mut NopStats) -> NopStatus {
    guard("nop_compensator_stats", || with(c, |inner, _| unsafe { write(out, NopStats::from(inner.stats()), "out") }))
}

/// The compensator's nv (a command's length; a measurement has 2nv).
///
/// # Safety
/// `out` points at a writable `size_t`.
#[no_mangle]
pub unsafe extern "C" fn nop_compensator_nv(c: NopCompensator, out: *mut usize) -> NopStatus {
    guard("nop_compensator_nv", || with(c, |_, nv| unsafe { write(out, nv, "out") }))
}

/// Free the compensator. Any later call with this handle, a second free
/// included, is `NOP_STATUS_INVALID_HANDLE` (see nop.h's handle note).
#[no_mangle]
pub extern "C" fn nop_compensator_free(c: NopCompensator) -> NopStatus {
    guard("nop_compensator_free", || COMPENSATORS.remove(c.id))
}
