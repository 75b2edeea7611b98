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
//!
//! The part of an episode that does not depend on who chooses the input is
//! [`EpisodeIo`]: the schedule and measurement noise (what comes out of the
//! plant), the plant's input channel and input noise (what goes in), the
//! state and the tick. An [`Episode`] is an `EpisodeIo` driven by its
//! compensator's commands; the vector env's arms (`sim::vec_env`) are
//! `EpisodeIo`s driven by a policy's actions, so the loop's body is written
//! once for both.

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

/// An episode's plant side, whoever chooses its input: the measurement
/// schedule and noise, the plant's input channel and input noise, X(t_k) and
/// the tick k; see the [module doc](self). A tick is [`sense`](EpisodeIo::sense),
/// the input chosen, [`deliver`](EpisodeIo::deliver), the plant's step on
/// [`plant_io`](EpisodeIo::plant_io), then [`advance`](EpisodeIo::advance).
#[derive(Debug)]
pub struct EpisodeIo {
    schedule: Schedule,
    sampling: Sampling,
    /// The plant's own input channel; `None`: the driver's delay line delivers (a told delay).
    channel: Option<PlantChannel>,
    noise: ChaCha8Rng,
    input_noise: ChaCha8Rng,
    sigma: Vec<f64>,
    position_dim: usize,
    pub(crate) x: Vec<f64>,
    meas: Vec<f64>,
    pub(crate) applied: Vec<f64>,
    next_sample: usize,
    k: usize,
    /// The tick of the latest measurement.
    measured: usize,
    torque_noise_std: f64,
    steps: usize,
    dt: f64,
}

impl EpisodeIo {
    /// Episode `index` of run `seed` from `start`: the schedule drawn for `config`'s steps, the
    /// noise streams, `channel` the plant's own input channel (`None`: the driver's delay line
    /// delivers), `input_len` inputs.
    pub fn new(
        start: EpisodeStart,
        config: &SimConfig,
        sampling: &Sampling,
        channel: Option<PlantChannel>,
        input_len: usize,
        seed: u64,
        index: u64,
    ) -> Result<Self> {
        let (steps, dt) = (config.steps(), config.dt);
        let EpisodeStart { x, sigma, position_dim } = start;
        crate::error::check_len("measurement noise σ", sigma.len(), x.len())?;
        let mut schedule = Schedule::default();
        let capacity = sampling.max_samples(dt, steps);
        schedule.sample_steps.reserve(capacity);
        schedule.dropped_steps.reserve(capacity);
        sampling.draw_into(dt, steps, &mut stream_rng(seed, index, Stream::Sampling), &mut schedule)?;
        let n = x.len();
        Ok(EpisodeIo {
            schedule,
            sampling: sampling.clone(),
            channel,
            noise: stream_rng(seed, index, Stream::MeasurementNoise),
            input_noise: stream_rng(seed, index, Stream::TorqueNoise),
            sigma,
            position_dim,
            x,
            meas: vec![0.0; n],
            applied: vec![0.0; input_len],
            next_sample: 0,
            k: 0,
            measured: 0,
            torque_noise_std: config.torque_noise_std,
            steps,
            dt,
        })
    }

    /// Start episode `index` of run `seed` again from X(0) = `x0`, in place: the schedule and
    /// the noise streams drawn as [`new`](EpisodeIo::new) draws them, the plant's channel (if
    /// any) empty and holding `hold` before t = 0, its delay `channel_steps` whole ticks when
    /// given. Allocates nothing.
    pub fn reset(&mut self, seed: u64, index: u64, x0: &[f64], hold: &[f64], channel_steps: Option<usize>) -> Result<()> {
        crate::error::check_len("x0", x0.len(), self.x.len())?;
        self.sampling.draw_into(self.dt, self.steps, &mut stream_rng(seed, index, Stream::Sampling), &mut self.schedule)?;
        self.x.copy_from_slice(x0);
        if let Some(ch) = &mut self.channel {
            ch.reset(hold, channel_steps)?;
        }
        self.noise = stream_rng(seed, index, Stream::MeasurementNoise);
        self.input_noise = stream_rng(seed, index, Stream::TorqueNoise);
        self.meas.fill(0.0);
        self.applied.copy_from_slice(hold);
        (self.next_sample, self.k, self.measured) = (0, 0, 0);
        Ok(())
    }

    /// The current tick k (t_k = k·dt).
    #[inline]
    pub fn tick(&self) -> usize {
        self.k
    }

    /// The plant's state X(t_k).
    #[inline]
    pub fn state(&self) -> &[f64] {
        &self.x
    }

    /// The latest measurement (zeros before the first).
    #[inline]
    pub fn measurement(&self) -> &[f64] {
        &self.meas
    }

    /// The tick of the latest measurement (0 before the first).
    #[inline]
    pub fn measured_tick(&self) -> usize {
        self.measured
    }

    /// The input the plant receives during tick k, after [`deliver`](EpisodeIo::deliver).
    #[inline]
    pub fn applied(&self) -> &[f64] {
        &self.applied
    }

    /// The state to move and the input to move it under: what the plant's step takes.
    #[inline]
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

    /// The plant's own input channel, when it has one.
    pub fn channel(&self) -> Option<&PlantChannel> {
        self.channel.as_ref()
    }

