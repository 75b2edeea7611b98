//! Online estimation of an input delay that is known only within a range,
//! one delay for all inputs or one per input.
//!
//! **Method: a bank of candidate delays scored against the measurements.**
//! Between two measurements X(t_j) and X(t_k) (k − j ≤ `max_interval`), the
//! plant model is integrated from X(t_j) under the inputs the plant received
//! if the delay were the current estimate N̂ (RK4 steps of `step`, the held
//! inputs entering through their moments): X̂_k. To first order in the
//! inputs, a delay d other than N̂ changes the end state by
//! B ΔS(d), where B = ∂f/∂u at the interval's midpoint (for a robot [0; M⁻¹],
//! by finite differences of the model's f, so any system works) and
//! ΔS_c(d) = dt Σ_{i=j}^{k−1} (u_c(i − d) − u_c(i − N̂_c)) is the change of
//! input impulse on input c, read in O(1) from prefix sums of the inputs sent.
//! The residual r = X_k − X̂_k is projected onto the inputs,
//! ρ = (BᵀB)⁻¹ Bᵀ r (a robot: ρ = M r_q̇, the momentum the inputs did not
//! explain), and every candidate d of the bank (each whole tick of
//! [min_delay, max_delay], or a coarser grid for very wide ranges) adds
//! (ρ − ΔS(d))ᵀ BᵀB (ρ − ΔS(d)) to its score (per input: the diagonal term of
//! its own input), the older scores fading with the time constant `memory`.
//!
//! The estimate is the minimum of the scores, normalised by the residual's
//! own scale, plus a weak Gaussian prior at the first guess (`config.delay`,
//! σ = half the range): with no excitation the scores stay flat and the
//! estimate holds the prior. The parabola through the minimum and its two
//! neighbours gives the fraction of a tick and the standard error (the
//! inverse curvature); the estimate is *determined* when that error is below
//! `determined_below`.
//!
//! **A jump** of the delay: a second bank fades with `change_memory`, and each
//! candidate keeps a CUSUM of its normalised evidence against the compensated
//! delay N̂, S_d ← max(0, S_d + scale (q(N̂) − q(d))), q the interval's score
//! increments. When the fast bank's minimum explains the recent measurements
//! better than N̂ by `change_threshold`, or when some S_d passes
//! `cusum_threshold`, d lies more than
//! [`CUSUM_APART`] ticks (plus three standard errors) from N̂ and the fast bank's
//! minimum has moved at least [`CUSUM_CONFIRM`] of the way towards d, the main
//! bank restarts from the fast one, whose memory of the time before the jump
//! then fades at once (`restart_memory`, growing back to `memory`).
//!
//! **Per input, jointly.** The residuals of the inputs are correlated (a robot's
//! ρ has covariance ∝ M², BᵀB = M⁻²), which the per-input banks, each scoring
//! its own diagonal term, ignore. A joint weighted least-squares fit of all the
//! delays, linearised about N̂ (ρ ≈ J (d − N̂), J_c = −dt Δu_c, the input's
//! change over the interval), weighs by the whole BᵀB; its estimates replace the
//! banks' where they are tighter and within three of the banks' standard errors
//! (+1 tick) of the banks' minima, and it restarts with a bank's restart or a
//! move of more than [`JOINT_RESTART_TICKS`].
//!
//! **Cost** per measurement: ⌈(k − j)/step⌉ RK4 steps (4 model evaluations
//! each), nv + 1 evaluations for B, one nv × nv Cholesky factorisation, and
//! two prefix-sum reads per candidate and input; nothing per tick but the
//! rings' writes. Nothing is allocated after construction.
//!
//! **Per input.** Distinct delays N_c are compensated by holding each
//! input's command for N_max − N_c ticks before it is sent, so that every
//! command reaches the plant N_max after it was computed: the compensator
//! then predicts over one horizon, N_max, as with a single delay.

use crate::declare_params;
use crate::dynamics::cholesky::{cholesky_in_place, cholesky_solve};
use crate::error::{NopError, Result};
use crate::limits;
use crate::sim::config::SimConfig;
use crate::sim::delay_line::DelayLine;
use crate::sim::integrator::Integrate;
use crate::sim::predictor::{integrate_line, StageInputs};

/// The fields of [`DelayEstimateOptions`], declared once (see [`crate::sim_config_fields`]).
#[macro_export]
macro_rules! delay_estimate_options_fields {
    ($callback:ident ! { $($extra:tt)* }) => {
        $callback! {
            { $($extra)* }
            /// Smallest delay the plant's input may have (the range's low end).
            min_delay: f64 = 0.05, "s";
            /// Largest delay the plant's input may have (the range's high end); the
            /// first guess is `config.delay`, which must lie in the range.
            max_delay: f64 = 0.5, "s";
            /// One delay per input (estimated and compensated each on its own) instead
            /// of one for all.
            per_input: bool = false, "-";
            /// Time constant of the scores' fading memory: longer averages the noise
            /// out, shorter follows a drifting delay sooner.
            memory: f64 = 2.0, "s";
            /// RK4 step of the model run between two measurements that scores the
            /// candidates; a whole multiple of dt.
            step: f64 = 0.01, "s";
            /// Longest gap between two measurements that is scored (a longer one is
            /// skipped, and counted: the first-order model of the delay's effect
            /// holds over short gaps).
            max_interval: f64 = 0.2, "s";
            /// The estimate is reported as determined when its standard error is below this.
            determined_below: f64 = 0.002, "s";
            /// Time constant of a second, fast-fading score bank: a jump of the delay restarts
            /// the main bank from it.
            change_memory: f64 = 0.2, "s";
            /// How much better (in squared standard deviations of the residual) the fast
            /// bank's minimum must explain the recent measurements than the main estimate
            /// does before the main bank restarts (0: never).
            change_threshold: f64 = 16.0, "-";
            /// A second jump detector (0: off), in the same units: each candidate's cumulative
            /// evidence against the compensated delay (a CUSUM) passing this restarts the main
            /// bank too, for a candidate more than [`CUSUM_APART`] ticks away towards which the
            /// fast bank's minimum has moved [`CUSUM_CONFIRM`] of the way.
            cusum_threshold: f64 = 30.0, "-";
            /// After a restart the main bank's memory grows back from this, by the time since
            /// the restart, up to `memory`: the fast bank's past from before the jump fades at
            /// once (`memory` or more: no regrowth).
            restart_memory: f64 = 0.02, "s";
            /// Gain of the filter on the states no input drives (a robot's q): the model
            /// run of the next interval starts from q̂ + gain·(q − q̂), q̂ the model's end
            /// state, instead of the measured q (1: as measured).
            position_filter: f64 = 0.3, "-";
            /// Per input: refine the score banks' estimates by a joint least-squares fit of all
            /// the delays at once (the inputs' residuals are correlated through BᵀB, which the
            /// banks, one per input, ignore), linearised about the compensated delays; false:
            /// each input's bank alone.
            joint: bool = true, "-";
            /// First guesses, one per input (with `per_input`) or one; empty: `config.delay`.
            first_guess: Vec<f64> = Vec::new(), "s";
            /// Estimate online; false compensates the first guesses as known delays
            /// (per-input delays that are told, not estimated).
            estimate: bool = true, "-";
        }
    };
}

