//! The hybrid closed-loop simulation of the delayed plant: one loop driver
//! around the one [`Compensator`], for the robot ([`run_loop`]) and any
//! [`crate::system::System`] ([`crate::system::run_system`]); what differs
//! per plant (its step and check, the desired state it records) is a small
//! trait, monomorphised (no trait object in the steps).

use crate::error::{NopError, Result};
use crate::robot::model::Model;
use crate::sim::adaptation::AdaptationOptions;
use crate::sim::compensator::{Compensator, CompensatorOptions};
use crate::sim::config::SimConfig;
use crate::sim::controlled::{check_state, Controlled};
use crate::sim::delay_estimate::DelayEstimateOptions;
use crate::sim::delay_line::DelayLine;
use crate::sim::episode::{Episode, EpisodeStart};
use crate::sim::integrator::Dynamics;
use crate::sim::plant_delay::PlantDelay;
use crate::sim::predictor::Predictor;
use crate::sim::reference::Reference;
use crate::sim::rng::{stream_rng, uniform, Stream};
use crate::sim::sampling::{Sampling, Schedule};

/// Everything a run recorded, of a robot or of any [`crate::system::System`]
/// (one result type for both loops). Arrays are row-major with K =
/// duration/dt rows, row k at t_k = k·dt; states n = `state_dim` wide (a
/// robot's `[q, q̇]`, 2nv), inputs m = `input_dim` wide (a robot's τ, nv).
#[derive(Clone, Debug, Default)]
pub struct SimResult {
    /// State size n (2nv for a robot).
    pub state_dim: usize,
    /// Input size m (nv for a robot).
    pub input_dim: usize,
    /// The leading state components that are positions, over which the
    /// paper's prediction error is taken (nv for a robot).
    pub position_dim: usize,
    /// Step, s.
    pub dt: f64,
    /// Delay steps N (with a varying delay, of its base D_0).
    pub delay_steps: usize,
    /// With a time-varying delay, the prediction horizon σ_k − k of each row:
    /// Ẑ(t_k) predicts X(t_{σ_k}) (see [`crate::sim::delay`]); with an
    /// estimated delay, the estimate's whole ticks at row k (the longest, per
    /// input); empty for a constant delay, whose horizon is `delay_steps`.
    pub horizon_steps: Vec<usize>,
    /// t_k, s (K).
    pub t: Vec<f64>,
    /// Plant state X(t_k) (K × n).
    pub x: Vec<f64>,
    /// Latest measurement at t_k, held between samples (K × n).
    pub x_meas: Vec<f64>,
    /// Prediction Ẑ(t_k) ≈ X(t_k + D) (K × n).
    pub z: Vec<f64>,
    /// Desired state X_d(t_k) (K × n).
    pub x_des: Vec<f64>,
    /// Input commanded at t_k, applied at t_k + D (K × m).
    pub u_cmd: Vec<f64>,
    /// Input applied at t_k (K × m).
    pub u_applied: Vec<f64>,
    /// The schedule: steps with a measurement and steps whose measurement was lost.
    pub schedule: Schedule,
    /// Wall time of each predictor evaluation, s (one per sample).
    pub predictor_seconds: Vec<f64>,
    /// Name of the predictor.
    pub predictor: String,
    /// Remarks from the predictor.
    pub notes: Vec<String>,
    /// Counts and figures from the predictor, by name ([`Predictor::stats`]).
    pub stats: Vec<(String, f64)>,
    /// Per-sample series from the predictor, by name ([`Predictor::series`]).
    pub series: Vec<(String, Vec<f64>)>,
    /// The online adaptation's estimates, when the loop adapted ([`LoopSpec::adaptation`]).
    pub adaptation: Option<AdaptationTrace>,
    /// The delay estimates, when the loop estimated its delay ([`LoopDelays::estimate`]).
    pub delay_estimate: Option<DelayTrace>,
}

