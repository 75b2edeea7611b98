//! The compensator: predictor feedback for a loop that is not nop's, and the
//! one loop nop's own simulations are built on (the robot's `run_loop` and
//! any system's `run_system`: the compensator is generic over its plant,
//! [`Controlled`]).
//!
//! **Contract.** Time runs on the control grid t_k = k·dt (a time is
//! rounded to its nearest tick); the loop may start at any t ≥ 0: the first
//! measurement, before any command, sets the current tick (no held ticks
//! before it). Once per tick the loop calls
//! [`command`](Compensator::command) (or, with its own controller,
//! [`predict`](Compensator::predict) then [`record`](Compensator::record));
//! the input returned reaches the plant D later. Whenever a measurement of
//! the plant arrives, the loop calls [`measure`](Compensator::measure) with
//! the time it was *taken*:
//!
//! - taken at the current tick (the tick of the next command): Ẑ is the
//!   predictor's P(X, line);
//! - taken after the current tick (early: a loop behind its plant, jitter),
//!   by at most `max_measurement_age`: kept (the newest one) and used when the
//!   loop reaches its tick, as if it arrived then; the command clock does not
//!   move. Further ahead (a clock ahead of the loop's): an
//!   [`NopError::Input`] naming the time and the current tick, that changes
//!   nothing;
//! - taken earlier (late, at most `max_measurement_age` old): Ẑ is predicted
//!   at the time it was taken, from the delay line as it was then, and
//!   flowed forward under the inputs commanded since, as if it had arrived on
//!   time (exact for the numerical predictor with exact measurements);
//! - older than the newest measurement used, or than `max_measurement_age`:
//!   ignored, and counted;
//! - lost: simply not reported; Ẑ flows on under the commanded inputs.
//!
//! Between measurements Ẑ flows one step per tick under the input commanded
//! at that tick (the predictor's [`advance`](Predictor::advance)), lazily: at
//! the next call that needs it. A tick with no command (a missed deadline)
//! holds the previous input, as a zero-order-hold actuator does, and is
//! counted (after the first command: the ticks before it are the loop's
//! start, not missed). Over a gap of more than
//! [`MAX_FLOWED_GAP_STEPS`](crate::limits::MAX_FLOWED_GAP_STEPS) ticks
//! (and the line's and the history's length) the held input fills the line once (the work does not grow with the gap)
//! and Ẑ is dropped: the call that found the gap is an [`NopError::Input`]
//! asking for a measurement at that tick. Two commands in one tick, or a time before the current tick, are
//! an [`NopError::Input`] that changes nothing.
//!
//! With a time-varying delay ([`crate::sim::delay`]) the delay line follows
//! the arrival schedule of `config.duration`; ticks beyond it are refused.
//! A long gap costs the same with a varying or an estimated delay as with a
//! constant one. A tabulated reference that does not cover a command's
//! t + D is an [`NopError::Input`] ([`Reference::check_covers`]).

use std::sync::Arc;
use std::time::Instant;

use crate::declare_params;
use crate::error::{check_finite, check_len, NopError, Result};
use crate::robot::model::Model;
use crate::sim::adaptation::{Adaptation, AdaptationOptions};
use crate::sim::config::SimConfig;
use crate::sim::controlled::{Controlled, RobotSide};
use crate::sim::controller::ComputedTorque;
use crate::sim::delay::ArrivalSchedule;
use crate::sim::delay_estimate::{DelayEstimateOptions, DelayEstimator};
use crate::sim::delay_line::DelayLine;
use crate::sim::integrator::{Dynamics, ModelRef};
use crate::sim::predictor::{NumericalPredictor, Plant, Predictor};
use crate::sim::reference::Reference;
use crate::system::{Flow, System};

/// The fields of [`CompensatorOptions`], declared once (see [`crate::sim_config_fields`]).
#[macro_export]
macro_rules! compensator_options_fields {
    ($callback:ident ! { $($extra:tt)* }) => {
        $callback! {
            { $($extra)* }
            /// Oldest measurement still used: a late one up to this old is predicted at
            /// the time it was taken and flowed forward; an older one is ignored and
            /// counted. Sizes the command history kept for the replay (0: no late
            /// measurement is used).
            max_measurement_age: f64 = 0.25, "s";
            /// Time every measure and command call (two clock reads per call); the
            /// predictor's own evaluations are always timed.
            time_calls: bool = true, "-";
        }
    };
}

compensator_options_fields!(declare_params! {
    /// How a [`Compensator`] treats late measurements and timing.
    pub struct CompensatorOptions;
    what = "compensator options";
});

/// Wall-time statistics of one kind of call.
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct CallTimes {
    /// Calls timed.
    pub calls: u64,
    /// Their total, s.
    pub total_seconds: f64,
    /// The longest, s.
    pub max_seconds: f64,
    /// The latest, s.
    pub last_seconds: f64,
}

impl CallTimes {
    #[inline]
    fn add(&mut self, seconds: f64) {
        self.calls += 1;
        self.total_seconds += seconds;
        self.max_seconds = self.max_seconds.max(seconds);
        self.last_seconds = seconds;
    }

    /// The mean, s (0 before the first call).
    pub fn mean_seconds(&self) -> f64 {
        if self.calls == 0 {
            0.0
        } else {
            self.total_seconds / self.calls as f64
        }
    }
}

/// What a compensator has seen and done since it was built or reset.
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct CompensatorStats {
    /// Measurements used (on time or late).
    pub measurements: u64,
    /// Of those, the late ones (taken before the current tick), replayed.
    pub late_measurements: u64,
    /// Measurements ignored: older than the newest one used.
    pub stale_measurements: u64,
    /// Measurements ignored: older than `max_measurement_age`.
    pub expired_measurements: u64,
    /// Measurements taken after the current tick (by at most
    /// `max_measurement_age`), kept until the loop reached their tick.
    pub early_measurements: u64,
    /// Inputs commanded or recorded.
    pub commands: u64,
    /// Ticks with no command (after the first), whose input the line held from the tick before.
    pub held_ticks: u64,
    /// `measure` calls (with `time_calls`).
    pub measure_time: CallTimes,
    /// `command` calls (with `time_calls`).
    pub command_time: CallTimes,
    /// The predictor's evaluations (always).
    pub predict_time: CallTimes,
}