delay_estimate_options_fields!(declare_params! {
    /// How a [`crate::sim::Compensator`] estimates an input delay it knows only
    /// within [`min_delay`](Self::min_delay), [`max_delay`](Self::max_delay)
    /// (see the [module doc](self)).
    pub struct DelayEstimateOptions;
    what = "delay estimate options";
});

/// Most candidate delays per input; a wider range is scored on a coarser grid.
pub const MAX_CANDIDATES: usize = 2001;

/// A compensated delay moving by more than this many ticks at once restarts the per-input
/// joint fit (linearised about the compensated delays).
pub const JOINT_RESTART_TICKS: usize = 20;

/// A CUSUM alarm counts when its candidate lies more than this many ticks (plus three standard
/// errors) from the compensated delay.
pub const CUSUM_APART: f64 = 10.0;

/// ... and when the fast bank's minimum has moved at least this fraction of the way there.
pub const CUSUM_CONFIRM: f64 = 0.3;

/// Counts of the estimator.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub struct DelayEstimateStats {
    /// Measurement intervals scored.
    pub updates: u64,
    /// Intervals not scored: longer than `max_interval`, or with an input that moves nothing.
    pub skipped: u64,
    /// Times the compensated delay (whole ticks) changed.
    pub changes: u64,
    /// Times the main score bank restarted from the fast one (a jump of the delay detected).
    pub restarts: u64,
}

/// The delay estimator of a compensator (see the [module doc](self)).
#[derive(Clone, Debug)]
pub struct DelayEstimator {
    options: DelayEstimateOptions,
    dt: f64,
    nv: usize,
    /// Estimated groups: nv per input, else 1.
    groups: usize,
    lo: usize,
    hi: usize,
    spacing: usize,
    candidates: usize,
    step_steps: usize,
    max_interval_steps: usize,
    /// Ring length in ticks of the three histories.
    cap: usize,
    commanded: Vec<f64>,
    sent: Vec<f64>,
    /// prefix[t mod cap] = Σ_{0 ≤ i < t} sent(i) (nv wide).
    prefix: Vec<f64>,
    initial: Vec<f64>,
    /// Ticks 0 .. newest − 1 are recorded.
    newest: usize,
    /// groups × candidates fading scores.
    scores: Vec<f64>,
    /// The same, fading with `change_memory`.
    fast: Vec<f64>,
    /// Per input, the joint fit's fading normal equations: A (nv × nv), b (nv), the residual's
    /// fading sum and degrees of freedom; the solution and the factor are scratch.
    joint_a: Vec<f64>,
    joint_b: Vec<f64>,
    joint_noise: f64,
    joint_dof: f64,
    joint_factor: Vec<f64>,
    joint_d: Vec<f64>,
    joint_slope: Vec<f64>,
    rounded_before: Vec<usize>,
    /// groups × candidates: the last interval's score increments, and each candidate's CUSUM of
    /// the normalised log-likelihood ratio against the compensated delay.
    increment: Vec<f64>,
    cusum: Vec<f64>,
    /// Per group: seconds since the main bank last restarted (infinite: never).
    since_restart: Vec<f64>,
    /// Per group: fading sum of the residual at the nominal, and its degrees of freedom.
    noise_sum: Vec<f64>,
    noise_dof: Vec<f64>,
    /// Per group: a floor under noise_sum, 10⁻¹² of the squared impulses sent (below it, a residual is rounding).
    noise_floor: Vec<f64>,
    /// Per group: the first guess, ticks.
    prior: Vec<f64>,
    prior_std: f64,
    /// Per group: the estimate in ticks (fractional), its whole ticks, its standard error in ticks.
    estimate: Vec<f64>,
    rounded: Vec<usize>,
    standard_error: Vec<f64>,
    previous: Option<usize>,
    previous_x: Vec<f64>,
    // Scratch, sized once.
    line: DelayLine,
    stage: StageInputs,
    row: Vec<f64>,
    z: Vec<f64>,
    x_mid: Vec<f64>,
    u_mid: Vec<f64>,
    u_plus: Vec<f64>,
    f0: Vec<f64>,
    f1: Vec<f64>,
    b: Vec<f64>,
    gram: Vec<f64>,
    /// The Cholesky factor of `gram` (a copy: BᵀB itself weighs the scores).
    factor: Vec<f64>,
    rho: Vec<f64>,
    ds: Vec<f64>,
    stats: DelayEstimateStats,
}