/// What a loop that estimated its delay saw, measurement by measurement.
#[derive(Clone, Debug, Default)]
pub struct DelayTrace {
    /// Estimated delays G per measurement: 1, or one per input.
    pub groups: usize,
    /// Time of each measurement, s (S).
    pub t: Vec<f64>,
    /// The estimate after it, s (S × G).
    pub estimates: Vec<f64>,
    /// Its standard error, s (S × G).
    pub standard_errors: Vec<f64>,
    /// The plant's true delay at that time, s (S × G; of input 0 per group when one group), when the loop had a plant delay.
    pub truth: Vec<f64>,
    /// Counts at the end.
    pub stats: crate::sim::DelayEstimateStats,
    /// The options.
    pub options: DelayEstimateOptions,
}

/// The delays of a loop, when they are not simply the told `config.delay`:
/// the plant's own ([`PlantDelay`]: other than told, per input, drifting) and
/// the compensator's estimation of it within a range.
#[derive(Clone, Copy, Debug, Default)]
pub struct LoopDelays<'a> {
    /// The plant's input delay; `None`: exactly `config.delay` (and its variation).
    pub plant: Option<&'a PlantDelay>,
    /// Estimate the delay online within a range, `config.delay` the first guess; `None`: compensate `config.delay`.
    pub estimate: Option<&'a DelayEstimateOptions>,
}

/// What an adapting loop estimated, measurement by measurement.
#[derive(Clone, Debug, Default)]
pub struct AdaptationTrace {
    /// The estimated parameters ([`crate::sim::Adaptation::parameter_names`]), P of them.
    pub names: Vec<String>,
    /// Their nominal values (P).
    pub nominal: Vec<f64>,
    /// Time of each measurement used, s (S).
    pub t: Vec<f64>,
    /// The estimate (nominal + change) after each (S × P).
    pub estimates: Vec<f64>,
    /// Posterior standard deviations at the end (P).
    pub standard_errors: Vec<f64>,
    /// Counts at the end.
    pub stats: crate::sim::AdaptationStats,
    /// The options.
    pub options: AdaptationOptions,
}

impl SimResult {
    /// |X(t_k) − X_d(t_k)| for every k (K).
    pub fn tracking_error(&self) -> Vec<f64> {
        let w = self.state_dim;
        (0..self.t.len()).map(|k| norm_diff(&self.x[k * w..(k + 1) * w], &self.x_des[k * w..(k + 1) * w])).collect()
    }

    /// The paper's prediction error (its panel d, as its evaluation code
    /// computes it): ‖Ẑ_q(t_k) − q(t_k + D)‖ over the positions only (a
    /// robot's joints, `position_dim`),
    /// for k = 0 .. K − N − 1 (K − N values: t_k + D is on the step grid, so
    /// q(t_k + D) needs no interpolation; the last N steps have no future).
    /// With a varying delay, against q(t_{σ_k}), while σ_k < K.
    pub fn position_prediction_error(&self) -> Vec<f64> {
        self.prediction_error_over(self.position_dim)
    }

    /// The full-state prediction error ‖Ẑ(t_k) − X(t_k + D)‖ (a robot's q and q̇),
    /// for k = 0 .. K − N − 1 (K − N values).
    pub fn state_prediction_error(&self) -> Vec<f64> {
        self.prediction_error_over(self.state_dim)
    }

    /// RMS tracking error over t ≥ `skip` seconds.
    pub fn rms_tracking_error(&self, skip: f64) -> f64 {
        let e = self.tracking_error();
        let k0 = ((skip / self.dt).round() as usize).min(e.len());
        rms(&e[k0..])
    }

    /// Prediction error over the first `width` state components.
    fn prediction_error_over(&self, width: usize) -> Vec<f64> {
        let (w, n) = (self.state_dim, self.delay_steps);
        if !self.horizon_steps.is_empty() {
            let rows = self.t.len();
            let ahead = self.horizon_steps.iter().enumerate().map(|(k, h)| (k, k + h)).take_while(|&(_, j)| j < rows);
            return ahead.map(|(k, j)| norm_diff(&self.z[k * w..k * w + width], &self.x[j * w..j * w + width])).collect();
        }
        let k_max = self.t.len().saturating_sub(n);
        (0..k_max).map(|k| norm_diff(&self.z[k * w..k * w + width], &self.x[(k + n) * w..(k + n) * w + width])).collect()
    }
}

fn norm_diff(a: &[f64], b: &[f64]) -> f64 {
    a.iter().zip(b).map(|(x, y)| (x - y) * (x - y)).sum::<f64>().sqrt()
}

