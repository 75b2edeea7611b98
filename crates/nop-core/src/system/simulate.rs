//! The hybrid closed loop of any [`System`]: the loop of
//! [`crate::sim::simulate::run_loop`] (samples, prediction, flow, the delay
//! line, constant or time-varying delay) over a generic plant.

use std::time::Instant;

use crate::error::{NopError, Result};
use crate::sim::delay::ArrivalSchedule;
use crate::sim::delay_line::DelayLine;
use crate::sim::rng::{normal, stream_rng, Stream};
use crate::sim::simulate::rms;
use crate::sim::{Sampling, Schedule, SimConfig};
use crate::system::{Flow, System, SystemPredictor};

/// What a run of [`run_system`] recorded. Arrays are row-major with K =
/// duration/dt rows, row k at t_k = k·dt; states n wide, inputs m wide.
#[derive(Clone, Debug, Default)]
pub struct SystemResult {
    /// State size n.
    pub state_dim: usize,
    /// Input size m.
    pub input_dim: usize,
    /// Leading position components (the position prediction error's).
    pub position_dim: usize,
    /// Step, s.
    pub dt: f64,
    /// Delay steps N (of the base delay D_0).
    pub delay_steps: usize,
    /// With a varying delay, the horizon σ_k − k of each row (empty otherwise).
    pub horizon_steps: Vec<usize>,
    /// t_k, s (K).
    pub t: Vec<f64>,
    /// Plant state X(t_k) (K × n).
    pub x: Vec<f64>,
    /// Latest measurement, held between samples (K × n).
    pub x_meas: Vec<f64>,
    /// Prediction Ẑ(t_k) (K × n).
    pub z: Vec<f64>,
    /// Desired state X_d(t_k) (K × n).
    pub x_des: Vec<f64>,
    /// Input commanded at t_k (K × m).
    pub u_cmd: Vec<f64>,
    /// Input applied at t_k (K × m).
    pub u_applied: Vec<f64>,
    /// The drawn schedule.
    pub schedule: Schedule,
    /// Wall time of each predictor evaluation, s.
    pub predictor_seconds: Vec<f64>,
    /// Name of the predictor.
    pub predictor: String,
    /// Remarks from the predictor.
    pub notes: Vec<String>,
}

fn norm_diff(a: &[f64], b: &[f64]) -> f64 {
    a.iter().zip(b).map(|(x, y)| (x - y) * (x - y)).sum::<f64>().sqrt()
}

impl SystemResult {
    /// |X(t_k) − X_d(t_k)| for every k.
    pub fn tracking_error(&self) -> Vec<f64> {
        let w = self.state_dim;
        (0..self.t.len()).map(|k| norm_diff(&self.x[k * w..(k + 1) * w], &self.x_des[k * w..(k + 1) * w])).collect()
    }

    /// ‖Ẑ(t_k) − X(t_k + D)‖ over the position components.
    pub fn position_prediction_error(&self) -> Vec<f64> {
        self.prediction_error_over(self.position_dim)
    }

    /// ‖Ẑ(t_k) − X(t_k + D)‖ over the whole state.
    pub fn state_prediction_error(&self) -> Vec<f64> {
        self.prediction_error_over(self.state_dim)
    }

    fn prediction_error_over(&self, width: usize) -> Vec<f64> {
        let (w, rows) = (self.state_dim, self.t.len());
        let ahead: Vec<(usize, usize)> = if self.horizon_steps.is_empty() {
            (0..rows.saturating_sub(self.delay_steps)).map(|k| (k, k + self.delay_steps)).collect()
        } else {
            self.horizon_steps.iter().enumerate().map(|(k, h)| (k, k + h)).take_while(|&(_, j)| j < rows).collect()
        };
        ahead.into_iter().map(|(k, j)| norm_diff(&self.z[k * w..k * w + width], &self.x[j * w..j * w + width])).collect()
    }

    /// RMS tracking error over t ≥ `skip` seconds.
    pub fn rms_tracking_error(&self, skip: f64) -> f64 {
        let e = self.tracking_error();
        let k0 = ((skip / self.dt).round() as usize).min(e.len());
        rms(&e[k0..])
    }
}

/// What a generic loop runs: the `plant` that moves, the `model` the
/// controller and predictors believe in (the same system unless studying
/// mismatch), the parameters and the schedule.
pub struct SystemSpec<'a, S: System> {
    /// The system that moves.
    pub plant: &'a S,
    /// The system the controller and predictors use.
    pub model: &'a S,
    /// Parameters (dt, delay and its variation, duration, noise, predictor step, plant sub-steps).
    pub config: &'a SimConfig,
    /// When measurements arrive.
    pub sampling: &'a Sampling,
}

/// The observer of [`run_system`] at step k: the step, X(t_k), the delay line.
pub type SystemObserver<'a> = dyn FnMut(usize, &[f64], &DelayLine) -> Result<()> + 'a;

fn diverged(what: &str, message: String, k: usize, dt: f64) -> NopError {
    NopError::Divergence { time: k as f64 * dt, step: k, message: format!("{what} {message}") }
}