impl DelayEstimateOptions {
    /// Check the options against the loop's `config` (its `delay` is the first
    /// guess) for a plant of `input_len` inputs; every error names the field.
    pub fn validate(&self, config: &SimConfig, input_len: usize) -> Result<()> {
        let dt = config.dt;
        // Errors name `delay_range`, the argument users give (min_delay, max_delay).
        for value in [self.min_delay, self.max_delay] {
            if !(value.is_finite() && value >= 0.0) {
                return Err(NopError::config("delay_range", value, "finite delays ≥ 0 s, (lo, hi)"));
            }
            let steps = value / dt;
            if steps.round() > limits::MAX_DELAY_STEPS as f64 {
                return Err(NopError::config(
                    "delay_range",
                    value,
                    format!("at most {} steps of dt = {dt} s ({} s)", limits::MAX_DELAY_STEPS, limits::MAX_DELAY_STEPS as f64 * dt),
                ));
            }
        }
        if self.min_delay > self.max_delay {
            return Err(NopError::config_debug("delay_range", (self.min_delay, self.max_delay), "(lo, hi) with lo ≤ hi"));
        }
        let inside = |d: f64| d.is_finite() && d >= self.min_delay - 0.5 * dt && d <= self.max_delay + 0.5 * dt;
        if !inside(config.delay) {
            return Err(NopError::config(
                "delay",
                config.delay,
                format!("a first guess inside delay_range = ({}, {}) s", self.min_delay, self.max_delay),
            ));
        }
        let groups = if self.per_input { input_len } else { 1 };
        if !self.first_guess.is_empty() && self.first_guess.len() != groups {
            return Err(NopError::config_debug(
                "first_guess",
                &self.first_guess,
                format!("{groups} delay(s): one per estimated delay, or none"),
            ));
        }
        if let Some(d) = self.first_guess.iter().find(|&&d| !inside(d)) {
            return Err(NopError::config(
                "first_guess",
                d,
                format!("first guesses inside delay_range = ({}, {}) s", self.min_delay, self.max_delay),
            ));
        }
        if self.per_input && input_len < 2 {
            return Err(NopError::config(
                "per_input",
                true,
                format!("false for a plant with {input_len} input (one delay per input needs two or more)"),
            ));
        }
        if !(self.memory.is_finite() && self.memory > 0.0) {
            return Err(NopError::config("memory", self.memory, "a finite time > 0 s"));
        }
        let step = crate::limits::whole_steps_at_most("step", self.step, dt, limits::MAX_DELAY_STEPS)?;
        if step == 0 {
            return Err(NopError::config("step", self.step, format!("a whole multiple of dt = {dt} s, > 0")));
        }
        if !(self.max_interval.is_finite() && self.max_interval >= dt) || self.max_interval / dt > limits::MAX_DELAY_STEPS as f64 {
            return Err(NopError::config(
                "max_interval",
                self.max_interval,
                format!("a time in [dt, {} s]", limits::MAX_DELAY_STEPS as f64 * dt),
            ));
        }
        if !(self.change_memory.is_finite() && self.change_memory > 0.0) {
            return Err(NopError::config("change_memory", self.change_memory, "a finite time > 0 s"));
        }
        if !(self.restart_memory.is_finite() && self.restart_memory > 0.0) {
            return Err(NopError::config("restart_memory", self.restart_memory, "a finite time > 0 s"));
        }
        if !(self.cusum_threshold.is_finite() && self.cusum_threshold >= 0.0) {
            return Err(NopError::config("cusum_threshold", self.cusum_threshold, "a finite number ≥ 0 (0: off)"));
        }
        if !(self.change_threshold.is_finite() && self.change_threshold >= 0.0) {
            return Err(NopError::config("change_threshold", self.change_threshold, "a finite number ≥ 0 (0: never restart)"));
        }
        if !(self.position_filter > 0.0 && self.position_filter <= 1.0) {
            return Err(NopError::config("position_filter", self.position_filter, "a gain in (0, 1]"));
        }
        if !(self.determined_below.is_finite() && self.determined_below > 0.0) {
            return Err(NopError::config("determined_below", self.determined_below, "a finite time > 0 s"));
        }
        Ok(())
    }
}

impl DelayEstimator {
    /// An estimator for a plant of `state_len` states and `input_len` inputs
    /// under `config` (dt, the first guess `config.delay`); `history_steps`:
    /// how far back, beyond the range and the interval, inputs must be kept
    /// (a late measurement's age).
    pub fn new(
        options: &DelayEstimateOptions,
        config: &SimConfig,
        state_len: usize,
        input_len: usize,
        history_steps: usize,
    ) -> Result<Self> {
        options.validate(config, input_len)?;
        Ok(Self::new_unchecked(options, config, state_len, input_len, history_steps))
    }

    /// [`new`](Self::new) of options already checked.
    fn new_unchecked(options: &DelayEstimateOptions, config: &SimConfig, state_len: usize, input_len: usize, history_steps: usize) -> Self {
        let dt = config.dt;
        let (lo, hi) = ((options.min_delay / dt).round() as usize, (options.max_delay / dt).round() as usize);
        let groups = if options.per_input { input_len } else { 1 };
        let spacing = (hi - lo).div_ceil(MAX_CANDIDATES - 1).max(1);
        let candidates = (hi - lo) / spacing + 1;
        let max_interval_steps = (options.max_interval / dt).round() as usize;
        let cap = hi + max_interval_steps + history_steps + 2;
        let n = input_len;
        let prior: Vec<f64> = if options.first_guess.is_empty() {
            vec![config.delay_steps() as f64; groups]
        } else {
            options.first_guess.iter().map(|d| (d / dt).round()).collect()
        };
        let rounded: Vec<usize> = prior.iter().map(|p| *p as usize).collect();
        DelayEstimator {
            options: options.clone(),
            dt,
            nv: n,
            groups,
            lo,
            hi,
            spacing,
            candidates,
            step_steps: (options.step / dt).round() as usize,
            max_interval_steps,
            cap,
            commanded: vec![0.0; cap * n],
            sent: vec![0.0; cap * n],
            prefix: vec![0.0; cap * n],
            initial: vec![0.0; n],
            newest: 0,
            scores: vec![0.0; groups * candidates],
            fast: vec![0.0; groups * candidates],
            joint_a: vec![0.0; n * n],
            joint_b: vec![0.0; n],
            joint_noise: 0.0,
            joint_dof: 0.0,
            joint_factor: vec![0.0; n * n],
            joint_d: vec![0.0; n],
            joint_slope: vec![0.0; n],
            rounded_before: vec![0; groups],
            since_restart: vec![f64::INFINITY; groups],
            increment: vec![0.0; groups * candidates],
            cusum: vec![0.0; groups * candidates],
            noise_sum: vec![0.0; groups],
            noise_dof: vec![0.0; groups],
            noise_floor: vec![0.0; groups],
            estimate: prior.clone(),
            prior,
            prior_std: ((hi - lo) as f64 / 2.0).max(1.0),
            rounded,
            standard_error: vec![((hi - lo) as f64 / 2.0).max(1.0); groups],
            previous: None,
            previous_x: vec![0.0; state_len],
            line: DelayLine::with_capacity(max_interval_steps, 0, &vec![0.0; n]),
            stage: {
                let mut stage = StageInputs::default();
                stage.resize(n);
                stage
            },
            row: vec![0.0; n],
            z: vec![0.0; state_len],
            x_mid: vec![0.0; state_len],
            u_mid: vec![0.0; n],
            u_plus: vec![0.0; n],
            f0: vec![0.0; state_len],
            f1: vec![0.0; state_len],
            b: vec![0.0; state_len * n],
            gram: vec![0.0; n * n],
            factor: vec![0.0; n * n],
            rho: vec![0.0; n],
            ds: vec![0.0; n],
            stats: DelayEstimateStats::default(),
        }
    }