/// The inputs of the last `cap` ticks, for replaying a late measurement:
/// per tick, the input commanded, the input that left the line, the line's
/// length before the command and how many steps the input was pushed for.
#[derive(Clone, Debug)]
struct CommandHistory {
    cap: usize,
    nv: usize,
    commanded: Vec<f64>,
    applied: Vec<f64>,
    line_len: Vec<usize>,
    repeats: Vec<usize>,
}

impl CommandHistory {
    fn new(cap: usize, nv: usize) -> Self {
        CommandHistory {
            cap,
            nv,
            commanded: vec![0.0; cap * nv],
            applied: vec![0.0; cap * nv],
            line_len: vec![0; cap],
            repeats: vec![0; cap],
        }
    }

    #[inline]
    fn slot(&self, tick: usize) -> usize {
        tick % self.cap
    }

    #[inline]
    fn store(&mut self, tick: usize, commanded: &[f64], applied: &[f64], line_len: usize, repeats: usize) {
        if self.cap == 0 {
            return;
        }
        let (s, n) = (self.slot(tick), self.nv);
        self.commanded[s * n..(s + 1) * n].copy_from_slice(commanded);
        self.applied[s * n..(s + 1) * n].copy_from_slice(applied);
        self.line_len[s] = line_len;
        self.repeats[s] = repeats;
    }

    fn applied(&self, tick: usize) -> &[f64] {
        let (s, n) = (self.slot(tick), self.nv);
        &self.applied[s * n..(s + 1) * n]
    }
}

/// Delay compensation for one loop: the delay line of the inputs sent, the
/// predictor, the flow of Ẑ between measurements and the plant's controller
/// (see the [module doc](self) for the contract). `P` is the predictor: a
/// boxed one by default, `&mut dyn Predictor` for a borrowed one. `S` is the
/// plant ([`Controlled`]): the robot ([`Model`], the default: computed torque
/// against a joint reference, [`new`](Compensator::new)) or any
/// [`System`] (its own controller, [`for_system`](Compensator::for_system)).
/// Every buffer is sized at construction: the calls of a tick allocate
/// nothing (`tests/no_alloc.rs`).
pub struct Compensator<'m, P = Box<dyn Predictor + Send>, S = Model>
where
    S: Controlled + 'm,
    P: Predictor<S>,
{
    /// The model's flow and the controller.
    side: S::Side<'m>,
    /// State size (2nv for a robot) and input size (nv).
    state_len: usize,
    input_len: usize,
    config: SimConfig,
    options: CompensatorOptions,
    predictor: P,
    compensates: bool,
    arrivals: Option<ArrivalSchedule>,
    /// The delay line now: the inputs the plant receives at the coming ticks.
    line: DelayLine,
    /// The line as it was at a late measurement's tick (reconstructed).
    past_line: DelayLine,
    history: CommandHistory,
    max_age_steps: usize,
    /// The input held before t = 0; `None`: the plant's holding input at the first measurement.
    initial_input: Option<Vec<f64>>,
    /// Ẑ at tick `z_tick`, when `ready`.
    z: Vec<f64>,
    z_scratch: Vec<f64>,
    z_tick: usize,
    ready: bool,
    /// Ẑ is at `next_tick − 1` and still has to flow under the last input.
    advance_pending: bool,
    last_sample_tick: usize,
    last_measurement_tick: Option<usize>,
    /// An early measurement (taken after the current tick), kept for its tick.
    early: Vec<f64>,
    early_tick: Option<usize>,
    /// An on-time measurement whose prediction is left to the caller
    /// ([`measure_deferred`](Compensator::measure_deferred)): its tick, and the measurement.
    deferred: Option<usize>,
    deferred_x: Vec<f64>,
    /// Whether anything was commanded (or recorded) since construction or reset.
    commanded: bool,
    /// The tick of the next command: inputs of ticks 0 .. next_tick − 1 are in the line.
    next_tick: usize,
    started: bool,
    u: Vec<f64>,
    /// `command_to`'s command before it is checked (a refused one leaves `u` as it was).
    trial: Vec<f64>,
    applied: Vec<f64>,
    /// The setpoint of [`command_to`](Compensator::command_to) (robot: 3nv).
    desired: Vec<f64>,
    stats: CompensatorStats,
    /// Online estimation of the model ([`adapt`](Compensator::adapt), robot only).
    adaptation: Option<Adaptation>,
    /// Online estimation of the delay ([`estimate_delay`](Compensator::estimate_delay)).
    delay_estimator: Option<DelayEstimator>,
    /// The input sent at the latest command: `u` itself, or with per-input
    /// delays each input's command held for N_max − N_c ticks.
    sent: Vec<f64>,
}

impl<'m, P: Predictor<S>, S: Controlled + 'm> std::fmt::Debug for Compensator<'m, P, S> {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("Compensator")
            .field("predictor", &self.predictor.name())
            .field("next_tick", &self.next_tick)
            .field("ready", &self.ready)
            .field("stats", &self.stats)
            .finish()
    }
}

impl<P: Predictor> Compensator<'static, P> {
    /// A compensator that shares its model (to live in another thread, or in Python).
    pub fn shared(
        model: Arc<Model>,
        config: &SimConfig,
        reference: Option<Reference>,
        predictor: P,
        options: &CompensatorOptions,
    ) -> Result<Self> {
        Compensator::with_model(ModelRef::Shared(model), config, reference, predictor, options)
    }
}

impl<'m, P: Predictor> Compensator<'m, P> {
    /// A compensator for `model` (the robot the controller and predictor
    /// believe in) under `config` (dt, delay and its variation, gains, clip,
    /// predictor step, guard). `reference`: the desired trajectory of
    /// [`command`](Self::command); `None` when setpoints come per call
    /// ([`command_to`](Self::command_to)) or the controller is the user's.
    /// Refuses an invalid config, a reference or predictor (model card) that
    /// does not fit the robot, and a varying delay the predictor cannot follow.
    pub fn new(
        model: &'m Model,
        config: &SimConfig,
        reference: Option<Reference>,
        predictor: P,
        options: &CompensatorOptions,
    ) -> Result<Self> {
        Compensator::with_model(ModelRef::Borrowed(model), config, reference, predictor, options)
    }