/// Root mean square of a series (0 for an empty one).
pub fn rms(xs: &[f64]) -> f64 {
    if xs.is_empty() {
        0.0
    } else {
        (xs.iter().map(|x| x * x).sum::<f64>() / xs.len() as f64).sqrt()
    }
}

/// The initial plant state: q uniform in ±r around the reference offset, q̇ uniform in ±r.
pub fn initial_state(config: &SimConfig, model: &Model, seed: u64, index: u64) -> Vec<f64> {
    let mut x = vec![0.0; 2 * model.nv()];
    initial_state_into(config, model, seed, index, &mut x);
    x
}

/// [`initial_state`] into `x` (length 2nv), allocating nothing.
pub fn initial_state_into(config: &SimConfig, model: &Model, seed: u64, index: u64, x: &mut [f64]) {
    let n = model.nv();
    let mut rng = stream_rng(seed, index, Stream::InitialState);
    let r = config.initial_state_range;
    for (i, xi) in x.iter_mut().enumerate().take(2 * n) {
        let centre = if i < n && !config.reference_offset.is_empty() { config.reference_offset[i] } else { 0.0 };
        *xi = centre + uniform(&mut rng, -r, r);
    }
}

/// Run the closed loop of the paper (SPEC §1) for `config.duration`:
/// at each sample the predictor maps the noisy measurement and the delay line
/// to Ẑ; between samples Ẑ flows under `u_k = κ(Z_k, t_k + D)`; `u_k` enters
/// the delay line and reaches the plant N steps later; the plant is RK4.
/// `seed` and `index` select the random streams (initial state, schedule,
/// noise). Stops with [`NopError::Divergence`] naming time, joint and value
/// when the plant or the prediction blows up.
pub fn simulate(
    model: &Model,
    config: &SimConfig,
    sampling: &Sampling,
    reference: &Reference,
    predictor: &mut dyn Predictor,
    seed: u64,
    index: u64,
) -> Result<SimResult> {
    let spec = LoopSpec { plant: model, model, config, sampling, reference, adaptation: None, delays: LoopDelays::default() };
    run_loop(&spec, predictor, seed, index, true, &mut |_, _, _| Ok(()))
}

/// What a closed loop runs: the `plant` integrated as the real robot, the
/// `model` the controller and the classical predictors use (the same robot
/// unless studying mismatch; both need the same joints), the parameters, the
/// measurement schedule and the reference.
#[derive(Clone, Copy)]
pub struct LoopSpec<'a> {
    /// The robot that moves.
    pub plant: &'a Model,
    /// The robot the controller and predictors believe in.
    pub model: &'a Model,
    /// Parameters.
    pub config: &'a SimConfig,
    /// When measurements arrive.
    pub sampling: &'a Sampling,
    /// The desired trajectory.
    pub reference: &'a Reference,
    /// Online adaptation of `model` (`None`: the model stays as given).
    pub adaptation: Option<&'a AdaptationOptions>,
    /// The plant's delay and its estimation (default: both the told `config.delay`).
    pub delays: LoopDelays<'a>,
}

/// What an observer of [`run_loop`] sees at step k, before the input of step
/// k is commanded: the step, the true plant state X(t_k) and the delay line
/// (the N inputs the plant will receive at steps k .. k+N−1, oldest first).
pub type Observer<'a> = dyn FnMut(usize, &[f64], &DelayLine) -> Result<()> + 'a;

/// [`simulate`] of a [`LoopSpec`] with an observer called at every step,
/// recording the arrays only when `record` is set (dataset generation needs
/// only the observer).
pub fn run_loop(
    spec: &LoopSpec<'_>,
    predictor: &mut dyn Predictor,
    seed: u64,
    index: u64,
    record: bool,
    observer: &mut Observer<'_>,
) -> Result<SimResult> {
    run_loop_on(spec, predictor, seed, index, record, observer, None, None)
}

/// A plant that someone else moves (MuJoCo through Python, a simulator of the
/// user's): the loop's [`Episode`] (schedule, measurement noise, the compensator,
/// the plant's channel and input noise) calls it once a tick, in the model's
/// coordinates, and checks the state it leaves as it checks nop's own plant.
pub trait ExternalPlant {
    /// Move `x` = X(t_k) (2nv) to X(t_{k+1}) under the input `applied` (nv) over [t_k, t_{k+1}).
    fn step(&mut self, x: &mut [f64], applied: &[f64], k: usize) -> Result<()>;
}