    /// The options.
    pub fn options(&self) -> &DelayEstimateOptions {
        &self.options
    }

    /// Back to the first guess with empty histories; `initial`: the input held before t = 0.
    pub fn reset(&mut self, initial: &[f64]) {
        self.initial.copy_from_slice(initial);
        self.newest = 0;
        self.scores.fill(0.0);
        self.fast.fill(0.0);
        self.clear_joint();
        self.since_restart.fill(f64::INFINITY);
        self.cusum.fill(0.0);
        self.noise_sum.fill(0.0);
        self.noise_dof.fill(0.0);
        self.noise_floor.fill(0.0);
        self.estimate.copy_from_slice(&self.prior);
        for (r, p) in self.rounded.iter_mut().zip(&self.prior) {
            *r = *p as usize;
        }
        self.standard_error.fill(self.prior_std);
        self.previous = None;
        self.stats = DelayEstimateStats::default();
    }

    /// The input held before t = 0 (what the plant received then).
    pub fn set_initial(&mut self, initial: &[f64]) {
        self.initial.copy_from_slice(initial);
    }

    /// Estimated groups: nv with `per_input`, else 1.
    pub fn groups(&self) -> usize {
        self.groups
    }

    /// The most ticks a compensated delay can take (`max_delay`).
    pub fn max_steps(&self) -> usize {
        self.hi
    }

    /// The compensated delay of input c, whole ticks.
    #[inline]
    pub fn steps_of(&self, c: usize) -> usize {
        self.rounded[if self.groups == 1 { 0 } else { c }]
    }

    /// The longest compensated delay, whole ticks: the prediction horizon.
    #[inline]
    pub fn horizon_steps(&self) -> usize {
        self.rounded.iter().copied().max().unwrap_or(0)
    }

    /// The horizon of the first guesses, whole ticks (the line's length after a reset).
    pub fn horizon_steps_at_start(&self) -> usize {
        self.prior.iter().map(|p| *p as usize).max().unwrap_or(0)
    }