    fn with_model(
        model: ModelRef<'m>,
        config: &SimConfig,
        reference: Option<Reference>,
        predictor: P,
        options: &CompensatorOptions,
    ) -> Result<Self> {
        config.validate(&model)?;
        check_predictor(config, &predictor)?;
        if let Some(r) = &reference {
            if r.nv() != model.nv() {
                return Err(NopError::Shape { what: "reference joints".into(), expected: model.nv(), got: r.nv() });
            }
        }
        check_options(config, options)?;
        let controller = ComputedTorque::new(config.kp, config.kd, config.torque_limits(&model));
        let mut dynamics = Dynamics::with_model(model, config.dt);
        // A model with stiff joint friction: the prediction and the flow of Ẑ sub-step it as stably as the plant.
        if dynamics.model.apply_joint_friction {
            dynamics.substeps = dynamics.model.stable_substeps(config.dt)?;
        }
        let n = dynamics.model.nv();
        Compensator::build(RobotSide { dynamics, controller, reference }, config, predictor, options, 3 * n)
    }
}

impl<'m, P: Predictor<S>, S: System + 'm> Compensator<'m, P, S> {
    /// A compensator for any [`System`]: `system` is the model the
    /// predictor and the system's own controller κ believe in, `config` the
    /// loop's dt, delay and its variation, predictor step and guard.
    /// [`command`](Self::command) sends κ(Ẑ, t + D); there is no
    /// [`command_to`](Self::command_to) (a system's setpoints are its
    /// controller's). Refuses an invalid config or system, a predictor (model
    /// card) that does not fit the system, and a varying delay the predictor
    /// cannot follow.
    pub fn for_system(system: &'m S, config: &SimConfig, predictor: P, options: &CompensatorOptions) -> Result<Self> {
        system.validate(config)?;
        check_predictor(config, &predictor)?;
        check_options(config, options)?;
        Compensator::build(Flow::new(system, config.dt), config, predictor, options, 0)
    }
}

