//! The hybrid closed-loop simulation of the delayed plant.

use std::time::Instant;

use crate::dynamics::gravity::gravity;
use crate::error::{NopError, Result};
use crate::model::Model;
use crate::sim::config::SimConfig;
use crate::sim::controller::ComputedTorque;
use crate::sim::delay_line::DelayLine;
use crate::sim::integrator::Dynamics;
use crate::sim::predictor::Predictor;
use crate::sim::reference::Reference;
use crate::sim::rng::{normal, stream_rng, uniform, Stream};
use crate::sim::sampling::{Sampling, Schedule};

/// Everything a run recorded. Arrays are row-major with K = duration/dt rows,
/// row k at t_k = k·dt; states are `[q, q̇]` (2nv wide), inputs nv wide.
#[derive(Clone, Debug, Default)]
pub struct SimResult {
    /// Joints.
    pub nv: usize,
    /// Step, s.
    pub dt: f64,
    /// Delay steps N.
    pub delay_steps: usize,
    /// t_k, s (K).
    pub t: Vec<f64>,
    /// Plant state X(t_k) (K × 2nv).
    pub x: Vec<f64>,
    /// Latest measurement at t_k, held between samples (K × 2nv).
    pub x_meas: Vec<f64>,
    /// Prediction Ẑ(t_k) ≈ X(t_k + D) (K × 2nv).
    pub z: Vec<f64>,
    /// Desired state X_d(t_k) (K × 2nv).
    pub x_des: Vec<f64>,
    /// Input commanded at t_k, applied at t_k + D (K × nv).
    pub u_cmd: Vec<f64>,
    /// Input applied at t_k (K × nv).
    pub u_applied: Vec<f64>,
    /// The schedule: steps with a measurement and steps whose measurement was lost.
    pub schedule: Schedule,
    /// Wall time of each predictor evaluation, s (one per sample).
    pub predictor_seconds: Vec<f64>,
    /// Name of the predictor.
    pub predictor: String,
    /// Remarks from the predictor.
    pub notes: Vec<String>,
}

impl SimResult {
    /// |X(t_k) − X_d(t_k)| for every k (K).
    pub fn tracking_error(&self) -> Vec<f64> {
        let w = 2 * self.nv;
        (0..self.t.len()).map(|k| norm_diff(&self.x[k * w..(k + 1) * w], &self.x_des[k * w..(k + 1) * w])).collect()
    }

    /// The paper's prediction error (its panel d, as its evaluation code
    /// computes it): ‖Ẑ_q(t_k) − q(t_k + D)‖ over the joint positions only,
    /// for k = 0 .. K − N − 1 (K − N values: t_k + D is on the step grid, so
    /// q(t_k + D) needs no interpolation; the last N steps have no future).
    pub fn position_prediction_error(&self) -> Vec<f64> {
        self.prediction_error_over(self.nv)
    }

    /// The full-state prediction error ‖Ẑ(t_k) − X(t_k + D)‖ over q and q̇,
    /// for k = 0 .. K − N − 1 (K − N values).
    pub fn state_prediction_error(&self) -> Vec<f64> {
        self.prediction_error_over(2 * self.nv)
    }

    /// Prediction error over the first `width` state components.
    fn prediction_error_over(&self, width: usize) -> Vec<f64> {
        let (w, n) = (2 * self.nv, self.delay_steps);
        let k_max = self.t.len().saturating_sub(n);
        (0..k_max).map(|k| norm_diff(&self.z[k * w..k * w + width], &self.x[(k + n) * w..(k + n) * w + width])).collect()
    }
}

fn norm_diff(a: &[f64], b: &[f64]) -> f64 {
    a.iter().zip(b).map(|(x, y)| (x - y) * (x - y)).sum::<f64>().sqrt()
}

/// Root mean square of a series (0 for an empty one).
pub fn rms(xs: &[f64]) -> f64 {
    if xs.is_empty() { 0.0 } else { (xs.iter().map(|x| x * x).sum::<f64>() / xs.len() as f64).sqrt() }
}