    /// The estimates, s (one, or one per input).
    pub fn estimate_seconds(&self) -> impl Iterator<Item = f64> + '_ {
        self.estimate.iter().map(move |e| e * self.dt)
    }

    /// Their standard errors, s.
    pub fn standard_error_seconds(&self) -> impl Iterator<Item = f64> + '_ {
        self.standard_error.iter().map(move |e| e * self.dt)
    }

    /// Whether each estimate is determined (standard error below `determined_below`).
    pub fn determined(&self) -> impl Iterator<Item = bool> + '_ {
        self.standard_error.iter().map(move |e| e * self.dt < self.options.determined_below)
    }

    /// Counts.
    pub fn stats(&self) -> &DelayEstimateStats {
        &self.stats
    }

    #[inline]
    fn slot(&self, tick: usize) -> usize {
        tick % self.cap
    }

    /// The input sent on channel c at tick t (t < 0: the initial input).
    #[inline]
    fn sent_at(&self, c: usize, t: isize) -> f64 {
        if t < 0 {
            self.initial[c]
        } else {
            self.sent[self.slot(t as usize) * self.nv + c]
        }
    }

    #[inline]
    fn commanded_at(&self, c: usize, t: isize) -> f64 {
        if t < 0 {
            self.initial[c]
        } else {
            self.commanded[self.slot(t as usize) * self.nv + c]
        }
    }

    /// Σ_{i < t} sent_c(i), with the initial input before 0 (t ≤ newest).
    #[inline]
    fn prefix_at(&self, c: usize, t: isize) -> f64 {
        if t <= 0 {
            t as f64 * self.initial[c]
        } else {
            self.prefix[self.slot(t as usize) * self.nv + c]
        }
    }

    /// Tick k's command `cmd` (k = the next tick): what is sent now into `out`
    /// (each input's command of N_max − N_c ticks ago; the command itself with one delay).
    #[inline]
    pub fn push(&mut self, k: usize, cmd: &[f64], out: &mut [f64]) {
        debug_assert_eq!(k, self.newest);
        let (n, s) = (self.nv, self.slot(k));
        self.commanded[s * n..(s + 1) * n].copy_from_slice(cmd);
        let horizon = self.horizon_steps();
        for (c, o) in out.iter_mut().enumerate() {
            let hold = horizon - self.steps_of(c);
            *o = if hold == 0 { cmd[c] } else { self.commanded_at(c, k as isize - hold as isize) };
        }
        self.sent[s * n..(s + 1) * n].copy_from_slice(out);
        let next = self.slot(k + 1);
        for c in 0..n {
            let before = self.prefix_at(c, k as isize);
            self.prefix[next * n + c] = before + out[c];
        }
        self.newest = k + 1;
    }

    /// Hold `cmd` over the ticks from the next one to k − 1 (no command came);
    /// `out` receives what is sent at tick k − 1. The first N_max ticks are
    /// pushed one by one (the per-input holding drains); after them every
    /// input sent is `cmd`, so over a longer gap only the rings' last `cap`
    /// ticks are written, with the running sum continued in closed form: the
    /// work is the ring's length, not the gap's.
    pub fn hold(&mut self, k: usize, cmd: &[f64], out: &mut [f64]) {
        let start = self.newest;
        let drain = self.horizon_steps() + 1;
        if k <= start + drain + self.cap {
            for t in start..k {
                self.push(t, cmd, out);
            }
            return;
        }
        for t in start..start + drain {
            self.push(t, cmd, out);
        }
        let (n, base_tick) = (self.nv, start + drain);
        for c in 0..n {
            self.row[c] = self.prefix_at(c, base_tick as isize);
        }
        for t in k - self.cap..k {
            let s = self.slot(t);
            self.commanded[s * n..(s + 1) * n].copy_from_slice(cmd);
            self.sent[s * n..(s + 1) * n].copy_from_slice(cmd);
            let next = self.slot(t + 1);
            let ticks = (t + 1 - base_tick) as f64;
            for c in 0..n {
                self.prefix[next * n + c] = self.row[c] + ticks * cmd[c];
            }
        }
        out.copy_from_slice(cmd);
        self.newest = k;
    }

    /// Tick k's input as it was sent (a log's command: no per-input holding); `out` receives it.
    fn push_sent(&mut self, k: usize, sent: &[f64], out: &mut [f64]) {
        let (n, s) = (self.nv, self.slot(k));
        out.copy_from_slice(sent);
        self.commanded[s * n..(s + 1) * n].copy_from_slice(sent);
        self.sent[s * n..(s + 1) * n].copy_from_slice(sent);
        let next = self.slot(k + 1);
        for c in 0..n {
            let before = self.prefix_at(c, k as isize);
            self.prefix[next * n + c] = before + sent[c];
        }
        self.newest = k + 1;
    }

    /// The delay line at tick `tick` (≤ the next tick) under the current
    /// estimates: row r is what the plant receives at tick + r, for r below
    /// the horizon N_max (sent already, or commanded and held for sending).
    pub fn fill_line(&mut self, tick: usize, line: &mut DelayLine) {
        let horizon = self.horizon_steps();
        line.clear();
        for r in 0..horizon {
            for c in 0..self.nv {
                let n_c = self.steps_of(c);
                let source = (tick + r) as isize - n_c as isize;
                self.row[c] = if source < self.newest as isize {
                    self.sent_at(c, source)
                } else {
                    self.commanded_at(c, source - (horizon - n_c) as isize)
                };
            }
            line.append(&self.row);
        }
    }

    /// Score the interval since the previous measurement with the
    /// measurement `x` at tick k (inputs up to k recorded) on the model
    /// `flow`, and move the estimate. Returns whether the compensated delay
    /// (whole ticks) changed.
    pub fn update<F: Integrate>(&mut self, flow: &mut F, k: usize, x: &[f64]) -> bool {
        if !self.options.estimate {
            return false;
        }
        let previous = self.previous.replace(k);
        let Some(j) = previous else {
            self.previous_x.copy_from_slice(x);
            return false;
        };
        let gap = k.saturating_sub(j);
        if gap == 0 || gap > self.max_interval_steps || k > self.newest {
            self.stats.skipped += 1;
            self.previous_x.copy_from_slice(x);
            return false;
        }
        let (n, w) = (self.nv, x.len());
        // The model's end state under the current estimates.
        self.line.clear();
        for i in j..k {
            for c in 0..n {
                self.row[c] = self.sent_at(c, i as isize - self.steps_of(c) as isize);
            }
            self.line.append(&self.row);
        }
        self.z.copy_from_slice(&self.previous_x);
        integrate_line(flow, self.step_steps, &mut self.stage, &self.line, &mut self.z);
        // B = ∂f/∂u at the interval's midpoint, by finite differences (exact for an input-affine plant).
        for i in 0..w {
            self.x_mid[i] = 0.5 * (self.previous_x[i] + x[i]);
        }
        self.u_mid.copy_from_slice(self.line.get(gap / 2));
        flow.derivative(&self.x_mid, &self.u_mid, &mut self.f0);
        for c in 0..n {
            self.u_plus.copy_from_slice(&self.u_mid);
            let h = 1e-3 * (1.0 + self.u_mid[c].abs());
            self.u_plus[c] += h;
            flow.derivative(&self.x_mid, &self.u_plus, &mut self.f1);
            for i in 0..w {
                self.b[i * n + c] = (self.f1[i] - self.f0[i]) / h;
            }
        }
        // Gram matrix BᵀB and ρ = (BᵀB)⁻¹ Bᵀ r, r = x − z.
        for a in 0..n {
            let mut rhs = 0.0;
            for i in 0..w {
                rhs += self.b[i * n + a] * (x[i] - self.z[i]);
            }
            self.rho[a] = rhs;
            for c in 0..n {
                let mut s = 0.0;
                for i in 0..w {
                    s += self.b[i * n + a] * self.b[i * n + c];
                }
                self.gram[a * n + c] = s;
            }
        }
        // ρ from the factor of a copy (BᵀB stays for the scores); an input that moves nothing
        // leaves a pivot at rounding level: below 10⁻¹² of the trace, the interval is skipped.
        self.factor.copy_from_slice(&self.gram);
        let floor = 1e-12 * (0..n).map(|i| self.gram[i * n + i]).sum::<f64>().max(f64::MIN_POSITIVE);
        let factored = cholesky_in_place(&mut self.factor, n).is_ok() && (0..n).all(|i| self.factor[i * n + i].powi(2) > floor);
        if factored {
            cholesky_solve(&self.factor, n, &mut self.rho);
        }
        if !factored || !self.rho.iter().all(|v| v.is_finite()) {
            self.stats.skipped += 1;
            self.previous_x.copy_from_slice(x);
            return false;
        }
        let fade = (-(gap as f64 * self.dt) / self.options.memory).exp();
        let elapsed = gap as f64 * self.dt;
        for g in 0..self.groups {
            // After a restart the main bank holds the fast bank's recent past, from before the jump
            // too: its memory grows back from `restart_memory` with the time since the restart.
            let since = self.since_restart[g];
            let memory = self.options.memory.min(self.options.restart_memory + since);
            let fade_g = if memory == self.options.memory { fade } else { (-elapsed / memory).exp() };
            for s in &mut self.scores[g * self.candidates..(g + 1) * self.candidates] {
                *s *= fade_g;
            }
            self.since_restart[g] = since + elapsed;
        }
        let fade_fast = (-(gap as f64 * self.dt) / self.options.change_memory).exp();
        for s in self.fast.iter_mut() {
            *s *= fade_fast;
        }
        let dt = self.dt;
        // The impulse each input sent over the interval, for the noise floor.
        for c in 0..n {
            let nominal = self.steps_of(c) as isize;
            self.ds[c] = dt * (self.prefix_at(c, k as isize - nominal) - self.prefix_at(c, j as isize - nominal));
        }
        for g in 0..self.groups {
            let impulse: f64 = if self.groups == 1 {
                (0..n).map(|c| self.gram[c * n + c] * self.ds[c] * self.ds[c]).sum()
            } else {
                self.gram[g * n + g] * self.ds[g] * self.ds[g]
            };
            self.noise_floor[g] = fade * self.noise_floor[g] + 1e-12 * impulse;
        }
        // The noise scale: the residual at the current estimate.
        if self.groups == 1 {
            let mut q = 0.0;
            for a in 0..n {
                for c in 0..n {
                    q += self.rho[a] * self.gram[a * n + c] * self.rho[c];
                }
            }
            self.noise_sum[0] = fade * self.noise_sum[0] + q;
            self.noise_dof[0] = fade * self.noise_dof[0] + n as f64;
        } else {
            for c in 0..n {
                self.noise_sum[c] = fade * self.noise_sum[c] + self.gram[c * n + c] * self.rho[c] * self.rho[c];
                self.noise_dof[c] = fade * self.noise_dof[c] + 1.0;
            }
        }
        let (jj, kk) = (j as isize, k as isize);
        if self.groups > 1 && self.options.joint {
            self.accumulate_joint(jj, kk, fade);
        }
        // Every candidate's score.
        // The candidate-independent part of ρ − ΔS(d): ρ plus the nominal's impulse.
        for c in 0..n {
            let nominal = self.steps_of(c) as isize;
            self.u_plus[c] = self.rho[c] + dt * (self.prefix_at(c, kk - nominal) - self.prefix_at(c, jj - nominal));
        }
        // The ticks k − d and j − d walk down by `spacing` per candidate: their ring slots are
        // stepped, not recomputed (a division per read was most of the bank's cost).
        let (cap, step) = (self.cap, self.spacing);
        let (mut tk, mut tj) = (kk - self.lo as isize, jj - self.lo as isize);
        let slot_of = |t: isize| if t > 0 { t as usize % cap } else { 0 };
        let (mut sk, mut sj) = (slot_of(tk), slot_of(tj));
        for ci in 0..self.candidates {
            for c in 0..n {
                let at_k = if tk > 0 { self.prefix[sk * n + c] } else { tk as f64 * self.initial[c] };
                let at_j = if tj > 0 { self.prefix[sj * n + c] } else { tj as f64 * self.initial[c] };
                self.ds[c] = self.u_plus[c] - dt * (at_k - at_j);
            }
            tk -= step as isize;
            tj -= step as isize;
            sk = if sk >= step { sk - step } else { sk + cap - step % cap };
            sj = if sj >= step { sj - step } else { sj + cap - step % cap };
            if self.groups == 1 {
                let mut q = 0.0;
                for a in 0..n {
                    let mut row = 0.0;
                    for c in 0..n {
                        row += self.gram[a * n + c] * self.ds[c];
                    }
                    q += self.ds[a] * row;
                }
                self.scores[ci] += q;
                self.increment[ci] = q;
                self.fast[ci] += q;
            } else {
                for c in 0..n {
                    let q = self.gram[c * n + c] * self.ds[c] * self.ds[c];
                    self.scores[c * self.candidates + ci] += q;
                    self.fast[c * self.candidates + ci] += q;
                    self.increment[c * self.candidates + ci] = q;
                }
            }
        }
        self.stats.updates += 1;
        // The next interval starts from the measurement, its components that no input drives
        // (a robot's q) filtered against the model's end state: their noise, through gravity
        // over the interval, is most of the residual's otherwise.
        let gain = self.options.position_filter;
        for i in 0..w {
            let driven = (0..n).any(|c| self.b[i * n + c] != 0.0);
            self.previous_x[i] = if driven { x[i] } else { self.z[i] + gain * (x[i] - self.z[i]) };
        }
        let mut changed = false;
        let restarts = self.stats.restarts;
        self.rounded_before.copy_from_slice(&self.rounded);
        for g in 0..self.groups {
            changed |= self.estimate_group(g);
        }
        if self.groups > 1 && self.options.joint {
            changed = self.refine_joint(restarts);
        }
        if changed {
            self.stats.changes += 1;
        }
        changed
    }

    fn clear_joint(&mut self) {
        self.joint_a.fill(0.0);
        self.joint_b.fill(0.0);
        self.joint_noise = 0.0;
        self.joint_dof = 0.0;
    }

    /// Per input: the interval [j, k]'s part of the joint fit. Linearised about the compensated
    /// delays N_c, another delay d_c changes input c's impulse by J_c (d_c − N_c), J_c =
    /// −dt (u_c(k − N_c) − u_c(j − N_c)) (the input's change over the interval, a half tick
    /// back), so ρ + J N = J d + noise: a weighted least-squares problem in all the delays at
    /// once, weight BᵀB (the residuals' correlation across inputs, which the banks ignore).
    fn accumulate_joint(&mut self, j: isize, k: isize, fade: f64) {
        let (n, dt) = (self.nv, self.dt);
        for c in 0..n {
            let nominal = self.steps_of(c) as isize;
            let at = |t: isize| 0.5 * (self.sent_at(c, t - nominal - 1) + self.sent_at(c, t - nominal));
            self.joint_slope[c] = -dt * (at(k) - at(j));
            self.joint_d[c] = self.rho[c] + self.joint_slope[c] * nominal as f64;
        }
        let mut noise = 0.0;
        for a in 0..n {
            let mut gy = 0.0;
            for c in 0..n {
                let g = self.gram[a * n + c];
                gy += g * self.joint_d[c];
                noise += self.rho[a] * g * self.rho[c];
                self.joint_a[a * n + c] = fade * self.joint_a[a * n + c] + self.joint_slope[a] * g * self.joint_slope[c];
            }
            self.joint_b[a] = fade * self.joint_b[a] + self.joint_slope[a] * gy;
        }
        self.joint_noise = fade * self.joint_noise + noise;
        self.joint_dof = fade * self.joint_dof + n as f64;
    }

    /// Per input: the joint fit in place of the banks' estimates where it is valid (solvable,
    /// inside the range, within the banks' uncertainty of their minima, and tighter); its
    /// statistics restart when a bank restarted or a compensated delay moved by more than
    /// [`JOINT_RESTART_TICKS`] (its linearisation no longer holds). Returns whether a
    /// compensated delay changed.
    fn refine_joint(&mut self, restarts: u64) -> bool {
        let n = self.nv;
        let moved = self.rounded.iter().zip(&self.rounded_before).any(|(a, b)| a.abs_diff(*b) > JOINT_RESTART_TICKS);
        if self.stats.restarts != restarts || moved {
            self.clear_joint();
        } else if self.joint_dof > 0.0 && self.joint_noise > 0.0 {
            self.joint_factor.copy_from_slice(&self.joint_a);
            let trace: f64 = (0..n).map(|i| self.joint_a[i * n + i]).sum();
            let floor = 1e-12 * trace.max(f64::MIN_POSITIVE);
            let ok = cholesky_in_place(&mut self.joint_factor, n).is_ok() && (0..n).all(|i| self.joint_factor[i * n + i].powi(2) > floor);
            if ok {
                self.joint_d.copy_from_slice(&self.joint_b);
                cholesky_solve(&self.joint_factor, n, &mut self.joint_d);
                let s2 = self.joint_noise / self.joint_dof;
                let mut valid = true;
                for c in 0..n {
                    // (A⁻¹)_cc from the factor: ‖L⁻¹ e_c‖².
                    self.joint_slope.fill(0.0);
                    self.joint_slope[c] = 1.0;
                    cholesky_solve(&self.joint_factor, n, &mut self.joint_slope);
                    let se = (self.joint_slope[c] * s2).sqrt();
                    let d = self.joint_d[c];
                    let (bank, bank_se) = (self.estimate[c], self.standard_error[c]);
                    let ok = d.is_finite()
                        && se.is_finite()
                        && d >= self.lo as f64
                        && d <= self.hi as f64
                        && (d - bank).abs() <= 3.0 * bank_se + 1.0;
                    valid &= ok;
                    self.row[c] = if ok && se < bank_se { se } else { -1.0 };
                }
                if valid {
                    for c in (0..n).filter(|&c| self.row[c] >= 0.0) {
                        self.estimate[c] = self.joint_d[c];
                        self.standard_error[c] = self.row[c];
                        self.rounded[c] = (self.joint_d[c].round() as usize).clamp(self.lo, self.hi);
                    }
                }
            }
        }
        self.rounded != self.rounded_before
    }

    /// Group g's normalised score plus the prior at candidate ci.
    #[inline]
    fn total(&self, g: usize, ci: usize, scale: f64) -> f64 {
        let d = (self.lo + ci * self.spacing) as f64;
        let p = (d - self.prior[g]) / self.prior_std;
        self.scores[g * self.candidates + ci] * scale + p * p
    }

    /// The minimum of group g's normalised scores plus the prior: the estimate and its standard error.
    fn estimate_group(&mut self, g: usize) -> bool {
        let noise = self.noise_sum[g].max(self.noise_floor[g]);
        let scale = if self.noise_dof[g] > 0.0 && noise > 0.0 { self.noise_dof[g] / noise } else { 0.0 };
        let row = g * self.candidates..(g + 1) * self.candidates;
        // CUSUM: S_d ← max(0, S_d + scale (q(N) − q(d))), q the interval's increments, N the
        // compensated delay; an alarm is the largest S_d past the threshold, d away from N.
        let mut alarm = false;
        if self.options.cusum_threshold > 0.0 && scale > 0.0 {
            let nominal = ((self.rounded[g].saturating_sub(self.lo) + self.spacing / 2) / self.spacing).min(self.candidates - 1);
            let base = self.increment[row.start + nominal];
            let (mut top, mut at) = (0.0, nominal);
            for ci in 0..self.candidates {
                let v = (self.cusum[row.start + ci] + scale * (base - self.increment[row.start + ci])).max(0.0);
                self.cusum[row.start + ci] = v;
                if v > top {
                    top = v;
                    at = ci;
                }
            }
            let apart = (at.abs_diff(nominal) * self.spacing) as f64;
            alarm = top > self.options.cusum_threshold && apart > CUSUM_APART + 3.0 * self.standard_error[g];
            if alarm {
                // Confirmed by the fast bank: its minimum has moved from N towards the candidate.
                let fast = &self.fast[row.clone()];
                let moved = fast.iter().enumerate().fold((nominal, f64::INFINITY), |a, (i, &v)| if v < a.1 { (i, v) } else { a }).0;
                let toward = (moved as f64 - nominal as f64) * (at as f64 - nominal as f64).signum();
                alarm = toward >= CUSUM_CONFIRM * (at.abs_diff(nominal)) as f64;
            }
        }
        let mut best = 0;
        let mut best_value = f64::INFINITY;
        for attempt in 0..2 {
            best_value = f64::INFINITY;
            for ci in 0..self.candidates {
                let v = self.total(g, ci, scale);
                if v < best_value {
                    best_value = v;
                    best = ci;
                }
            }
            // A jump: the recent measurements (the fast bank) explained far better by another delay.
            let fast = &self.fast[row.clone()];
            let fast_min = fast.iter().copied().fold(f64::INFINITY, f64::min);
            let threshold = self.options.change_threshold;
            let jump = alarm || (threshold > 0.0 && scale * (fast[best] - fast_min) > threshold);
            if attempt > 0 || !jump {
                break;
            }
            let (slow, quick) = (&mut self.scores[row.clone()], &self.fast[row.clone()]);
            slow.copy_from_slice(quick);
            self.cusum[row.clone()].fill(0.0);
            self.stats.restarts += 1;
            self.since_restart[g] = 0.0;
        }
        let mut offset = 0.0;
        let mut se = self.prior_std;
        if best > 0 && best + 1 < self.candidates {
            let (l, m, r) = (self.total(g, best - 1, scale), best_value, self.total(g, best + 1, scale));
            let curvature = l - 2.0 * m + r;
            if curvature > 0.0 {
                offset = (0.5 * (l - r) / curvature).clamp(-0.5, 0.5);
                se = ((2.0 / curvature).sqrt() * self.spacing as f64).min(self.prior_std);
            }
        }
        let estimate = (self.lo + best * self.spacing) as f64 + offset * self.spacing as f64;
        self.estimate[g] = estimate;
        self.standard_error[g] = se;
        let rounded = (estimate.round() as usize).clamp(self.lo, self.hi);
        let changed = rounded != self.rounded[g];
        self.rounded[g] = rounded;
        changed
    }
}

