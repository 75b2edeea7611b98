//! The limits of every size the loop is built from (steps, delays, threads,
//! datasets) and the checks that turn a time into whole steps: below the
//! config, the delay and the sampling, which all read them. Every size derived
//! from input is checked against these before anything is allocated: out of
//! range is a [`NopError::Config`] naming the field.

use crate::error::{NopError, Result};

/// Smallest step dt, s (1 µs).
pub const MIN_DT: f64 = 1e-6;
/// Largest step dt, s.
pub const MAX_DT: f64 = 1.0;
/// Most simulated steps K = duration / dt: 10⁷ (10⁴ s at 1 ms; a recorded
/// run of a 6-joint robot then holds about 5 GB).
pub const MAX_STEPS: usize = 10_000_000;
/// Most delay steps N = D / dt: 10⁶.
pub const MAX_DELAY_STEPS: usize = 1_000_000;
/// Most Picard sub-steps M per predictor step.
pub const MAX_PICARD_SUBSTEPS: usize = 1_000;
/// Most plant sub-steps per step.
pub const MAX_PLANT_SUBSTEPS: usize = 1_000;
/// Most Picard grid nodes (N/k)·M + 1.
pub const MAX_PICARD_NODES: usize = 10_000_000;
/// Most Picard iterations per prediction.
pub const MAX_PICARD_ITERATIONS: usize = 1_000_000;
/// Most worker threads (rollouts) and ONNX Runtime intra-op threads.
pub const MAX_THREADS: usize = 256;
/// Most Case 1 horizon steps H = h / dt.
pub const MAX_HORIZON_STEPS: usize = 100_000;
/// Most ticks with no command over which a compensator still flows its
/// prediction Ẑ open loop (10⁴: 10 s at 1 ms). Over a longer gap the last
/// input is held (the delay line filled once, whatever the gap's length) and
/// Ẑ is dropped: the next command needs a measurement first.
pub const MAX_FLOWED_GAP_STEPS: usize = 10_000;
/// Most memory a vector environment's arms may hold, bytes (64 GiB), as
/// estimated from their sizes before any arm is built (`num_envs` × the
/// bytes of one arm: delay lines, schedule, observation, model workspaces).
pub const MAX_ENV_BYTES: u128 = 64 << 30;
/// Largest dataset of training pairs, bytes of arrays: 64 GiB.
pub const MAX_DATASET_BYTES: u128 = 64 << 30;

/// `threads` within 1 ..= [`MAX_THREADS`], or a config error naming `field`.
pub fn check_threads(field: &str, threads: usize) -> Result<()> {
    if threads == 0 || threads > MAX_THREADS {
        return Err(NopError::config(field, threads, format!("an integer in 1..={}", MAX_THREADS)));
    }
    Ok(())
}

/// `x / dt` as a whole number of steps, or a config error naming `field`.
pub fn whole_steps(field: &str, x: f64, dt: f64) -> Result<usize> {
    whole_steps_at_most(field, x, dt, usize::MAX)
}

/// [`whole_steps`], refusing more than `max` steps (before anything is sized from it).
pub fn whole_steps_at_most(field: &str, x: f64, dt: f64, max: usize) -> Result<usize> {
    let steps = x / dt;
    let rounded = steps.round();
    if !x.is_finite() || x < 0.0 || (steps - rounded).abs() > 1e-6 * rounded.max(1.0) {
        return Err(NopError::config(field, x, format!("a non-negative whole multiple of dt = {dt} s")));
    }
    if rounded > max as f64 {
        return Err(NopError::config(field, x, format!("at most {max} steps of dt = {dt} s ({} s)", max as f64 * dt)));
    }
    Ok(rounded as usize)
}
