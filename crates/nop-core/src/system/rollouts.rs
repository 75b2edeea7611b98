//! Training pairs for any [`System`], in parallel: the robot's
//! [`crate::rollouts`] scheme over [`run_system`].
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

use std::sync::atomic::{AtomicBool, AtomicUsize, Ordering};

use rayon::prelude::*;

use crate::error::{NopError, Result};
use crate::rollouts::{DatasetArrays, RolloutOptions, Store};
use crate::sim::config::limits;
use crate::sim::rng::{normal, stream_rng, Stream};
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
    let (n, m) = (system.state_dim(), system.input_dim());
    validate(options, config, n, m)?;
    let pairs = options.range_pairs(config, &range)?;
    let (delay, points, per) = (config.delay_steps(), options.horizon_steps(config) + 1, options.pairs_per_rollout(config));
    let mut out = DatasetArrays {
        measurement: vec![T::default(); pairs * n],
        input_history: vec![T::default(); pairs * delay * m],
        prediction: vec![T::default(); pairs * n],
        horizon: vec![T::default(); pairs * points * n],
        reference: vec![T::default(); pairs * points * n],
        time: vec![0.0; pairs],
        delay: vec![delay as f64 * config.dt; pairs],
        rollout: vec![0; pairs],
    };
    let chunks = (
        out.measurement.par_chunks_mut(per * n),
        out.input_history.par_chunks_mut(per * delay * m),
        out.prediction.par_chunks_mut(per * n),
        out.horizon.par_chunks_mut(per * points * n),
        out.reference.par_chunks_mut(per * points * n),
        out.time.par_chunks_mut(per),
        out.rollout.par_chunks_mut(per),
    );
    chunks.into_par_iter().enumerate().try_for_each(|(i, (measurement, history, prediction, horizon, reference, time, rollout))| {
        let (r, count) = (range.start + i, time.len());
        // Workspaces of this rollout's pairs, allocated once.
        let mut labels = Flow::new(system, config.dt);
        let mut exact = SystemNumerical::with_steps(1);
        SystemPredictor::<S>::prepare(&mut exact, system, config, None)?;
        let mut noise = stream_rng(seed, r as u64, Stream::PairNoise);
        let sigma = system.noise_sigma(config);
        let (mut meas, mut p0, mut z, mut u) = (vec![0.0; n], vec![0.0; n], vec![0.0; n], vec![0.0; m]);
        let (mut hist, mut des) = (vec![0.0; delay * m], vec![0.0; n]);
        let mut j = 0;
        let mut observe = |k: usize, x: &[f64], line: &DelayLine| -> Result<()> {
            if !k.is_multiple_of(options.stride) || j >= count {
                return Ok(());
            }
            if cancel.load(Ordering::Relaxed) {
                return Err(NopError::Interrupted);
            }
            let t = k as f64 * config.dt;
            for i in 0..n {
                meas[i] = x[i] + sigma[i] * normal(&mut noise);
            }
            exact.predict(&mut labels, &meas, line, t, &mut p0)?;
            z.copy_from_slice(&p0);
            for s in 0..points {
                let ts = t + config.delay + s as f64 * config.dt;
                horizon[(j * points + s) * n..(j * points + s + 1) * n].iter_mut().zip(&z).for_each(|(d, v)| *d = T::from_f64(*v));
                let row = &mut reference[(j * points + s) * n..(j * points + s + 1) * n];
                system.desired(&mut labels.work, ts, &mut des);
                row.iter_mut().zip(&des).for_each(|(d, v)| *d = T::from_f64(*v));
                if s + 1 < points {
                    labels.control(&z, ts, &mut u);
                    labels.rk4_step(&mut z, &u);
                }
            }
            line.copy_oldest_first(&mut hist);
            measurement[j * n..(j + 1) * n].iter_mut().zip(&meas).for_each(|(d, v)| *d = T::from_f64(*v));
            prediction[j * n..(j + 1) * n].iter_mut().zip(&p0).for_each(|(d, v)| *d = T::from_f64(*v));
            history[j * delay * m..(j + 1) * delay * m].iter_mut().zip(&hist).for_each(|(d, v)| *d = T::from_f64(*v));
            time[j] = t;
            rollout[j] = r as u32;
            j += 1;
            done.fetch_add(1, Ordering::Relaxed);
            Ok(())
        };
        let needed = SimConfig { duration: ((count - 1) * options.stride + 1) as f64 * config.dt, ..config.clone() };
        let spec = SystemSpec { plant: system, model: system, config: &needed, sampling: &options.sampling };
        run_system(&spec, &mut SystemNumerical::with_steps(1), seed, r as u64, false, &mut observe)?;
        Ok(())
    })?;
    Ok(out)
}
