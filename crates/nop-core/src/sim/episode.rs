//! One episode of the delayed loop, steppable: the measurement schedule, the
//! noise streams, the plant's input channel and the compensator of one run
//! from X(0), advanced one tick at a time by whoever moves the plant.
//!
//! A tick k is three calls around the plant's own step:
//!
//! 1. [`sense`](Episode::sense): a measurement when the schedule has one at
//!    k (X(t_k) plus measurement noise), handed to the compensator;
//! 2. [`act`](Episode::act): the compensator's command of tick k, and the
//!    input the plant receives now (the one leaving the delay line, or the
//!    plant's own channel when its delay is not the told one, plus input
//!    noise): [`applied`](Episode::applied);
//! 3. the caller moves the plant from t_k to t_{k+1} under that input
//!    ([`plant_io`](Episode::plant_io)), then [`advance`](Episode::advance).
//!
//! The random streams are nop's (`rng::stream_rng(seed, index, ...)`), drawn in
//! this order, so an episode is the same bits however it is driven:
//! [`crate::sim::simulate::run_loop`] and [`crate::system::run_system`] are
//! loops over it. Everything is allocated when it is made; a tick allocates
//! nothing.

use rand_chacha::ChaCha8Rng;

use crate::error::{NopError, Result};
use crate::sim::compensator::Compensator;
use crate::sim::config::SimConfig;
use crate::sim::controlled::Controlled;
use crate::sim::plant_delay::{PlantChannel, PlantDelay};
use crate::sim::predictor::Predictor;
use crate::sim::rng::{normal, stream_rng, Stream};
use crate::sim::sampling::{Sampling, Schedule};

/// The plant's start: X(0), the measurement noise σ per state component,
/// and the leading state components that are positions.
pub struct EpisodeStart {
    /// X(0), the plant's state (length n).
    pub x: Vec<f64>,
    /// Measurement noise standard deviation per state component (length n).
    pub sigma: Vec<f64>,
    /// How many leading state components are positions (nv for a robot).
    pub position_dim: usize,
}

/// One steppable episode around a built compensator; see the [module doc](self).
pub struct Episode<'m, P: Predictor<S>, S: Controlled + 'm> {
    compensator: Compensator<'m, P, S>,
    schedule: Schedule,
    channel: Option<PlantChannel>,
    noise: ChaCha8Rng,
    input_noise: ChaCha8Rng,
    sigma: Vec<f64>,
    position_dim: usize,
    x: Vec<f64>,
    meas: Vec<f64>,
    applied: Vec<f64>,
    next_sample: usize,
    k: usize,
    torque_noise_std: f64,
    sampling: Sampling,
    steps: usize,
    dt: f64,
    /// The delay of the plant's own channel, when it has one.
    channel_delay: Option<PlantDelay>,
}

