//! Training pairs for any [`System`], in parallel: the robot's
//! [`crate::rollouts`] scheme over [`run_system`], on the same generator
//! (the rollouts, the stride, cancel and count are written once there; here
//! is how a system's pair is labelled).
//!
//! Pair j of rollout r at step k (T = k·dt) holds the noisy measurement
//! X(T) + noise (n), the delay line at T (N × m, oldest first), the Case 2
//! label P(0) (the exact predictor from that measurement and line, n), the
//! Case 1 label Z over [T, T + h] (the flow from P(0) under
//! u = κ(Z, T + D + s·dt), (H + 1) × n) and the desired state X_d at
//! T + D + s·dt ((H + 1) × n: the system's reference, in state coordinates).
//! Rollout r draws from streams seeded by (seed, r): the data never depends
//! on the thread count. The rollouts differ by their initial state
//! (`initial_state_range`), schedule and noise.

use std::sync::atomic::{AtomicBool, AtomicUsize};

use rand_chacha::ChaCha8Rng;

use crate::error::{NopError, Result};
use crate::limits;
use crate::rollouts::{generate_pairs, DatasetArrays, PairLabeller, PairRows, PairSource, PairWidths, RolloutOptions, Store};
use crate::sim::rng::{normal, stream_rng, Stream};
use crate::sim::simulate::Observer;
use crate::sim::{DelayLine, SimConfig};
use crate::system::{run_system, Flow, System, SystemNumerical, SystemPredictor, SystemSpec};

/// Check the options for a system of state size `n` and input size `m`:
/// [`RolloutOptions::validate`]'s rules, sizes from n and m, and the
/// robot-only fields (reference amplitude, frequency, phases) at their defaults.
pub fn validate(options: &RolloutOptions, config: &SimConfig, n: usize, m: usize) -> Result<()> {
    options.validate(config, 1)?;
    if !config.delay_variation.is_constant() {
        return Err(NopError::config_debug(
            "delay_variation",
            config.delay_variation.kind(),
            "a constant delay for a system's pairs (the delay-input P̂ is a robot's)",
        ));
    }
    let defaults = RolloutOptions::default();
    if options.amplitude_range != defaults.amplitude_range || options.frequency_range != defaults.frequency_range || options.random_phases {
        return Err(NopError::config_debug(
            "amplitude_range",
            options.amplitude_range,
            "the defaults: the randomised joint reference (amplitude_range, frequency_range, random_phases) is a robot's",
        ));
    }
    let points = options.horizon_steps(config) as u128 + 1;
    let per_pair = 2 * n as u128 + config.delay_steps() as u128 * m as u128 + 2 * points * n as u128 + 2;
    if options.n_pairs as u128 * per_pair * 8 > limits::MAX_DATASET_BYTES {
        return Err(NopError::config_debug(
            "n_pairs",
            options.n_pairs,
            format!("a dataset of at most {} GiB", limits::MAX_DATASET_BYTES >> 30),
        ));
    }
    Ok(())
}

/// The dataset of `options.n_pairs` pairs of `system` (inside the caller's
/// rayon pool). `done` counts finished pairs; `cancel` stops every worker
/// within one pair.
pub fn generate<S: System, T: Store>(
    system: &S,
    config: &SimConfig,
    options: &RolloutOptions,
    seed: u64,
    cancel: &AtomicBool,
    done: &AtomicUsize,
) -> Result<DatasetArrays<T>> {
    system.validate(config)?;
    validate(options, config, system.state_dim(), system.input_dim())?;
    generate_range(system, config, options, seed, 0..options.rollouts(config), cancel, done)
}

/// The pairs of rollouts `range` of the run `(seed, options.n_pairs)`, as
/// [`generate`] stores them: consecutive ranges concatenate to [`generate`]'s
/// arrays bit for bit (as [`crate::rollouts::generate_range`] for a robot;
/// what a Ray task of a system's run computes).
#[allow(clippy::too_many_arguments)]
pub fn generate_range<S: System, T: Store>(
    system: &S,
    config: &SimConfig,
    options: &RolloutOptions,
    seed: u64,
    range: std::ops::Range<usize>,
    cancel: &AtomicBool,
    done: &AtomicUsize,
) -> Result<DatasetArrays<T>> {
    system.validate(config)?;
    validate(options, config, system.state_dim(), system.input_dim())?;
    generate_pairs(&SystemPairs { system, config, options, seed }, config, options, range, cancel, done)
}