impl<'m, P: Predictor<S>, S: Controlled + 'm> Compensator<'m, P, S> {
    /// Everything a tick needs, sized once, around the plant's `side`;
    /// `desired_len`: the size of a `command_to` setpoint.
    fn build(side: S::Side<'m>, config: &SimConfig, mut predictor: P, options: &CompensatorOptions, desired_len: usize) -> Result<Self> {
        let model = S::model(&side);
        predictor.prepare(model, config, S::reference(&side))?;
        let (w, n, dt) = (model.state_len(), model.input_len(), config.dt);
        let max_age_steps = (options.max_measurement_age / dt).round() as usize;
        let arrivals = (!config.delay_variation.is_constant())
            .then(|| ArrivalSchedule::new(&config.delay_variation, config.delay, dt, config.steps()));
        let zeros = vec![0.0; n];
        let line = match &arrivals {
            None => DelayLine::new(config.delay_steps(), &zeros),
            Some(a) => DelayLine::with_capacity(a.capacity, a.arrival[0], &zeros),
        };
        let past_line = DelayLine::with_capacity(line.capacity(), 0, &zeros);
        Ok(Compensator {
            side,
            state_len: w,
            input_len: n,
            config: config.clone(),
            options: options.clone(),
            compensates: predictor.compensates(),
            predictor,
            arrivals,
            line,
            past_line,
            history: CommandHistory::new(max_age_steps, n),
            max_age_steps,
            initial_input: None,
            z: vec![0.0; w],
            z_scratch: vec![0.0; w],
            z_tick: 0,
            ready: false,
            advance_pending: false,
            last_sample_tick: 0,
            last_measurement_tick: None,
            early: vec![0.0; w],
            early_tick: None,
            deferred: None,
            deferred_x: vec![0.0; w],
            commanded: false,
            next_tick: 0,
            started: false,
            u: vec![0.0; n],
            trial: vec![0.0; n],
            applied: vec![0.0; n],
            desired: vec![0.0; desired_len],
            stats: CompensatorStats::default(),
            adaptation: None,
            delay_estimator: None,
            sent: vec![0.0; n],
        })
    }

    /// State size (2nv for a robot).
    pub fn state_len(&self) -> usize {
        self.state_len
    }

    /// Input size (nv for a robot).
    pub fn input_len(&self) -> usize {
        self.input_len
    }

    /// The plant's side: the model's flow and the controller (the robot's
    /// [`RobotSide`], a system's [`Flow`]).
    pub fn side(&self) -> &S::Side<'m> {
        &self.side
    }

    /// The input that holds the plant at the state `x` (length
    /// [`state_len`](Self::state_len)): the robot's gravity compensation at q,
    /// clipped; a system's [`System::hold_input`].
    pub fn holding_input_at(&mut self, x: &[f64]) -> Result<Vec<f64>> {
        check_len("x", x.len(), self.state_len)?;
        let mut hold = vec![0.0; self.input_len];
        S::hold(&mut self.side, x, &mut hold)?;
        Ok(hold)
    }

    /// The input held before t = 0 (the delay line's first contents, length
    /// nv): what the plant received before the compensator started. By
    /// default, gravity compensation at the first measurement's q, clipped.
    /// Only before the first call.
    pub fn set_initial_input(&mut self, u: &[f64]) -> Result<()> {
        check_len("initial_input", u.len(), self.input_len)?;
        check_finite("initial_input", u)?;
        if self.started {
            return Err(NopError::input("initial_input", "set before the first measure, command or record call (or after reset())"));
        }
        match &mut self.initial_input {
            Some(held) => held.copy_from_slice(u),
            None => self.initial_input = Some(u.to_vec()),
        }
        self.line.fill(u);
        if let Some(e) = self.delay_estimator.as_mut() {
            e.set_initial(u);
        }
        Ok(())
    }

    /// The online estimator, when [`adapt`](Self::adapt) was called.
    pub fn adaptation(&self) -> Option<&Adaptation> {
        self.adaptation.as_ref()
    }

    /// One adaptation update from the measurement `x` at tick k (used, and the line brought to k).
    fn adapt_at(&mut self, k: usize, x: &[f64]) -> Result<()> {
        let Some(a) = self.adaptation.as_mut() else { return Ok(()) };
        let (n, dt) = (self.input_len, self.config.dt);
        let sum = a.sum_now();
        // A late measurement: take back what the plant received since it was taken.
        for tick in k..self.next_tick {
            let u = self.history.applied(tick);
            for j in 0..n {
                sum[j] -= dt * u[j];
            }
        }
        S::observe(&mut self.side, a, k, x)
    }

    /// One delay-estimate update from the measurement `x` at tick k; a changed
    /// delay rebuilds the line (Ẑ is predicted from the measurement next).
    fn estimate_at(&mut self, k: usize, x: &[f64]) -> Result<()> {
        let Some(e) = self.delay_estimator.as_mut() else { return Ok(()) };
        if e.update(S::flow(&mut self.side), k, x) {
            e.fill_line(self.next_tick, &mut self.line);
        }
        Ok(())
    }

    /// Estimate the input delay online within `options`' range, `config.delay`
    /// the first guess (see [`crate::sim::delay_estimate`]): at each measurement
    /// the estimate moves, the delay line is rebuilt at the delay's whole
    /// ticks, and commands target t + N̂·dt. With `per_input`, each input has its
    /// own delay and its command is held N_max − N_c ticks before it is sent
    /// ([`command`](Self::command) returns what to send). Only before the first
    /// call; refused with a varying delay (known to the predictor) or online
    /// adaptation, and `per_input` with a controller of the user's own
    /// ([`record`](Self::record)).
    pub fn estimate_delay(&mut self, options: &DelayEstimateOptions) -> Result<()> {
        if self.started {
            return Err(NopError::input("delay_range", "set before the first measure, command or record call (or after reset())"));
        }
        if self.arrivals.is_some() {
            return Err(NopError::config(
                "delay_variation",
                self.config.delay_variation.kind(),
                "a constant first guess when the delay is estimated (delay_range)",
            ));
        }
        if self.adaptation.is_some() {
            return Err(NopError::config(
                "adapt",
                true,
                "no online adaptation of the model while the delay is estimated (delay_range): one at a time",
            ));
        }
        if !self.compensates || !self.predictor.handles_varying_delay() {
            return Err(NopError::config(
                "predictor",
                self.predictor.name(),
                "a predictor that follows a changing delay when the delay is estimated (delay_range): \"numerical\", or \"case2\" with a delay-input model (one trained with the delay as an input)",
            ));
        }
        let mut estimator = DelayEstimator::new(options, &self.config, self.state_len, self.input_len, self.max_age_steps)?;
        let fill = self.initial_input.clone().unwrap_or_else(|| self.line.get(0).to_vec());
        estimator.set_initial(&fill);
        let len = estimator.horizon_steps();
        self.line = DelayLine::with_capacity(estimator.max_steps(), len, &fill);
        self.past_line = DelayLine::with_capacity(estimator.max_steps(), 0, &fill);
        self.delay_estimator = Some(estimator);
        Ok(())
    }

    /// The delay estimator, when [`estimate_delay`](Self::estimate_delay) was called.
    pub fn delay_estimator(&self) -> Option<&DelayEstimator> {
        self.delay_estimator.as_ref()
    }

    /// The input sent at the latest command (length nv): what the plant
    /// receives D later. The command itself, except with per-input delays.
    pub fn sent(&self) -> &[f64] {
        &self.sent
    }

    /// The configuration.
    pub fn config(&self) -> &SimConfig {
        &self.config
    }

    /// The options.
    pub fn options(&self) -> &CompensatorOptions {
        &self.options
    }

    /// The predictor.
    pub fn predictor(&self) -> &P {
        &self.predictor
    }

    /// The tick of t (its nearest k with t_k = k·dt).
    pub fn tick_of(&self, t: f64) -> Result<usize> {
        if !(t.is_finite() && t >= 0.0) {
            return Err(NopError::input("t", format!("a finite time ≥ 0 s, got {t}")));
        }
        let k = (t / self.config.dt).round();
        if k > u32::MAX as f64 {
            return Err(NopError::input("t", format!("a time below {} s, got {t}", u32::MAX as f64 * self.config.dt)));
        }
        Ok(k as usize)
    }

    /// A measurement `x` = [q, q̇] (length 2nv) taken at time `t` (s) has
    /// arrived. Returns whether it was used, or kept for its tick (an early
    /// one, at most `max_measurement_age` after the current tick); a stale or
    /// expired one is ignored and counted. Bad input (length, non-finite
    /// values, a time before 0, a time further ahead of the current tick than
    /// `max_measurement_age`) is an error that changes nothing.
    pub fn measure(&mut self, t: f64, x: &[f64]) -> Result<bool> {
        let start = self.options.time_calls.then(Instant::now);
        let tick = self.tick_of(t)?;
        let used = self.measure_at_step(tick, x);
        if let Some(s) = start {
            self.stats.measure_time.add(s.elapsed().as_secs_f64());
        }
        used
    }

    /// [`measure`](Self::measure) at tick `k` (t = k·dt).
    pub fn measure_at_step(&mut self, k: usize, x: &[f64]) -> Result<bool> {
        self.measure_inner(k, x, false)
    }

    /// [`measure_at_step`](Self::measure_at_step), except that the prediction of a measurement
    /// taken at the current tick is left to the caller, who may compute it with other
    /// compensators' in lanes (the vector env: [`Compensator::deferred_numerical`],
    /// [`complete_deferred_from`](Self::complete_deferred_from)); until then Ẑ is the one
    /// before it, and the next call that needs Ẑ (or measures) computes it here first, as
    /// `measure_at_step` would have. Every other case is `measure_at_step`'s.
    pub(crate) fn measure_deferred(&mut self, k: usize, x: &[f64]) -> Result<bool> {
        self.measure_inner(k, x, true)
    }

    fn measure_inner(&mut self, k: usize, x: &[f64], defer: bool) -> Result<bool> {
        self.complete_deferred()?;
        check_len("measurement", x.len(), self.state_len)?;
        check_finite("measurement", x)?;
        self.check_tick(k)?;
        if self.last_measurement_tick.is_some_and(|last| k <= last) {
            self.stats.stale_measurements += 1;
            return Ok(false);
        }
        if k < self.next_tick && self.next_tick - k > self.max_age_steps {
            self.stats.expired_measurements += 1;
            return Ok(false);
        }
        if k > self.next_tick && self.commanded {
            return self.keep_early(k, x);
        }
        self.start(x)?;
        if k > self.next_tick {
            self.hold_until(k)?;
        }
        self.adapt_at(k, x)?;
        self.estimate_at(k, x)?;
        if k == self.next_tick {
            if defer {
                self.deferred_x.copy_from_slice(x);
                self.deferred = Some(k);
                return Ok(true);
            }
            self.predict_into_scratch(x, k, false)?;
            self.advance_pending = false;
        } else {
            match self.delay_estimator.as_mut() {
                Some(e) => e.fill_line(k, &mut self.past_line),
                None => self.rebuild_past_line(k),
            }
            self.predict_into_scratch(x, k, true)?;
            self.stats.late_measurements += 1;
            // Flow forward as the loop would have since tick k.
            for tick in k..self.next_tick {
                let since = tick + 1 - k;
                let (s, n) = (self.history.slot(tick), self.input_len);
                for _ in 0..self.history.repeats[s] {
                    let u = &self.history.commanded[s * n..(s + 1) * n];
                    self.predictor.advance(S::flow(&mut self.side), &mut self.z_scratch, u, since)?;
                }
            }
            self.advance_pending = false;
        }
        self.take_prediction(k);
        Ok(true)
    }

    /// The prediction from the measurement at tick k, in `z_scratch`, becomes Ẑ.
    #[inline]
    fn take_prediction(&mut self, k: usize) {
        std::mem::swap(&mut self.z, &mut self.z_scratch);
        self.z_tick = self.next_tick;
        self.ready = true;
        self.last_sample_tick = k;
        self.last_measurement_tick = Some(k);
        self.stats.measurements += 1;
    }

    /// A deferred measurement's prediction ([`measure_deferred`](Self::measure_deferred)),
    /// computed here as `measure_at_step` computes it.
    #[inline]
    fn complete_deferred(&mut self) -> Result<()> {
        let Some(k) = self.deferred.take() else { return Ok(()) };
        let x = std::mem::take(&mut self.deferred_x);
        let predicted = self.predict_into_scratch(&x, k, false);
        self.deferred_x = x;
        predicted?;
        self.advance_pending = false;
        self.take_prediction(k);
        Ok(())
    }

    /// A deferred measurement's prediction written by the caller: `write` receives Ẑ's buffer
    /// (the state's length) and writes the predictor's P(X, line) into it. Nothing happens
    /// without a deferred measurement. Not timed (`stats.predict_time` counts this
    /// compensator's own evaluations).
    pub(crate) fn complete_deferred_from(&mut self, write: impl FnOnce(&mut [f64])) {
        let Some(k) = self.deferred.take() else { return };
        write(&mut self.z_scratch);
        self.advance_pending = false;
        self.take_prediction(k);
    }

    /// A measurement taken at tick k after the current tick: kept for its tick
    /// (the newest early one; an older one is stale), or refused when further
    /// ahead than `max_measurement_age`.
    fn keep_early(&mut self, k: usize, x: &[f64]) -> Result<bool> {
        let ahead = k - self.next_tick;
        if ahead > self.max_age_steps {
            let dt = self.config.dt;
            return Err(NopError::input(
                "t",
                format!(
                    "a measurement taken at most max_measurement_age = {} s after the current tick {} (t = {} s, the next command), got t = {} s (tick {k}, {} s ahead): is the plant's clock ahead of the loop's? If the loop missed its ticks, call predict(t) or command(t) at the current time first (the last input is held over the missed ticks)",
                    self.options.max_measurement_age,
                    self.next_tick,
                    self.next_tick as f64 * dt,
                    k as f64 * dt,
                    ahead as f64 * dt
                ),
            ));
        }
        if self.early_tick.is_some_and(|e| k <= e) {
            self.stats.stale_measurements += 1;
            return Ok(false);
        }
        if self.early_tick.is_some() {
            self.stats.stale_measurements += 1; // the early one it replaces is never used
        }
        self.early.copy_from_slice(x);
        self.early_tick = Some(k);
        self.stats.early_measurements += 1;
        Ok(true)
    }

    /// The predictor at tick k from `x`, into `z_scratch`, timed; `past`: from the reconstructed line.
    fn predict_into_scratch(&mut self, x: &[f64], k: usize, past: bool) -> Result<()> {
        let t = k as f64 * self.config.dt;
        let line = if past { &self.past_line } else { &self.line };
        let start = Instant::now();
        let result = self.predictor.predict(S::flow(&mut self.side), x, line, t, &mut self.z_scratch);
        self.stats.predict_time.add(start.elapsed().as_secs_f64());
        result
    }

    /// The delay line as it was at tick k < next_tick: the inputs the plant
    /// received at k .. next_tick − 1 (from the history), then the front of today's line.
    fn rebuild_past_line(&mut self, k: usize) {
        let len = self.history.line_len[self.history.slot(k)];
        self.past_line.clear();
        for i in 0..len {
            let tick = k + i;
            if tick < self.next_tick {
                self.past_line.append(self.history.applied(tick));
            } else {
                self.past_line.append(self.line.get(tick - self.next_tick));
            }
        }
    }

    /// Ẑ at tick `k` (t = k·dt): the flow under the inputs sent, from the
    /// latest measurement. For a loop with its own controller, before
    /// [`record`](Self::record) of the same tick.
    pub fn predict(&mut self, t: f64) -> Result<&[f64]> {
        let k = self.tick_of(t)?;
        self.predict_at_step(k)
    }

    /// [`predict`](Self::predict) at tick k.
    pub fn predict_at_step(&mut self, k: usize) -> Result<&[f64]> {
        self.bring_to(k)?;
        Ok(&self.z)
    }

    /// Bring Ẑ to tick k ≥ next_tick, holding the last input over missed ticks, and check it.
    #[inline]
    fn bring_to(&mut self, k: usize) -> Result<()> {
        self.complete_deferred()?;
        if !self.ready {
            return Err(NopError::input("predict", "a measurement first: Ẑ starts from the first measure() call"));
        }
        self.check_order(k)?;
        self.check_tick(k)?;
        if let Some(e) = self.early_tick.filter(|&e| e <= k) {
            // An early measurement's tick has come: used as if it arrived then.
            self.early_tick = None;
            if e > self.next_tick {
                self.hold_until(e)?;
            }
            let x = std::mem::take(&mut self.early);
            let used = if self.ready { self.measure_at_step(e, &x) } else { Ok(false) };
            self.early = x;
            used?;
        }
        if k > self.next_tick {
            let gap = k - self.next_tick;
            self.hold_until(k)?;
            if !self.ready {
                let dt = self.config.dt;
                return Err(NopError::input(
                    "t",
                    format!(
                        "a measurement at t = {} s first: no command for {gap} ticks ({} s) before it, more than {} ticks: the last input was held over them and the prediction dropped (it is not flowed open loop that long); call measure(t, x) at this tick, then command",
                        k as f64 * dt,
                        gap as f64 * dt,
                        crate::limits::MAX_FLOWED_GAP_STEPS
                    ),
                ));
            }
        }
        if self.advance_pending {
            let since = self.next_tick - self.last_sample_tick;
            for _ in 0..self.repeats(self.next_tick - 1) {
                self.predictor.advance(S::flow(&mut self.side), &mut self.z, &self.u, since)?;
            }
            self.advance_pending = false;
            self.z_tick = self.next_tick;
        }
        self.check_prediction(k)
    }

    /// The input to send at time `t` (s), once per control tick:
    /// `u = κ(Ẑ, t + D)` against the reference, recorded in the delay line.
    pub fn command(&mut self, t: f64) -> Result<&[f64]> {
        let start = self.options.time_calls.then(Instant::now);
        let k = self.tick_of(t)?;
        self.command_at_step(k)?;
        if let Some(s) = start {
            self.stats.command_time.add(s.elapsed().as_secs_f64());
        }
        Ok(&self.sent)
    }

    /// [`command`](Self::command) at tick k.
    #[inline]
    pub fn command_at_step(&mut self, k: usize) -> Result<&[f64]> {
        S::check_command(&self.side)?;
        if let Some(r) = S::reference(&self.side) {
            r.check_covers(self.target_time(k), "the command's target t + D")?;
        }
        self.bring_to(k)?;
        let target = self.target_time(k);
        S::command(&mut self.side, &self.z, target, &mut self.u);
        self.push(k);
        Ok(&self.sent)
    }

    /// Record the input `u` (length nv) sent at time `t` by a controller of
    /// the user's own (after [`predict`](Self::predict) of that tick).
    pub fn record(&mut self, t: f64, u: &[f64]) -> Result<()> {
        check_len("u", u.len(), self.input_len)?;
        check_finite("u", u)?;
        let k = self.tick_of(t)?;
        if !self.ready {
            return Err(NopError::input("record", "a measurement first: Ẑ starts from the first measure() call"));
        }
        if self.delay_estimator.as_ref().is_some_and(|e| e.groups() > 1) {
            return Err(NopError::input(
                "record",
                "per-input delays are compensated by holding each input's command: use command() or command_to(), not record()",
            ));
        }
        self.bring_to(k)?;
        self.u.copy_from_slice(u);
        self.push(k);
        Ok(())
    }

    /// The reference time of tick k's command: t_k + D (with a varying delay,
    /// the arrival time σ_k), or t_k without compensation.
    #[inline]
    fn target_time(&self, k: usize) -> f64 {
        let t = k as f64 * self.config.dt;
        if !self.compensates {
            return t;
        }
        if let Some(e) = &self.delay_estimator {
            return t + e.horizon_steps() as f64 * self.config.dt;
        }
        match &self.arrivals {
            None => t + self.config.delay,
            Some(a) => {
                // Written as t + D_0 + (σ_k − k − N)·dt so that a constant profile is bit-identical.
                let extra = (a.arrival[k] - k) as f64 - self.config.delay_steps() as f64;
                t + self.config.delay + extra * self.config.dt
            }
        }
    }

    /// How many steps the input of tick k is pushed for (1 with a constant delay).
    #[inline]
    fn repeats(&self, k: usize) -> usize {
        match &self.arrivals {
            None => 1,
            Some(a) => a.repeats(k),
        }
    }

    /// `self.u` into the line at tick k (= next_tick); the input leaving it is `applied`.
    #[inline]
    fn push(&mut self, k: usize) {
        let len_before = self.line.len();
        let repeats = self.repeats(k);
        if self.arrivals.is_none() {
            self.line.push(&self.u, &mut self.applied);
        } else {
            self.line.push_repeated(&self.u, repeats, &mut self.applied);
        }
        match self.delay_estimator.as_mut() {
            Some(e) => e.push(k, &self.u, &mut self.sent),
            None => self.sent.copy_from_slice(&self.u),
        }
        self.history.store(k, &self.u, &self.applied, len_before, repeats);
        if let Some(a) = self.adaptation.as_mut() {
            a.accumulate(&self.applied);
        }
        self.next_tick = k + 1;
        self.advance_pending = true;
        self.stats.commands += 1;
        self.commanded = true;
    }

    /// Hold the last input over the ticks next_tick .. k − 1 (no command came).
    fn hold_until(&mut self, k: usize) -> Result<()> {
        let commanded = self.commanded;
        let long = crate::limits::MAX_FLOWED_GAP_STEPS.max(self.line.capacity() + self.history.cap);
        if k - self.next_tick > long {
            self.hold_long(k);
            return Ok(());
        }
        if self.ready && self.advance_pending {
            // Ẑ first catches up with the last input commanded.
            self.bring_to(self.next_tick)?;
        }
        if self.next_tick == 0 {
            self.u.copy_from_slice(self.initial_input.as_deref().unwrap_or(&self.applied));
        }
        while self.next_tick < k {
            let tick = self.next_tick;
            self.push(tick);
            self.stats.commands -= 1;
            if commanded {
                self.stats.held_ticks += 1;
            }
            if self.ready {
                let since = self.next_tick - self.last_sample_tick;
                for _ in 0..self.repeats(tick) {
                    self.predictor.advance(S::flow(&mut self.side), &mut self.z, &self.u, since)?;
                }
                self.advance_pending = false;
                self.z_tick = self.next_tick;
            }
        }
        self.commanded = commanded;
        Ok(())
    }

    /// [`hold_until`](Self::hold_until) over a gap longer than
    /// `MAX_FLOWED_GAP_STEPS` and the line and history: the held input fills
    /// the line once (at the length a varying delay's schedule gives tick k),
    /// the history keeps its last ticks, the delay estimator's rings take the
    /// gap at once ([`DelayEstimator::hold`]), the adaptation's sum takes it in
    /// one update, and Ẑ is dropped. The work is the line's and the history's
    /// length, not the gap's.
    fn hold_long(&mut self, k: usize) {
        let gap = k - self.next_tick;
        if self.next_tick == 0 {
            self.u.copy_from_slice(self.initial_input.as_deref().unwrap_or(&self.applied));
        }
        // gap > the line's capacity + the history's: every tick the history keeps received `u`.
        let len = self.line.len();
        if let Some(a) = self.adaptation.as_mut() {
            // What left the line over the gap (one input a tick): its contents, then the held input.
            for i in 0..len {
                a.accumulate(self.line.get(i));
            }
            a.accumulate_times(&self.u, gap - len);
        }
        // Before tick t's push a varying delay's line holds σ_t − t inputs (σ: the arrival schedule).
        let line_len = |arrivals: &Option<ArrivalSchedule>, t: usize| arrivals.as_ref().map_or(len, |a| a.arrival[t] - t);
        self.line.refill(line_len(&self.arrivals, k), &self.u);
        self.applied.copy_from_slice(&self.u);
        match self.delay_estimator.as_mut() {
            Some(e) => e.hold(k, &self.u, &mut self.sent),
            None => self.sent.copy_from_slice(&self.u),
        }
        for tick in k - gap.min(self.history.cap)..k {
            let repeats = self.repeats(tick);
            self.history.store(tick, &self.u, &self.u, line_len(&self.arrivals, tick), repeats);
        }
        if self.commanded {
            self.stats.held_ticks += gap as u64;
        }
        self.next_tick = k;
        self.ready = false;
        self.advance_pending = false;
        self.z_tick = k;
    }

    /// Refuse tick k when it is before the current tick or beyond a varying delay's schedule.
    #[inline]
    fn check_tick(&self, k: usize) -> Result<()> {
        if let Some(a) = &self.arrivals {
            if k + 1 >= a.arrival.len() {
                return Err(NopError::config(
                    "duration",
                    self.config.duration,
                    format!("a duration beyond t = {} s: a varying delay's schedule covers config.duration", k as f64 * self.config.dt),
                ));
            }
        }
        Ok(())
    }

    /// Refuse a tick before the current one (nothing changes).
    #[inline]
    fn check_order(&self, k: usize) -> Result<()> {
        if k < self.next_tick {
            let dt = self.config.dt;
            let what = if k + 1 == self.next_tick { "two commands in one tick" } else { "time going backwards" };
            return Err(NopError::input(
                "t",
                format!(
                    "a tick ≥ {} (t = {} s): {what}, tick {k} (t = {} s) is already commanded",
                    self.next_tick,
                    self.next_tick as f64 * dt,
                    k as f64 * dt
                ),
            ));
        }
        Ok(())
    }

    /// Ẑ must be finite and within the plant's bounds (a robot's max_velocity) before a command is computed from it.
    #[inline]
    fn check_prediction(&self, k: usize) -> Result<()> {
        S::check_prediction(&self.side, &self.z, &self.config, k)
    }

    /// The first call: fill the line with the initial input (by default, hold at the measurement's q).
    fn start(&mut self, x: &[f64]) -> Result<()> {
        if self.started {
            return Ok(());
        }
        if self.initial_input.is_none() {
            // Into `applied` (what the plant received before t = 0): no allocation.
            S::hold(&mut self.side, x, &mut self.applied)?;
            self.line.fill(&self.applied);
            if let Some(e) = self.delay_estimator.as_mut() {
                e.set_initial(&self.applied);
            }
        }
        self.started = true;
        Ok(())
    }

    /// Ẑ(t_k) of the latest tick it was brought to (length 2nv); `None` before the first measurement.
    pub fn predicted_state(&self) -> Option<&[f64]> {
        self.ready.then_some(&self.z[..])
    }

    /// The tick Ẑ refers to.
    pub fn predicted_step(&self) -> usize {
        self.z_tick
    }

    /// The tick of the next command (the current tick).
    pub fn next_step(&self) -> usize {
        self.next_tick
    }

    /// The latest input commanded (length nv).
    pub fn last_command(&self) -> &[f64] {
        &self.u
    }

    /// The input that left the delay line at the latest command: what the
    /// plant receives now if the line models its channel exactly (nop's
    /// simulation uses it so).
    pub fn applied(&self) -> &[f64] {
        &self.applied
    }

    /// A varying delay's arrival schedule over `config.duration` (`None` for a constant delay).
    pub fn arrivals(&self) -> Option<&ArrivalSchedule> {
        self.arrivals.as_ref()
    }

    /// The delay line: the inputs the plant receives at the coming ticks, oldest first.
    pub fn delay_line(&self) -> &DelayLine {
        &self.line
    }

    /// Counts and call timings.
    pub fn stats(&self) -> &CompensatorStats {
        &self.stats
    }

    /// The predictor's own counts (a guard's fallbacks, ...), by name.
    pub fn predictor_stats(&self) -> Vec<(&'static str, f64)> {
        self.predictor.stats()
    }

    /// Back to the state after construction: an empty history, the
    /// initial input in the line, Ẑ unset, counts zeroed (the predictor's too).
    pub fn reset(&mut self) -> Result<()> {
        if let Some(a) = self.adaptation.as_mut() {
            S::reset_adaptation(&mut self.side, a);
        }
        self.predictor.prepare(S::model(&self.side), &self.config, S::reference(&self.side))?;
        // The line as `new` built it, in place: a reset allocates nothing (tests/no_alloc.rs).
        let len = match (&self.arrivals, &self.delay_estimator) {
            (_, Some(e)) => e.horizon_steps_at_start(),
            (None, None) => self.config.delay_steps(),
            (Some(a), None) => a.arrival[0],
        };
        match &self.initial_input {
            Some(hold) => self.line.refill(len, hold),
            None => self.line.refill_constant(len, 0.0),
        }
        if let Some(e) = self.delay_estimator.as_mut() {
            match &self.initial_input {
                Some(hold) => e.reset(hold),
                None => {
                    self.z_scratch.fill(0.0);
                    e.reset(&self.z_scratch[..self.input_len]);
                }
            }
        }
        self.ready = false;
        self.started = false;
        self.advance_pending = false;
        self.z_tick = 0;
        self.next_tick = 0;
        self.last_sample_tick = 0;
        self.last_measurement_tick = None;
        self.early_tick = None;
        self.deferred = None;
        self.commanded = false;
        self.stats = CompensatorStats::default();
        Ok(())
    }

    /// Consume it, returning the predictor.
    pub fn into_predictor(self) -> P {
        self.predictor
    }
}