/// [`run_loop`] with `plant` as the plant in place of nop's RK4 of `spec.plant`
/// (which then only names the joints: the model's), from X(0) = `x0` (default
/// nop's initial state of (seed, index)). Everything else is the one loop: the
/// same schedule, noise streams, compensator calls, delay traces and records.
#[allow(clippy::too_many_arguments)]
pub fn run_loop_external(
    spec: &LoopSpec<'_>,
    predictor: &mut dyn Predictor,
    seed: u64,
    index: u64,
    x0: Option<&[f64]>,
    plant: &mut dyn ExternalPlant,
    observer: &mut Observer<'_>,
) -> Result<SimResult> {
    run_loop_on(spec, predictor, seed, index, true, observer, x0, Some(plant))
}

#[allow(clippy::too_many_arguments)]
fn run_loop_on(
    spec: &LoopSpec<'_>,
    predictor: &mut dyn Predictor,
    seed: u64,
    index: u64,
    record: bool,
    observer: &mut Observer<'_>,
    x0: Option<&[f64]>,
    external: Option<&mut dyn ExternalPlant>,
) -> Result<SimResult> {
    check_spec(spec)?;
    let LoopSpec { plant, model, config, sampling, reference, adaptation, delays } = *spec;
    // The loop's own compensator: every measurement arrives on time, so no history is kept.
    let options = CompensatorOptions { max_measurement_age: 0.0, time_calls: false };
    let mut compensator = Compensator::new(model, config, Some(reference.clone()), predictor, &options)?;
    if let Some(a) = adaptation {
        compensator.adapt(a)?;
    }
    if let Some(e) = delays.estimate {
        compensator.estimate_delay(e)?;
    }
    let (n, substeps) = (model.nv(), config.plant_substeps);
    let mover = match external {
        Some(p) => Mover::External(p),
        None => Mover::Rk4(Dynamics::new(plant, if substeps == 1 { config.dt } else { config.dt / substeps as f64 })),
    };
    let x = match x0 {
        Some(x0) => {
            crate::error::check_len("x0", x0.len(), 2 * n)?;
            crate::error::check_finite("x0", x0)?;
            x0.to_vec()
        }
        None => initial_state(config, plant, seed, index),
    };
    let side = RobotPlant { plant, mover, reference, config, qd: vec![0.0; n], vd: vec![0.0; n], ad: vec![0.0; n] };
    let start = EpisodeStart {
        x,
        sigma: (0..2 * n).map(|i| if i < n { config.noise_std_q } else { config.noise_std_v }).collect(),
        position_dim: n,
    };
    drive(compensator, side, start, config, sampling, delays.plant, seed, index, record, observer)
}

/// Refuse a spec whose parts disagree, before anything is drawn or allocated:
/// an invalid config, a plant with other joints, a reference for another robot.
/// (The compensator checks the config, the predictor and the delay variation.)
fn check_spec(spec: &LoopSpec<'_>) -> Result<()> {
    let LoopSpec { plant, model, config, reference, .. } = *spec;
    config.validate(model)?;
    if !plant.same_joints(model) {
        return Err(NopError::config_debug(
            "model_robot",
            &model.joint_names,
            format!("the plant's joints {:?}: a plant and its model share coordinates", plant.joint_names),
        ));
    }
    if reference.nv() != model.nv() {
        return Err(NopError::Shape { what: "reference joints".into(), expected: model.nv(), got: reference.nv() });
    }
    Ok(())
}

/// What differs between the plants of the one loop ([`run_loop`]'s robot,
/// [`crate::system::run_system`]'s system): how the plant moves and is
/// checked, and the desired state it records. Everything else (schedule,
/// noise, the compensator's calls, the records) is written once, in `drive`.
pub(crate) trait LoopPlant {
    /// Move `x` from t_k to t_{k+1} under the input `applied` (the plant's sub-steps) and check it at k + 1.
    fn step(&mut self, x: &mut [f64], applied: &[f64], k: usize) -> Result<()>;

    /// Append the desired state X_d(t) to `x_des`.
    fn record_desired(&mut self, t: f64, x_des: &mut Vec<f64>);
}