/// The closed loop of SPEC §1 for any system: at each sample the predictor
/// maps the noisy measurement and the delay line to Ẑ; between samples Ẑ
/// flows under `u_k = κ(Z_k, t_k + D)`; `u_k` reaches the plant D later
/// (with a varying delay, at σ_k, see [`crate::sim::delay`]). The random
/// streams are those of the robot loop, so [`crate::system::RigidBody`]
/// reproduces [`crate::sim::simulate::run_loop`] bit for bit.
pub fn run_system<S: System>(
    spec: &SystemSpec<'_, S>,
    predictor: &mut dyn SystemPredictor<S>,
    seed: u64,
    index: u64,
    record: bool,
    observer: &mut SystemObserver<'_>,
) -> Result<SystemResult> {
    let SystemSpec { plant, model, config, sampling } = *spec;
    model.validate(config)?;
    if plant.state_dim() != model.state_dim() || plant.input_dim() != model.input_dim() || plant.name() != model.name() {
        return Err(NopError::config_debug(
            "model_system",
            model.name(),
            format!("the plant's kind, '{}': a plant and its model share coordinates", plant.name()),
        ));
    }
    if !config.delay_variation.is_constant() && !predictor.handles_varying_delay() {
        return Err(NopError::config(
            "delay_variation",
            config.delay_variation.kind(),
            format!("a constant delay for the predictor '{}' (a varying one needs \"numerical\" or \"none\")", predictor.name()),
        ));
    }
    predictor.prepare(model, config)?;
    let (steps, dt, n, m) = (config.steps(), config.dt, model.state_dim(), model.input_dim());
    let schedule = sampling.draw(dt, steps, &mut stream_rng(seed, index, Stream::Sampling))?;
    let arrivals = (!config.delay_variation.is_constant()).then(|| ArrivalSchedule::new(&config.delay_variation, config.delay, dt, steps));

    // Everything the steps mutate, allocated once.
    let mut flow = Flow::new(model, dt);
    let substeps = config.plant_substeps;
    let mut plant_flow = Flow::new(plant, if substeps == 1 { dt } else { dt / substeps as f64 });
    let mut x = plant.initial_state(config, &mut stream_rng(seed, index, Stream::InitialState));
    let mut hold = vec![0.0; m];
    model.hold_input(&mut flow.work, &x, &mut hold)?;
    let mut line = match &arrivals {
        None => DelayLine::new(config.delay_steps(), &hold),
        Some(a) => DelayLine::with_capacity(a.capacity, a.arrival[0], &hold),
    };
    let mut noise = stream_rng(seed, index, Stream::MeasurementNoise);
    let mut input_noise = stream_rng(seed, index, Stream::TorqueNoise);
    let sigma = model.noise_sigma(config);
    let (mut z, mut meas, mut u, mut applied, mut des) = (vec![0.0; n], vec![0.0; n], vec![0.0; m], vec![0.0; m], vec![0.0; n]);
    let rows = if record { steps } else { 0 };
    let mut out = SystemResult {
        state_dim: n,
        input_dim: m,
        position_dim: model.position_dim(),
        dt,
        delay_steps: config.delay_steps(),
        t: Vec::with_capacity(rows),
        x: Vec::with_capacity(rows * n),
        x_meas: Vec::with_capacity(rows * n),
        z: Vec::with_capacity(rows * n),
        x_des: Vec::with_capacity(rows * n),
        u_cmd: Vec::with_capacity(rows * m),
        u_applied: Vec::with_capacity(rows * m),
        predictor_seconds: Vec::with_capacity(schedule.sample_steps.len()),
        predictor: predictor.name().to_string(),
        ..Default::default()
    };
    if let (Some(a), true) = (&arrivals, record) {
        out.horizon_steps = (0..steps).map(|k| a.arrival[k] - k).collect();
    }
    let offset = if predictor.compensates() { config.delay } else { 0.0 };
    let mut next_sample = 0;
    for k in 0..steps {
        let t = k as f64 * dt;
        observer(k, &x, &line)?;
        if record {
            out.t.push(t);
            out.x.extend_from_slice(&x);
            model.desired(&mut flow.work, t, &mut des);
            out.x_des.extend_from_slice(&des);
        }
        if schedule.sample_steps.get(next_sample) == Some(&k) {
            next_sample += 1;
            for i in 0..n {
                meas[i] = x[i] + sigma[i] * normal(&mut noise);
            }
            let start = Instant::now();
            predictor.predict(&mut flow, &meas, &line, t, &mut z)?;
            out.predictor_seconds.push(start.elapsed().as_secs_f64());
        }
        model.check(&z, config).map_err(|e| diverged("the prediction's", e, k, dt))?;
        let (target, repeats) = match &arrivals {
            None => (t + offset, 1),
            Some(a) => {
                // As in the robot loop: t + D_0 + (σ_k − k − N)·dt, bit-identical for a constant profile.
                let extra = (a.arrival[k] - k) as f64 - config.delay_steps() as f64;
                (if predictor.compensates() { t + config.delay + extra * dt } else { t }, a.repeats(k))
            }
        };
        flow.control(&z, target, &mut u);
        if repeats == 1 {
            line.push(&u, &mut applied);
        } else {
            line.push_repeated(&u, repeats, &mut applied);
        }
        if config.torque_noise_std > 0.0 {
            for a in applied.iter_mut() {
                *a += config.torque_noise_std * normal(&mut input_noise);
            }
        }
        if record {
            out.x_meas.extend_from_slice(&meas);
            out.z.extend_from_slice(&z);
            out.u_cmd.extend_from_slice(&u);
            out.u_applied.extend_from_slice(&applied);
        }
        for _ in 0..substeps {
            plant_flow.rk4_step(&mut x, &applied);
        }
        plant.check(&x, config).map_err(|e| diverged("the plant's", e, k + 1, dt))?;
        if k + 1 < steps && schedule.sample_steps.get(next_sample) != Some(&(k + 1)) {
            for _ in 0..repeats {
                predictor.advance(&mut flow, &mut z, &u)?;
            }
        }
    }
    out.schedule = schedule;
    out.notes = predictor.notes();
    Ok(out)
}