/// The robot's own calls: online adaptation, the model, setpoints per call.
impl<P: Predictor> Compensator<'_, P> {
    /// Adapt the model online (see [`crate::sim::adaptation`]): from each
    /// measurement on, the inertial parameters of `options.links` (and the
    /// damping) are estimated from the momentum balance over the interval
    /// since the previous one, and every physical estimate is written into the
    /// model the controller and the predictor use (a copy of the model given
    /// at construction, made here). Only before the first call; refused with a
    /// varying delay (the line's releases are not one input per tick).
    pub fn adapt(&mut self, options: &AdaptationOptions) -> Result<()> {
        if self.started {
            return Err(NopError::input("adapt", "call it before the first measure, command or record call (or after reset())"));
        }
        if self.arrivals.is_some() {
            return Err(NopError::config("delay_variation", self.config.delay_variation.kind(), "a constant delay for online adaptation"));
        }
        if self.delay_estimator.is_some() {
            return Err(NopError::config(
                "adapt",
                true,
                "no online adaptation of the model while the delay is estimated (delay_range): one at a time",
            ));
        }
        let dynamics = &mut self.side.dynamics;
        let adaptation = Adaptation::new(&dynamics.model, options, &self.config)?;
        dynamics.model.to_mut();
        dynamics.substeps = dynamics.substeps.max(adaptation.substeps());
        self.adaptation = Some(adaptation);
        Ok(())
    }

    /// Gravity compensation at `q`, within the torque limits: the input that
    /// holds the robot still (length nv).
    pub fn holding_input(&mut self, q: &[f64]) -> Result<Vec<f64>> {
        check_len("q", q.len(), self.nv())?;
        let mut hold = vec![0.0; self.input_len];
        Model::hold(&mut self.side, q, &mut hold)?;
        Ok(hold)
    }

    /// Joints nv (inputs have nv components, states 2nv).
    pub fn nv(&self) -> usize {
        self.input_len
    }

    /// The model robot.
    pub fn model(&self) -> &Model {
        &self.side.dynamics.model
    }

    /// The input to send at time `t` against the setpoint `desired` =
    /// [q_d, q̇_d, q̈_d] (length 3nv) at the time Ẑ predicts (t + D).
    pub fn command_to(&mut self, t: f64, desired: &[f64]) -> Result<&[f64]> {
        let start = self.options.time_calls.then(Instant::now);
        check_len("desired", desired.len(), 3 * self.nv())?;
        check_finite("desired", desired)?;
        let k = self.tick_of(t)?;
        self.bring_to(k)?;
        self.desired.copy_from_slice(desired);
        let RobotSide { dynamics, controller, .. } = &mut self.side;
        controller.command_to(&dynamics.model, &mut dynamics.data, &self.desired, &self.z, &mut self.trial);
        if let Some(j) = self.trial.iter().position(|u| !u.is_finite()) {
            // Finite but huge setpoints overflow κ (inf − inf): refused before anything is sent.
            let largest = desired.iter().fold(0.0_f64, |m, d| m.max(d.abs()));
            return Err(NopError::input(
                "desired",
                format!("a setpoint whose torque is finite: joint {j}'s command is {} (|desired| up to {largest:e})", self.trial[j]),
            ));
        }
        self.u.copy_from_slice(&self.trial);
        self.push(k);
        if let Some(s) = start {
            self.stats.command_time.add(s.elapsed().as_secs_f64());
        }
        Ok(&self.u)
    }
}