/// The one closed loop around a built `compensator` and its `plant`: an
/// [`Episode`] (the schedule, measurement noise, the command, the plant's
/// channel and input noise) stepped with the plant's own step, the observer
/// and the records, and the predictor's notes, counts and series at the end.
/// Everything is allocated before the first step; the steps allocate nothing
/// (when not recording).
#[allow(clippy::too_many_arguments)]
pub(crate) fn drive<'m, S: Controlled + 'm, P: Predictor<S>, L: LoopPlant>(
    compensator: Compensator<'m, P, S>,
    mut plant: L,
    start: EpisodeStart,
    config: &SimConfig,
    sampling: &Sampling,
    plant_delay: Option<&PlantDelay>,
    seed: u64,
    index: u64,
    record: bool,
    observer: &mut Observer<'_>,
) -> Result<SimResult> {
    let (steps, dt) = (config.steps(), config.dt);
    let mut episode = Episode::new(compensator, start, config, sampling, plant_delay, seed, index)?;
    let told = PlantDelay::constant(config.delay);
    let compensator = episode.compensator();
    let (n, m) = (compensator.state_len(), compensator.input_len());
    let samples = episode.schedule().sample_steps.len();
    let rows = if record { steps } else { 0 };
    let mut out = SimResult {
        state_dim: n,
        input_dim: m,
        position_dim: episode.position_dim(),
        dt,
        delay_steps: config.delay_steps(),
        t: Vec::with_capacity(rows),
        x: Vec::with_capacity(rows * n),
        x_meas: Vec::with_capacity(rows * n),
        z: Vec::with_capacity(rows * n),
        x_des: Vec::with_capacity(rows * n),
        u_cmd: Vec::with_capacity(rows * m),
        u_applied: Vec::with_capacity(rows * m),
        predictor_seconds: Vec::with_capacity(samples),
        predictor: compensator.predictor().name().to_string(),
        ..Default::default()
    };
    if let (Some(a), true) = (compensator.arrivals(), record) {
        out.horizon_steps = (0..steps).map(|k| a.arrival[k] - k).collect();
    }
    if let Some(e) = compensator.delay_estimator() {
        out.delay_estimate = Some(DelayTrace {
            groups: e.groups(),
            t: Vec::with_capacity(samples),
            estimates: Vec::with_capacity(samples * e.groups()),
            standard_errors: Vec::with_capacity(samples * e.groups()),
            truth: Vec::with_capacity(samples * e.groups()),
            options: e.options().clone(),
            ..Default::default()
        });
    }
    if let Some(a) = compensator.adaptation() {
        let nominal = a.nominal();
        out.adaptation = Some(AdaptationTrace {
            names: a.parameter_names().to_vec(),
            t: Vec::with_capacity(samples),
            estimates: Vec::with_capacity(samples * nominal.len()),
            nominal,
            options: a.options().clone(),
            ..Default::default()
        });
    }
    for k in 0..steps {
        let t = k as f64 * dt;
        observer(k, episode.state(), episode.compensator().delay_line())?;
        if record {
            out.t.push(t);
            out.x.extend_from_slice(episode.state());
            plant.record_desired(t, &mut out.x_des);
        }
        if episode.sense()? {
            let compensator = episode.compensator();
            out.predictor_seconds.push(compensator.stats().predict_time.last_seconds);
            if let (Some(trace), Some(a)) = (out.adaptation.as_mut(), compensator.adaptation()) {
                trace.t.push(t);
                trace.estimates.extend(trace.nominal.iter().zip(a.estimate()).map(|(n, d)| n + d));
            }
            if let (Some(trace), Some(e)) = (out.delay_estimate.as_mut(), compensator.delay_estimator()) {
                trace.t.push(t);
                trace.estimates.extend(e.estimate_seconds());
                trace.standard_errors.extend(e.standard_error_seconds());
                let truth = plant_delay.unwrap_or(&told);
                trace.truth.extend((0..e.groups()).map(|g| truth.delay_at(g, t)));
            }
        }
        episode.act()?;
        if record {
            let compensator = episode.compensator();
            if let Some(e) = compensator.delay_estimator() {
                // Ẑ(t_k) predicts X at the compensator's horizon, the estimate's whole ticks.
                out.horizon_steps.push(e.horizon_steps());
            }
            out.x_meas.extend_from_slice(episode.measurement());
            out.z.extend_from_slice(compensator.predicted_state().unwrap_or(&[]));
            out.u_cmd.extend_from_slice(compensator.sent());
            out.u_applied.extend_from_slice(episode.applied());
        }
        let (x, applied) = episode.plant_io();
        plant.step(x, applied, k)?;
        episode.advance();
    }
    let (schedule, compensator) = episode.into_parts();
    if let (Some(trace), Some(a)) = (out.adaptation.as_mut(), compensator.adaptation()) {
        trace.standard_errors = a.standard_errors();
        trace.stats = *a.stats();
    }
    if let (Some(trace), Some(e)) = (out.delay_estimate.as_mut(), compensator.delay_estimator()) {
        trace.stats = *e.stats();
    }
    let predictor = compensator.into_predictor();
    out.schedule = schedule;
    out.notes = predictor.notes();
    out.stats = predictor.stats().into_iter().map(|(k, v)| (k.to_string(), v)).collect();
    out.series = predictor.series().into_iter().map(|(k, v)| (k.to_string(), v.to_vec())).collect();
    Ok(out)
}

