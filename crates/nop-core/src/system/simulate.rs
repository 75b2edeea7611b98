//! The hybrid closed loop of any [`System`]: the one [`Compensator`]
//! (samples, prediction, flow, the delay line, constant or time-varying
//! delay), as in [`crate::sim::simulate::run_loop`], around a generic plant.

use crate::error::{NopError, Result};
use crate::sim::delay_line::DelayLine;
use crate::sim::rng::{normal, stream_rng, Stream};
use crate::sim::simulate::SimResult;
use crate::sim::{Compensator, CompensatorOptions, Predictor, Sampling, SimConfig};
use crate::system::{Flow, System};

/// What a run of [`run_system`] records: the robot loop's [`SimResult`] (one
/// result type), with the system's state, input and position sizes; it has
/// no adaptation.
pub type SystemResult = SimResult;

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
/// (with a varying delay, at σ_k, see [`crate::sim::delay`]). The controller
/// side is the one [`Compensator`] (as in [`crate::sim::simulate::run_loop`]),
/// built for the system ([`Compensator::for_system`]); this function is the
/// plant around it. The random streams are those of the robot loop, so
/// [`crate::system::RigidBody`] reproduces the robot loop bit for bit.
pub fn run_system<S: System>(
    spec: &SystemSpec<'_, S>,
    predictor: &mut dyn Predictor<S>,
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
    // The loop's own compensator: every measurement arrives on time, so no history is kept.
    let options = CompensatorOptions { max_measurement_age: 0.0, time_calls: false };
    let mut compensator = Compensator::for_system(model, config, predictor, &options)?;
    let (steps, dt, n, m) = (config.steps(), config.dt, model.state_dim(), model.input_dim());
    let schedule = sampling.draw(dt, steps, &mut stream_rng(seed, index, Stream::Sampling))?;

    // The plant's side, allocated once.
    let substeps = config.plant_substeps;
    let mut plant_flow = Flow::new(plant, if substeps == 1 { dt } else { dt / substeps as f64 });
    let mut x = plant.initial_state(config, &mut stream_rng(seed, index, Stream::InitialState));
    // The delay line starts full of the input that holds the initial state.
    let hold = compensator.holding_input_at(&x)?;
    compensator.set_initial_input(&hold)?;
    let mut noise = stream_rng(seed, index, Stream::MeasurementNoise);
    let mut input_noise = stream_rng(seed, index, Stream::TorqueNoise);
    let sigma = model.noise_sigma(config);
    let mut desired_work = model.workspace();
    let (mut meas, mut applied, mut des) = (vec![0.0; n], vec![0.0; m], vec![0.0; n]);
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
        predictor: compensator.predictor().name().to_string(),
        ..Default::default()
    };
    if let (Some(a), true) = (compensator.arrivals(), record) {
        out.horizon_steps = (0..steps).map(|k| a.arrival[k] - k).collect();
    }
    let mut next_sample = 0;
    for k in 0..steps {
        let t = k as f64 * dt;
        observer(k, &x, compensator.delay_line())?;
        if record {
            out.t.push(t);
            out.x.extend_from_slice(&x);
            model.desired(&mut desired_work, t, &mut des);
            out.x_des.extend_from_slice(&des);
        }
        if schedule.sample_steps.get(next_sample) == Some(&k) {
            next_sample += 1;
            for i in 0..n {
                meas[i] = x[i] + sigma[i] * normal(&mut noise);
            }
            compensator.measure_at_step(k, &meas)?;
            out.predictor_seconds.push(compensator.stats().predict_time.last_seconds);
        }
        compensator.command_at_step(k)?;
        applied.copy_from_slice(compensator.applied());
        if config.torque_noise_std > 0.0 {
            for a in applied.iter_mut() {
                *a += config.torque_noise_std * normal(&mut input_noise);
            }
        }
        if record {
            out.x_meas.extend_from_slice(&meas);
            out.z.extend_from_slice(compensator.predicted_state().unwrap_or(&[]));
            out.u_cmd.extend_from_slice(compensator.last_command());
            out.u_applied.extend_from_slice(&applied);
        }
        for _ in 0..substeps {
            plant_flow.rk4_step(&mut x, &applied);
        }
        plant.check(&x, config).map_err(|e| diverged("the plant's", e, k + 1, dt))?;
    }
    let predictor = compensator.into_predictor();
    out.schedule = schedule;
    out.notes = predictor.notes();
    out.stats = predictor.stats().into_iter().map(|(k, v)| (k.to_string(), v)).collect();
    out.series = predictor.series().into_iter().map(|(k, v)| (k.to_string(), v.to_vec())).collect();
    Ok(out)
}