    /// Tick k begins: when the schedule has a measurement at k, X(t_k) plus measurement noise,
    /// returned (and kept as [`measurement`](EpisodeIo::measurement)).
    #[inline]
    pub fn sense(&mut self) -> Option<&[f64]> {
        let k = self.k;
        if self.schedule.sample_steps.get(self.next_sample) != Some(&k) {
            return None;
        }
        self.next_sample += 1;
        self.measured = k;
        for i in 0..self.meas.len() {
            self.meas[i] = self.x[i] + self.sigma[i] * normal(&mut self.noise);
        }
        Some(&self.meas)
    }

    /// The input `sent` at tick k goes in; the plant receives, over [t_k, t_{k+1}), the one
    /// leaving its own channel, or `delivered` (what the driver's delay line brings now) when it
    /// has none, plus input noise: [`applied`](EpisodeIo::applied).
    #[inline]
    pub fn deliver(&mut self, sent: &[f64], delivered: &[f64]) {
        match self.channel.as_mut() {
            Some(ch) => ch.step(self.k, sent, &mut self.applied),
            None => self.applied.copy_from_slice(delivered),
        }
        if self.torque_noise_std > 0.0 {
            for a in self.applied.iter_mut() {
                *a += self.torque_noise_std * normal(&mut self.input_noise);
            }
        }
    }

    /// Tick k is over (the plant has moved to t_{k+1}).
    #[inline]
    pub fn advance(&mut self) {
        self.k += 1;
    }
}

/// One steppable episode around a built compensator; see the [module doc](self).
pub struct Episode<'m, P: Predictor<S>, S: Controlled + 'm> {
    io: EpisodeIo,
    compensator: Compensator<'m, P, S>,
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
        // The delay line starts full of the input that holds the initial state (a robot's gravity torque).
        let hold = compensator.holding_input_at(&start.x)?;
        compensator.set_initial_input(&hold)?;
        if plant_delay.is_some() && !config.delay_variation.is_constant() {
            return Err(NopError::config(
                "plant_delay",
                "given",
                "no delay_variation with a plant delay of its own (give the plant a trace instead)",
            ));
        }
        let channel_delay = match (plant_delay, compensator.delay_estimator()) {
            (Some(d), _) => Some(d.clone()),
            (None, Some(_)) => Some(PlantDelay::constant(config.delay)),
            (None, None) => None,
        };
        let m = compensator.input_len();
        let channel = match &channel_delay {
            Some(d) => Some(PlantChannel::new(d, m, config.dt, &hold)?),
            None => None,
        };
        let mut io = EpisodeIo::new(start, config, sampling, channel, m, seed, index)?;
        io.applied.copy_from_slice(&hold);
        Ok(Episode { io, compensator })
    }

    /// Start episode `index` of run `seed` again from X(0) = `x0`, in place: the
    /// schedule and the noise streams drawn as [`new`](Episode::new) draws them,
    /// the compensator as built (its line full of the input that holds `x0`), the
    /// plant's channel empty. The episode then runs the same bits as a new one.
    pub fn reset(&mut self, seed: u64, index: u64, x0: &[f64]) -> Result<()> {
        crate::error::check_len("x0", x0.len(), self.io.x.len())?;
        self.compensator.reset()?;
        let hold = self.compensator.holding_input_at(x0)?;
        self.compensator.set_initial_input(&hold)?;
        self.io.reset(seed, index, x0, &hold, None)
    }

    /// The current tick k (t_k = k·dt).
    pub fn tick(&self) -> usize {
        self.io.tick()
    }

    /// The plant's state X(t_k).
    pub fn state(&self) -> &[f64] {
        self.io.state()
    }

    /// The latest measurement (zeros before the first).
    pub fn measurement(&self) -> &[f64] {
        self.io.measurement()
    }

    /// The input the plant receives during tick k, after [`act`](Episode::act).
    pub fn applied(&self) -> &[f64] {
        self.io.applied()
    }

    /// The state to move and the input to move it under: what the plant's step takes.
    pub fn plant_io(&mut self) -> (&mut [f64], &[f64]) {
        self.io.plant_io()
    }

    /// How many leading state components are positions.
    pub fn position_dim(&self) -> usize {
        self.io.position_dim()
    }

    /// The measurement schedule drawn for this episode.
    pub fn schedule(&self) -> &Schedule {
        self.io.schedule()
    }

    /// The compensator.
    pub fn compensator(&self) -> &Compensator<'m, P, S> {
        &self.compensator
    }

    /// Tick k begins: when the schedule has a measurement at k, X(t_k) plus
    /// measurement noise goes to the compensator. Returns whether one did.
    #[inline]
    pub fn sense(&mut self) -> Result<bool> {
        let k = self.io.tick();
        match self.io.sense() {
            Some(meas) => {
                self.compensator.measure_at_step(k, meas)?;
                Ok(true)
            }
            None => Ok(false),
        }
    }

    /// The compensator's command of tick k, and the input the plant receives
    /// now: the one leaving the delay line (or the plant's own channel), plus
    /// input noise.
    #[inline]
    pub fn act(&mut self) -> Result<()> {
        self.compensator.command_at_step(self.io.tick())?;
        self.io.deliver(self.compensator.sent(), self.compensator.applied());
        Ok(())
    }

    /// Tick k is over (the plant has moved to t_{k+1}).
    #[inline]
    pub fn advance(&mut self) {
        self.io.advance();
    }

    /// The compensator, the episode over.
    pub fn into_compensator(self) -> Compensator<'m, P, S> {
        self.compensator
    }

    /// The schedule and the compensator, the episode over.
    pub fn into_parts(self) -> (Schedule, Compensator<'m, P, S>) {
        (self.io.schedule, self.compensator)
    }
}