/// A system's pairs: what every rollout of one [`generate`] call shares.
struct SystemPairs<'a, S: System> {
    system: &'a S,
    config: &'a SimConfig,
    options: &'a RolloutOptions,
    seed: u64,
}

impl<S: System> PairSource for SystemPairs<'_, S> {
    /// The rollouts differ by their streams only (initial state, schedule, noise).
    type Scenario = ();
    type Labeller<'s>
        = SystemLabels<'s, S>
    where
        Self: 's;

    fn widths(&self) -> PairWidths {
        let (n, m) = (self.system.state_dim(), self.system.input_dim());
        let points = self.options.horizon_steps(self.config) + 1;
        PairWidths {
            measurement: n,
            input_history: self.config.delay_steps() * m,
            prediction: n,
            horizon: points * n,
            reference: points * n,
        }
    }

    fn scenario(&self, _: usize) {}

    fn labeller<'s>(&'s self, _: &'s (), r: usize) -> Result<SystemLabels<'s, S>> {
        let SystemPairs { system, config, options, seed } = *self;
        let (n, m, delay, points) = (system.state_dim(), system.input_dim(), config.delay_steps(), options.horizon_steps(config) + 1);
        let mut exact = SystemNumerical::with_steps(1);
        SystemPredictor::<S>::prepare(&mut exact, system, config, None)?;
        Ok(SystemLabels {
            system,
            config,
            labels: Flow::new(system, config.dt),
            exact,
            noise: stream_rng(seed, r as u64, Stream::PairNoise),
            sigma: system.noise_sigma(config),
            meas: vec![0.0; n],
            p0: vec![0.0; n],
            z: vec![0.0; n],
            u: vec![0.0; m],
            hist: vec![0.0; delay * m],
            des: vec![0.0; n],
            horizon: vec![0.0; points * n],
            reference: vec![0.0; points * n],
        })
    }

    fn run(&self, _: &(), duration: f64, r: usize, observer: &mut Observer<'_>) -> Result<()> {
        let needed = SimConfig { duration, ..self.config.clone() };
        let spec = SystemSpec { plant: self.system, model: self.system, config: &needed, sampling: &self.options.sampling };
        run_system(&spec, &mut SystemNumerical::with_steps(1), self.seed, r as u64, false, observer)?;
        Ok(())
    }
}

/// One rollout's label workspaces and the current pair, allocated once per rollout.
struct SystemLabels<'s, S: System> {
    system: &'s S,
    config: &'s SimConfig,
    /// The flow of the labels (and the controller's scratch).
    labels: Flow<'s, S>,
    exact: SystemNumerical,
    noise: ChaCha8Rng,
    sigma: Vec<f64>,
    meas: Vec<f64>,
    p0: Vec<f64>,
    z: Vec<f64>,
    u: Vec<f64>,
    hist: Vec<f64>,
    des: Vec<f64>,
    horizon: Vec<f64>,
    reference: Vec<f64>,
}

impl<S: System> PairLabeller for SystemLabels<'_, S> {
    /// The pair at time `t`: the noisy measurement, P(0), the flow from it
    /// under κ(Z, T + D + s·dt) and the desired states at those times, the line.
    fn label(&mut self, x: &[f64], line: &DelayLine, t: f64) -> Result<()> {
        let (config, n) = (self.config, self.meas.len());
        for i in 0..n {
            self.meas[i] = x[i] + self.sigma[i] * normal(&mut self.noise);
        }
        self.exact.predict(&mut self.labels, &self.meas, line, t, &mut self.p0)?;
        self.z.copy_from_slice(&self.p0);
        let points = self.horizon.len() / n;
        for s in 0..points {
            let ts = t + config.delay + s as f64 * config.dt;
            self.horizon[s * n..(s + 1) * n].copy_from_slice(&self.z);
            self.system.desired(&mut self.labels.work, ts, &mut self.des);
            self.reference[s * n..(s + 1) * n].copy_from_slice(&self.des);
            if s + 1 < points {
                self.labels.control(&self.z, ts, &mut self.u);
                self.labels.rk4_step(&mut self.z, &self.u);
            }
        }
        line.copy_oldest_first(&mut self.hist);
        Ok(())
    }

    #[inline]
    fn rows(&self) -> PairRows<'_> {
        PairRows {
            measurement: &self.meas,
            input_history: &self.hist,
            prediction: &self.p0,
            horizon: &self.horizon,
            reference: &self.reference,
            delay: self.config.delay_steps() as f64 * self.config.dt,
        }
    }
}