fn check_state(model: &Model, x: &[f64], limit: f64, what: &str, k: usize, dt: f64) -> Result<()> {
    let n = model.nv();
    for (i, value) in x.iter().enumerate() {
        let joint = &model.joint_names[i % n];
        let name = if i < n { "q" } else { "q̇" };
        if !value.is_finite() {
            return Err(NopError::Divergence { time: k as f64 * dt, step: k, message: format!("{what} {name} of joint '{joint}' is {value}") });
        }
        if i >= n && value.abs() > limit {
            return Err(NopError::Divergence {
                time: k as f64 * dt,
                step: k,
                message: format!("{what} q̇ of joint '{joint}' is {value:.3} rad/s, beyond max_velocity = {limit}"),
            });
        }
    }
    Ok(())
}

/// The initial plant state: q uniform in ±r around the reference offset, q̇ uniform in ±r.
pub fn initial_state(config: &SimConfig, model: &Model, seed: u64, index: u64) -> Vec<f64> {
    let n = model.nv();
    let mut rng = stream_rng(seed, index, Stream::InitialState);
    let r = config.initial_state_range;
    (0..2 * n)
        .map(|i| {
            let centre = if i < n && !config.reference_offset.is_empty() { config.reference_offset[i] } else { 0.0 };
            centre + uniform(&mut rng, -r, r)
        })
        .collect()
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
    let spec = LoopSpec { plant: model, model, config, sampling, reference };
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
}

/// What an observer of [`run_loop`] sees at step k, before the input of step
/// k is commanded: the step, the true plant state X(t_k) and the delay line
/// (the N inputs the plant will receive at steps k .. k+N−1, oldest first).
pub type Observer<'a> = dyn FnMut(usize, &[f64], &DelayLine) -> Result<()> + 'a;