/// What [`identify_delay`] found in a log.
#[derive(Clone, Debug, PartialEq)]
pub struct IdentifiedDelay {
    /// The delay, s: one, or one per input.
    pub delays: Vec<f64>,
    /// Their standard errors, s.
    pub standard_errors: Vec<f64>,
    /// Measurement intervals scored.
    pub intervals: u64,
}

/// Offline: the input delay of a log, within `options`' range (one, or one
/// per input): the measurements (S × state_len) taken at `sample_ticks` (S,
/// increasing) and the inputs *commanded* at every tick from t = 0,
/// `commanded` (K × nv; the plant received them D later), on the `model` the
/// loop believed in. The online estimator run over the whole log without
/// forgetting, then again with its result as the first guess (so that the
/// model run between measurements uses it). `initial`: the input the plant
/// received before the first command (a robot's holding torque; `None`: the
/// first command). Errors name the argument at fault.
pub fn identify_delay(
    model: &crate::robot::model::Model,
    config: &SimConfig,
    options: &DelayEstimateOptions,
    sample_ticks: &[usize],
    measurements: &[f64],
    commanded: &[f64],
    initial: Option<&[f64]>,
) -> Result<IdentifiedDelay> {
    let (n, w) = (model.nv(), 2 * model.nv());
    crate::error::check_len("measurements", measurements.len(), sample_ticks.len() * w)?;
    if !commanded.len().is_multiple_of(n.max(1)) {
        return Err(NopError::Shape { what: "commanded".into(), expected: n, got: commanded.len() % n });
    }
    let ticks = commanded.len() / n;
    if sample_ticks.windows(2).any(|p| p[1] <= p[0]) || sample_ticks.last().is_some_and(|&k| k > ticks) {
        return Err(NopError::input("sample_times", format!("increasing times within the {ticks} ticks of commanded inputs")));
    }
    if sample_ticks.len() < 3 {
        return Err(NopError::input("sample_times", format!("at least 3 measurements to score an interval, got {}", sample_ticks.len())));
    }
    if let Some(i) = measurements.iter().chain(commanded).position(|v| !v.is_finite()) {
        return Err(NopError::input(
            "measurements",
            format!("finite values, got a non-finite one at flat index {i} of measurements then commanded"),
        ));
    }
    let hold = initial.unwrap_or(&commanded[..n]);
    crate::error::check_len("initial", hold.len(), n)?;
    let mut dynamics = crate::sim::integrator::Dynamics::new(model, config.dt);
    // The log's first guess is the middle of the range (or the user's first_guess); nothing fades offline.
    let guess_config =
        SimConfig { delay: config.dt * (0.5 * (options.min_delay + options.max_delay) / config.dt).round(), ..config.clone() };
    options.validate(&guess_config, n)?;
    // Offline the delay is one for the whole log: no CUSUM (its evidence against a model that is
    // not the plant's, a payload unknown, grows without end), and a restart keeps all the memory.
    let mut pass = DelayEstimateOptions { memory: f64::INFINITY, cusum_threshold: 0.0, restart_memory: f64::INFINITY, ..options.clone() };
    let mut result = None;
    for _ in 0..2 {
        let mut e = DelayEstimator::new_unchecked(&pass, &guess_config, w, n, 0);
        e.reset(hold);
        let mut out = vec![0.0; n];
        let mut next = 0;
        for k in 0..=ticks {
            while next < sample_ticks.len() && sample_ticks[next] == k {
                e.update(&mut dynamics, k, &measurements[next * w..(next + 1) * w]);
                next += 1;
            }
            if k < ticks {
                // The log's commands went out as they were: no per-input holding offline.
                e.push_sent(k, &commanded[k * n..(k + 1) * n], &mut out);
            }
        }
        pass.first_guess = e.estimate_seconds().collect();
        result = Some(IdentifiedDelay {
            delays: pass.first_guess.clone(),
            standard_errors: e.standard_error_seconds().collect(),
            intervals: e.stats().updates,
        });
    }
    Ok(result.expect("two passes"))
}