/// How the robot of [`RobotPlant`] moves: nop's RK4, or a plant stepped outside.
#[allow(clippy::large_enum_variant)] // one per loop, made once: the RK4 workspace stays inline on the hot path
enum Mover<'a> {
    Rk4(Dynamics<'a>),
    External(&'a mut dyn ExternalPlant),
}

/// The robot as the plant of [`drive`]: its own dynamics (of `plant_substeps`
/// RK4 steps per control step) or an [`ExternalPlant`], the divergence check
/// of its joints and the joint reference [q_d, q̇_d].
struct RobotPlant<'a> {
    plant: &'a Model,
    mover: Mover<'a>,
    reference: &'a Reference,
    config: &'a SimConfig,
    qd: Vec<f64>,
    vd: Vec<f64>,
    ad: Vec<f64>,
}

impl LoopPlant for RobotPlant<'_> {
    #[inline]
    fn step(&mut self, x: &mut [f64], applied: &[f64], k: usize) -> Result<()> {
        let config = self.config;
        match &mut self.mover {
            Mover::Rk4(dynamics) => {
                for _ in 0..config.plant_substeps {
                    dynamics.rk4_step(x, applied);
                }
            }
            Mover::External(p) => p.step(x, applied, k)?,
        }
        check_state(self.plant, x, config.max_velocity, "the plant's", k + 1, config.dt)
    }

    #[inline]
    fn record_desired(&mut self, t: f64, x_des: &mut Vec<f64>) {
        self.reference.eval(t, &mut self.qd, &mut self.vd, &mut self.ad);
        x_des.extend_from_slice(&self.qd);
        x_des.extend_from_slice(&self.vd);
    }
}

/// A realistic predictor input (for `nop bench` and the criterion benches):
/// the plant state at the last step of `max(1 s, D + dt)` of the configured
/// loop (numerical predictor, uniform sampling every 0.05 s, seed 0, without
/// measurement noise so that long delays stay stable) and the delay line as
/// the predictor sees it at that step: the N inputs commanded before it.
pub fn operating_point(model: &Model, config: &SimConfig) -> Result<(Vec<f64>, DelayLine)> {
    let warm = SimConfig { duration: 1.0_f64.max(config.delay + config.dt), noise_std_q: 0.0, noise_std_v: 0.0, ..config.clone() };
    let reference = Reference::from_config(&warm, model);
    let r = simulate(model, &warm, &Sampling::Uniform { h: 0.05 }, &reference, &mut crate::sim::NumericalPredictor::exact(), 0, 0)?;
    let (n, k, d) = (model.nv(), r.t.len(), config.delay_steps());
    let mut line = DelayLine::new(d, &vec![0.0; n]);
    let mut sink = vec![0.0; n];
    for step in k - 1 - d..k - 1 {
        line.push(&r.u_cmd[step * n..(step + 1) * n], &mut sink);
    }
    Ok((r.x[(k - 1) * 2 * n..k * 2 * n].to_vec(), line))
}