/// Ẑ flowed by a caller that flows several compensators of one model together, in lanes (the
/// vector env's groups of four arms): the numerical predictor's work of a tick, handed out only
/// when it is exactly what this compensator would compute itself, so that a caller computing it
/// with the same operations (`integrate_lines`, `DynamicsLanes`) leaves Ẑ bit-identical.
impl Compensator<'_, NumericalPredictor> {
    /// Whether Ẑ's flow is `model`'s (the very model, not an adapted copy).
    #[inline]
    fn flows_on(&self, model: &Model) -> bool {
        self.adaptation.is_none() && std::ptr::eq(&*self.side.dynamics.model, model)
    }

    /// A deferred measurement's prediction ([`measure_deferred`](Self::measure_deferred)) for
    /// the caller to compute, when Ẑ flows on `model`: the measurement, the delay line it is
    /// integrated over and the predictor's RK4 step in plant steps
    /// ([`NumericalPredictor::steps`]); the result goes to
    /// [`complete_deferred_from`](Self::complete_deferred_from).
    pub(crate) fn deferred_numerical(&self, model: &Model) -> Option<(&[f64], &DelayLine, usize)> {
        (self.deferred.is_some() && self.flows_on(model)).then(|| (&self.deferred_x[..], &self.line, self.predictor.steps()))
    }

    /// Ẑ and the last input commanded, when bringing Ẑ to tick k is one advance under that
    /// input and nothing else (as [`predict_at_step`](Self::predict_at_step) would take it) and
    /// Ẑ flows on `model`; the advanced Ẑ goes to [`complete_advance_from`](Self::complete_advance_from).
    pub(crate) fn due_advance(&self, k: usize, model: &Model) -> Option<(&[f64], &[f64])> {
        let due = self.ready
            && self.advance_pending
            && self.deferred.is_none()
            && k == self.next_tick
            && self.arrivals.is_none()
            && self.early_tick.is_none_or(|e| e > k)
            && self.flows_on(model);
        due.then(|| (&self.z[..], &self.u[..]))
    }

    /// The due advance computed by the caller: `write` receives Ẑ and replaces it with its RK4
    /// step under the last input (of the flow's [`flow_substeps`](Self::flow_substeps)), as
    /// the predictor's `advance` would.
    pub(crate) fn complete_advance_from(&mut self, write: impl FnOnce(&mut [f64])) {
        debug_assert!(self.advance_pending && self.deferred.is_none());
        write(&mut self.z);
        let dynamics = &mut self.side.dynamics;
        dynamics.dynamics_calls += 4 * dynamics.substeps.max(1) as u64;
        self.advance_pending = false;
        self.z_tick = self.next_tick;
    }

    /// The RK4 sub-steps of Ẑ's flow per plant step ([`Dynamics::substeps`]).
    pub(crate) fn flow_substeps(&self) -> usize {
        self.side.dynamics.substeps
    }
}

/// `max_measurement_age`: finite, ≥ 0, within the history limit.
fn check_options(config: &SimConfig, options: &CompensatorOptions) -> Result<()> {
    let age = options.max_measurement_age;
    if !(age.is_finite() && age >= 0.0) {
        return Err(NopError::config("max_measurement_age", age, "a finite number of seconds ≥ 0"));
    }
    let max_age_steps = (age / config.dt).round() as usize;
    if max_age_steps > crate::limits::MAX_DELAY_STEPS {
        return Err(NopError::config("max_measurement_age", age, format!("at most {} steps dt", crate::limits::MAX_DELAY_STEPS)));
    }
    Ok(())
}

/// A varying delay needs a predictor that follows it.
fn check_predictor<S: Plant, P: Predictor<S>>(config: &SimConfig, predictor: &P) -> Result<()> {
    if !config.delay_variation.is_constant() && !predictor.handles_varying_delay() {
        return Err(NopError::config(
            "delay_variation",
            config.delay_variation.kind(),
            format!(
                "a constant delay for the predictor '{}' (a varying one needs \"numerical\", \"none\" or \"case2\" with a delay-input model, one trained with the delay as an input)",
                predictor.name()
            ),
        ));
    }
    Ok(())
}