impl<'m, P: Predictor<S>, S: Controlled + 'm> Episode<'m, P, S> {
    /// Episode `index` of run `seed` from `start`: the schedule drawn for
    /// `config`'s steps, the compensator's line full of the input that holds
    /// X(0), the plant's own channel when `plant_delay` is given or the
    /// compensator estimates the delay (the plant then still has the told one).
    #[allow(clippy::too_many_arguments)]
    pub fn new(
        mut compensator: Compensator<'m, P, S>,
        start: EpisodeStart,
        config: &SimConfig,
        sampling: &Sampling,
        plant_delay: Option<&PlantDelay>,
        seed: u64,
        index: u64,
    ) -> Result<Self> {
        let (steps, dt) = (config.steps(), config.dt);
        let schedule = sampling.draw(dt, steps, &mut stream_rng(seed, index, Stream::Sampling))?;
        let EpisodeStart { x, sigma, position_dim } = start;
        // The delay line starts full of the input that holds the initial state (a robot's gravity torque).
        let hold = compensator.holding_input_at(&x)?;
        compensator.set_initial_input(&hold)?;
        let channel_delay = match (plant_delay, compensator.delay_estimator()) {
            (Some(d), _) => Some(d.clone()),
            (None, Some(_)) => Some(PlantDelay::constant(config.delay)),
            (None, None) => None,
        };
        let channel = match &channel_delay {
            Some(d) => Some(PlantChannel::new(d, compensator.input_len(), dt, &hold)?),
            None => None,
        };
        if plant_delay.is_some() && !config.delay_variation.is_constant() {
            return Err(NopError::config(
                "plant_delay",
                "given",
                "no delay_variation with a plant delay of its own (give the plant a trace instead)",
            ));
        }
        let (n, m) = (compensator.state_len(), compensator.input_len());
        Ok(Episode {
            noise: stream_rng(seed, index, Stream::MeasurementNoise),
            input_noise: stream_rng(seed, index, Stream::TorqueNoise),
            compensator,
            schedule,
            channel,
            sigma,
            position_dim,
            x,
            meas: vec![0.0; n],
            applied: vec![0.0; m],
            next_sample: 0,
            k: 0,
            torque_noise_std: config.torque_noise_std,
            sampling: sampling.clone(),
            steps,
            dt,
            channel_delay,
        })
    }

    /// Start episode `index` of run `seed` again from X(0) = `x0`, in place: the
    /// schedule and the noise streams drawn as [`new`](Episode::new) draws them,
    /// the compensator as built (its line full of the input that holds `x0`), the
    /// plant's channel empty. The episode then runs the same bits as a new one.
    pub fn reset(&mut self, seed: u64, index: u64, x0: &[f64]) -> Result<()> {
        crate::error::check_len("x0", x0.len(), self.x.len())?;
        self.sampling.draw_into(self.dt, self.steps, &mut stream_rng(seed, index, Stream::Sampling), &mut self.schedule)?;
        self.compensator.reset()?;
        self.x.copy_from_slice(x0);
        let hold = self.compensator.holding_input_at(&self.x)?;
        self.compensator.set_initial_input(&hold)?;
        if let Some(d) = &self.channel_delay {
            self.channel = Some(PlantChannel::new(d, self.compensator.input_len(), self.dt, &hold)?);
        }
        self.noise = stream_rng(seed, index, Stream::MeasurementNoise);
        self.input_noise = stream_rng(seed, index, Stream::TorqueNoise);
        self.meas.fill(0.0);
        self.applied.fill(0.0);
        (self.next_sample, self.k) = (0, 0);
        Ok(())
    }

    /// The current tick k (t_k = k·dt).
    pub fn tick(&self) -> usize {
        self.k
    }

    /// The plant's state X(t_k).
    pub fn state(&self) -> &[f64] {
        &self.x
    }

    /// The latest measurement (zeros before the first).
    pub fn measurement(&self) -> &[f64] {
        &self.meas
    }

    /// The input the plant receives during tick k, after [`act`](Episode::act).
    pub fn applied(&self) -> &[f64] {
        &self.applied
    }

    /// The state to move and the input to move it under: what the plant's step takes.
    pub fn plant_io(&mut self) -> (&mut [f64], &[f64]) {
        (&mut self.x, &self.applied)
    }

    /// How many leading state components are positions.
    pub fn position_dim(&self) -> usize {
        self.position_dim
    }

    /// The measurement schedule drawn for this episode.
    pub fn schedule(&self) -> &Schedule {
        &self.schedule
    }

    /// The compensator.
    pub fn compensator(&self) -> &Compensator<'m, P, S> {
        &self.compensator
    }

    /// Tick k begins: when the schedule has a measurement at k, X(t_k) plus
    /// measurement noise goes to the compensator. Returns whether one did.
    #[inline]
    pub fn sense(&mut self) -> Result<bool> {
        let k = self.k;
        if self.schedule.sample_steps.get(self.next_sample) != Some(&k) {
            return Ok(false);
        }
        self.next_sample += 1;
        for i in 0..self.meas.len() {
            self.meas[i] = self.x[i] + self.sigma[i] * normal(&mut self.noise);
        }
        self.compensator.measure_at_step(k, &self.meas)?;
        Ok(true)
    }

    /// The compensator's command of tick k, and the input the plant receives
    /// now: the one leaving the delay line (or the plant's own channel), plus
    /// input noise.
    #[inline]
    pub fn act(&mut self) -> Result<()> {
        let k = self.k;
        self.compensator.command_at_step(k)?;
        match self.channel.as_mut() {
            Some(ch) => ch.step(k, self.compensator.sent(), &mut self.applied),
            None => self.applied.copy_from_slice(self.compensator.applied()),
        }
        if self.torque_noise_std > 0.0 {
            for a in self.applied.iter_mut() {
                *a += self.torque_noise_std * normal(&mut self.input_noise);
            }
        }
        Ok(())
    }

    /// Tick k is over (the plant has moved to t_{k+1}).
    #[inline]
    pub fn advance(&mut self) {
        self.k += 1;
    }

    /// The compensator, the episode over.
    pub fn into_compensator(self) -> Compensator<'m, P, S> {
        self.compensator
    }

    /// The schedule and the compensator, the episode over.
    pub fn into_parts(self) -> (Schedule, Compensator<'m, P, S>) {
        (self.schedule, self.compensator)
    }
}
