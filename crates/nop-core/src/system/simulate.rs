//! The hybrid closed loop of any [`System`]: the one [`Compensator`]
//! (samples, prediction, flow, the delay line, constant or time-varying
//! delay) in the one loop driver of [`crate::sim::simulate::run_loop`], with
//! the system as its plant.

use crate::error::{NopError, Result};
use crate::sim::episode::EpisodeStart;
use crate::sim::rng::{stream_rng, Stream};
use crate::sim::simulate::{drive, LoopPlant, Observer, SimResult};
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

/// The observer of [`run_system`] at step k: the step, X(t_k), the delay line
/// (the robot loop's [`Observer`]).
pub type SystemObserver<'a> = Observer<'a>;

fn diverged(what: &str, message: String, k: usize, dt: f64) -> NopError {
    NopError::Divergence { time: k as f64 * dt, step: k, message: format!("{what} {message}") }
}

/// The closed loop of SPEC §1 for any system: at each sample the predictor
/// maps the noisy measurement and the delay line to Ẑ; between samples Ẑ
/// flows under `u_k = κ(Z_k, t_k + D)`; `u_k` reaches the plant D later
/// (with a varying delay, at σ_k, see [`crate::sim::delay`]). The controller
/// side is the one [`Compensator`], built for the system
/// ([`Compensator::for_system`]), and the loop around it is the one of
/// [`crate::sim::simulate::run_loop`]; this function gives it the system's
/// plant. The random streams are those of the robot loop, so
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
    let compensator = Compensator::for_system(model, config, predictor, &options)?;
    let substeps = config.plant_substeps;
    let side = SystemPlant {
        plant,
        model,
        config,
        flow: Flow::new(plant, if substeps == 1 { config.dt } else { config.dt / substeps as f64 }),
        desired_work: model.workspace(),
        desired: vec![0.0; model.state_dim()],
    };
    let start = EpisodeStart {
        x: plant.initial_state(config, &mut stream_rng(seed, index, Stream::InitialState)),
        sigma: model.noise_sigma(config),
        position_dim: model.position_dim(),
    };
    drive(compensator, side, start, config, sampling, None, seed, index, record, observer)
}

/// A system as the plant of the one loop: its RK4 flow (of `plant_substeps`
/// steps per control step), its divergence check, and the model's desired state.
struct SystemPlant<'a, S: System> {
    plant: &'a S,
    model: &'a S,
    config: &'a SimConfig,
    flow: Flow<'a, S>,
    desired_work: S::Work,
    desired: Vec<f64>,
}

impl<S: System> LoopPlant for SystemPlant<'_, S> {
    #[inline]
    fn step(&mut self, x: &mut [f64], applied: &[f64], k: usize) -> Result<()> {
        let config = self.config;
        for _ in 0..config.plant_substeps {
            self.flow.rk4_step(x, applied);
        }
        self.plant.check(x, config).map_err(|e| diverged("the plant's", e, k + 1, config.dt))
    }

    #[inline]
    fn record_desired(&mut self, t: f64, x_des: &mut Vec<f64>) {
        self.model.desired(&mut self.desired_work, t, &mut self.desired);
        x_des.extend_from_slice(&self.desired);
    }
}