/// [`simulate`] of a [`LoopSpec`] with an observer called at every step,
/// recording the arrays only when `record` is set (dataset generation needs
/// only the observer).
pub fn run_loop(spec: &LoopSpec<'_>, predictor: &mut dyn Predictor, seed: u64, index: u64, record: bool, observer: &mut Observer<'_>) -> Result<SimResult> {
    let LoopSpec { plant, model, config, sampling, reference } = *spec;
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
    predictor.prepare(model, config, reference)?;
    let (n, w) = (model.nv(), 2 * model.nv());
    let (steps, delay) = (config.steps(), config.delay_steps());
    let dt = config.dt;
    let schedule = sampling.draw(dt, steps, &mut stream_rng(seed, index, Stream::Sampling))?;
    let mut noise = stream_rng(seed, index, Stream::MeasurementNoise);
    let mut torque_noise = stream_rng(seed, index, Stream::TorqueNoise);
    // The model's workspace (controller and predictor) and the plant's.
    let mut dynamics = Dynamics::new(model, dt);
    let substeps = config.plant_substeps;
    let mut plant_dynamics = Dynamics::new(plant, if substeps == 1 { dt } else { dt / substeps as f64 });
    let mut controller = ComputedTorque::new(config.kp, config.kd, config.torque_limits(model));

    let mut x = initial_state(config, plant, seed, index);
    let mut hold = gravity(model, &mut dynamics.data, &x[..n])?.to_vec();
    for (j, tau) in hold.iter_mut().enumerate() {
        *tau = tau.clamp(-controller.limits[j], controller.limits[j]);
    }
    let mut line = DelayLine::new(delay, &hold);

    let cap = if record { steps } else { 0 };
    let mut out = SimResult {
        nv: n,
        dt,
        delay_steps: delay,
        t: Vec::with_capacity(cap),
        x: Vec::with_capacity(cap * w),
        x_meas: Vec::with_capacity(cap * w),
        z: Vec::with_capacity(cap * w),
        x_des: Vec::with_capacity(cap * w),
        u_cmd: Vec::with_capacity(cap * n),
        u_applied: Vec::with_capacity(cap * n),
        predictor_seconds: Vec::with_capacity(schedule.sample_steps.len()),
        predictor: predictor.name().to_string(),
        ..Default::default()
    };
    let (mut z, mut meas) = (vec![0.0; w], vec![0.0; w]);
    let (mut u, mut applied) = (vec![0.0; n], vec![0.0; n]);
    let (mut qd, mut vd, mut ad) = (vec![0.0; n], vec![0.0; n], vec![0.0; n]);
    let sigma: Vec<f64> = (0..w).map(|i| if i < n { config.noise_std_q } else { config.noise_std_v }).collect();
    let offset = if predictor.compensates() { config.delay } else { 0.0 };
    let mut next_sample = 0;
    let mut since = 0;
    for k in 0..steps {
        let t = k as f64 * dt;
        observer(k, &x, &line)?;
        if record {
            out.t.push(t);
            out.x.extend_from_slice(&x);
            reference.eval(t, &mut qd, &mut vd, &mut ad);
            out.x_des.extend_from_slice(&qd);
            out.x_des.extend_from_slice(&vd);
        }
        let sample_now = schedule.sample_steps.get(next_sample) == Some(&k);
        if sample_now {
            next_sample += 1;
            for i in 0..w {
                meas[i] = x[i] + sigma[i] * normal(&mut noise);
            }
            let start = Instant::now();
            predictor.predict(&mut dynamics, &meas, &line, t, &mut z)?;
            out.predictor_seconds.push(start.elapsed().as_secs_f64());
            since = 0;
        }
        check_state(model, &z, config.max_velocity, "the prediction's", k, dt)?;
        controller.command(model, &mut dynamics.data, reference, &z, t + offset, &mut u);
        line.push(&u, &mut applied);
        if config.torque_noise_std > 0.0 {
            for tau in applied.iter_mut() {
                *tau += config.torque_noise_std * normal(&mut torque_noise);
            }
        }
        if record {
            out.x_meas.extend_from_slice(&meas);
            out.z.extend_from_slice(&z);
            out.u_cmd.extend_from_slice(&u);
            out.u_applied.extend_from_slice(&applied);
        }
        for _ in 0..substeps {
            plant_dynamics.rk4_step(&mut x, &applied);
        }
        check_state(plant, &x, config.max_velocity, "the plant's", k + 1, dt)?;
        since += 1;
        // The flow is only needed when no sample replaces it at the next step.
        if k + 1 < steps && schedule.sample_steps.get(next_sample) != Some(&(k + 1)) {
            predictor.advance(&mut dynamics, &mut z, &u, since)?;
        }
    }
    out.schedule = schedule;
    out.notes = predictor.notes();
    Ok(out)
}

/// A realistic predictor input for benchmarks: the plant state and the delay
/// line after `max(1 s, D + dt)` of the configured loop (numerical predictor,
/// uniform sampling every 0.05 s, seed 0, without measurement noise so that
/// long delays stay stable).
pub fn operating_point(model: &Model, config: &SimConfig) -> Result<(Vec<f64>, DelayLine)> {
    let warm = SimConfig { duration: 1.0_f64.max(config.delay + config.dt), noise_std_q: 0.0, noise_std_v: 0.0, ..config.clone() };
    let reference = Reference::from_config(&warm, model);
    let r = simulate(model, &warm, &Sampling::Uniform { h: 0.05 }, &reference, &mut crate::sim::NumericalPredictor::exact(), 0, 0)?;
    let (n, k, d) = (model.nv(), r.t.len(), config.delay_steps());
    let mut line = DelayLine::new(d, &vec![0.0; n]);
    let mut sink = vec![0.0; n];
    for step in k - d..k {
        line.push(&r.u_cmd[step * n..(step + 1) * n], &mut sink);
    }
    Ok((r.x[(k - 1) * 2 * n..k * 2 * n].to_vec(), line))
}
