//! The plant's own input delay in nop's simulations, when it is not the one
//! the compensator is told: a constant per input (any time, not only whole
//! ticks), or a trace D(t) that drifts or jitters. The compensator never
//! sees it; studies of a wrong or estimated delay run the plant on it.
//!
//! A command sent at tick i is held over [t_i, t_{i+1}); the plant receives it
//! D later. Over the step [t_k, t_{k+1}) with D/dt = n + f (n whole, 0 ≤ f < 1)
//! the plant's input is the command of tick k − n − 1 for a fraction f of the
//! step and that of tick k − n for the rest: the step's input is their
//! average, (1 − f)·u(k − n) + f·u(k − n − 1), the same impulse as the
//! shifted hold. Before t = 0 the plant receives the initial input.

use crate::error::{NopError, Result};
use crate::limits;

/// The delay of the plant's inputs (see the [module doc](self)).
#[derive(Clone, Debug, PartialEq, serde::Serialize, serde::Deserialize)]
#[serde(tag = "kind", rename_all = "snake_case")]
pub enum PlantDelay {
    /// One delay for every input (one value) or one per input, s.
    Constant {
        /// The delays, s: one, or one per input.
        delays: Vec<f64>,
    },
    /// A delay D(t) for every input, linearly interpolated between the
    /// samples `(times[i], delays[i])` and held beyond the ends.
    Trace {
        /// Sample times, s, increasing.
        times: Vec<f64>,
        /// The delay at each, s.
        delays: Vec<f64>,
    },
}

impl PlantDelay {
    /// One delay for all inputs, s.
    pub fn constant(delay: f64) -> Self {
        PlantDelay::Constant { delays: vec![delay] }
    }

    /// Check it for a plant of `input_len` inputs at step `dt`; errors name `plant_delay`.
    pub fn validate(&self, input_len: usize, dt: f64) -> Result<()> {
        let check = |d: f64| -> Result<()> {
            if !(d.is_finite() && d >= 0.0) || d / dt > limits::MAX_DELAY_STEPS as f64 {
                return Err(NopError::config(
                    "plant_delay",
                    d,
                    format!("delays that are finite, ≥ 0 and at most {} s", limits::MAX_DELAY_STEPS as f64 * dt),
                ));
            }
            Ok(())
        };
        match self {
            PlantDelay::Constant { delays } => {
                if delays.len() != 1 && delays.len() != input_len {
                    return Err(NopError::config_debug("plant_delay", delays, format!("one delay, or one per input ({input_len})")));
                }
                delays.iter().try_for_each(|&d| check(d))
            }
            PlantDelay::Trace { times, delays } => {
                if times.is_empty() || times.len() != delays.len() {
                    return Err(NopError::config(
                        "plant_delay",
                        format!("{} times, {} delays", times.len(), delays.len()),
                        "a trace of as many times as delays, at least one",
                    ));
                }
                if times.iter().any(|t| !t.is_finite()) || times.windows(2).any(|w| w[1] <= w[0]) {
                    return Err(NopError::config_debug("plant_delay.times", &times[..times.len().min(8)], "finite, increasing times"));
                }
                delays.iter().try_for_each(|&d| check(d))
            }
        }
    }

    /// The most delay steps it reaches (rounded up).
    pub fn max_steps(&self, dt: f64) -> usize {
        let max = match self {
            PlantDelay::Constant { delays } | PlantDelay::Trace { delays, .. } => delays.iter().copied().fold(0.0, f64::max),
        };
        (max / dt).ceil() as usize
    }

    /// Input c's delay at time t, s.
    #[inline]
    pub fn delay_at(&self, c: usize, t: f64) -> f64 {
        match self {
            PlantDelay::Constant { delays } => delays[if delays.len() == 1 { 0 } else { c }],
            PlantDelay::Trace { times, delays } => {
                let i = times.partition_point(|&s| s <= t);
                if i == 0 {
                    delays[0]
                } else if i == times.len() {
                    delays[i - 1]
                } else {
                    let (t0, t1) = (times[i - 1], times[i]);
                    delays[i - 1] + (delays[i] - delays[i - 1]) * (t - t0) / (t1 - t0)
                }
            }
        }
    }
}

/// The plant's input channel: the commands sent, delayed by a [`PlantDelay`].
#[derive(Clone, Debug)]
pub struct PlantChannel {
    delay: PlantDelay,
    dt: f64,
    nv: usize,
    cap: usize,
    sent: Vec<f64>,
    initial: Vec<f64>,
    /// The delay in whole ticks when it is one constant for every input (the common case: each
    /// input then copies one row, with no arithmetic per component).
    whole: Option<usize>,
}

/// A delay within 1e-9 tick of a whole tick counts as whole (a told delay of 0.2 s at dt 1 ms is 200 ticks).
#[inline]
fn delay_ticks(delay: f64, dt: f64) -> f64 {
    let steps = delay / dt;
    let rounded = steps.round();
    if (steps - rounded).abs() < 1e-9 {
        rounded
    } else {
        steps
    }
}

/// The delay in whole ticks when `delay` is one constant, whole for every input.
fn whole_ticks(delay: &PlantDelay, dt: f64) -> Option<usize> {
    match delay {
        PlantDelay::Constant { delays } if delays.windows(2).all(|w| w[0] == w[1]) => {
            let steps = delay_ticks(delays[0], dt);
            (steps.fract() == 0.0).then_some(steps as usize)
        }
        _ => None,
    }
}

impl PlantChannel {
    /// A channel of `input_len` inputs at step `dt`, holding `initial` before t = 0.
    pub fn new(delay: &PlantDelay, input_len: usize, dt: f64, initial: &[f64]) -> Result<Self> {
        Self::with_capacity(delay, delay.max_steps(dt), input_len, dt, initial)
    }

    /// [`new`](PlantChannel::new) with room for delays of up to `max_steps` ticks, so that
    /// [`reset`](PlantChannel::reset) can later give it any whole delay up to that, in place.
    pub fn with_capacity(delay: &PlantDelay, max_steps: usize, input_len: usize, dt: f64, initial: &[f64]) -> Result<Self> {
        delay.validate(input_len, dt)?;
        crate::error::check_len("initial input", initial.len(), input_len)?;
        let cap = max_steps.max(delay.max_steps(dt)) + 2;
        Ok(PlantChannel {
            whole: whole_ticks(delay, dt),
            delay: delay.clone(),
            dt,
            nv: input_len,
            cap,
            sent: vec![0.0; cap * input_len],
            initial: initial.to_vec(),
        })
    }

    /// Start again, in place, holding `initial` before t = 0; with `whole_steps`, the delay
    /// becomes that many ticks for every input (at most the capacity: a randomised delay drawn
    /// per episode). Allocates nothing.
    pub fn reset(&mut self, initial: &[f64], whole_steps: Option<usize>) -> Result<()> {
        crate::error::check_len("initial input", initial.len(), self.nv)?;
        if let Some(steps) = whole_steps {
            if steps + 2 > self.cap {
                return Err(NopError::config("plant delay steps", steps, format!("at most {} (the channel's capacity)", self.cap - 2)));
            }
            let delay = steps as f64 * self.dt;
            match &mut self.delay {
                PlantDelay::Constant { delays } if delays.len() == 1 => delays[0] = delay,
                other => *other = PlantDelay::constant(delay),
            }
            self.whole = Some(steps);
        }
        // Rows of ticks ≥ 0 are written before they are read; ticks < 0 read `initial`.
        self.initial.copy_from_slice(initial);
        Ok(())
    }

    /// The delay in whole ticks, when it is one constant, whole number of ticks.
    pub fn whole_steps(&self) -> Option<usize> {
        self.whole
    }

    #[inline]
    fn sent_at(&self, c: usize, tick: isize) -> f64 {
        if tick < 0 {
            self.initial[c]
        } else {
            self.sent[(tick as usize % self.cap) * self.nv + c]
        }
    }

    /// The command `sent` at tick k goes in; the plant's input over [t_k, t_{k+1}) comes out in `applied`.
    #[inline]
    pub fn step(&mut self, k: usize, sent: &[f64], applied: &mut [f64]) {
        let nv = self.nv;
        let s = k % self.cap;
        self.sent[s * nv..(s + 1) * nv].copy_from_slice(sent);
        if let Some(n) = self.whole {
            match k.checked_sub(n) {
                Some(i) => {
                    let r = i % self.cap;
                    applied.copy_from_slice(&self.sent[r * nv..(r + 1) * nv]);
                }
                None => applied.copy_from_slice(&self.initial),
            }
            return;
        }
        let t = k as f64 * self.dt;
        for (c, a) in applied.iter_mut().enumerate() {
            let steps = delay_ticks(self.delay.delay_at(c, t), self.dt);
            let n = steps.floor();
            let f = steps - n;
            let i = k as isize - n as isize;
            let now = self.sent_at(c, i);
            *a = if f == 0.0 { now } else { (1.0 - f) * now + f * self.sent_at(c, i - 1) };
        }
    }

    /// The commands sent at the `out.len() / nv` ticks before tick k, oldest first (the
    /// initial input for ticks before 0): with a whole delay of n ticks and n rows, the
    /// inputs still in flight at tick k. At most the capacity's rows.
    pub fn copy_recent(&self, k: usize, out: &mut [f64]) {
        let nv = self.nv.max(1);
        let rows = (out.len() / nv).min(self.cap - 1);
        let out = &mut out[..rows * nv];
        // Ticks before 0 hold the initial input; the rest is at most two runs of the ring.
        let before = rows.saturating_sub(k);
        let (held, sent) = out.split_at_mut(before * nv);
        for row in held.chunks_exact_mut(nv) {
            row.copy_from_slice(&self.initial);
        }
        let first = k - (rows - before);
        let start = first % self.cap;
        let count = rows - before;
        let run = count.min(self.cap - start);
        sent[..run * nv].copy_from_slice(&self.sent[start * nv..(start + run) * nv]);
        sent[run * nv..].copy_from_slice(&self.sent[..(count - run) * nv]);
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_whole_delay_shifts_and_a_fraction_averages() {
        let mut ch = PlantChannel::new(&PlantDelay::Constant { delays: vec![0.002, 0.0025] }, 2, 0.001, &[-1.0, -1.0]).unwrap();
        let mut out = [0.0; 2];
        let mut got = vec![];
        for k in 0..6 {
            ch.step(k, &[k as f64, k as f64], &mut out);
            got.push(out);
        }
        assert_eq!(got.iter().map(|o| o[0]).collect::<Vec<_>>(), vec![-1.0, -1.0, 0.0, 1.0, 2.0, 3.0]);
        // 2.5 ticks: half of tick k − 2's command, half of tick k − 3's.
        assert_eq!(got.iter().map(|o| o[1]).collect::<Vec<_>>(), vec![-1.0, -1.0, -0.5, 0.5, 1.5, 2.5]);
    }

    #[test]
    fn the_recent_commands_are_read_oldest_first_across_the_ring() {
        let mut ch = PlantChannel::with_capacity(&PlantDelay::constant(0.0), 3, 1, 1.0, &[-1.0]).unwrap();
        ch.reset(&[-1.0], Some(3)).unwrap();
        let mut out = [0.0; 3];
        let mut applied = [0.0];
        ch.copy_recent(0, &mut out);
        assert_eq!(out, [-1.0, -1.0, -1.0]);
        for k in 0..12 {
            ch.step(k, &[k as f64], &mut applied);
            ch.copy_recent(k + 1, &mut out);
            let want: Vec<f64> = (k as isize - 2..=k as isize).map(|t| if t < 0 { -1.0 } else { t as f64 }).collect();
            assert_eq!(out.to_vec(), want, "after tick {k}");
            // The plant receives the command of 3 ticks before.
            assert_eq!(applied[0], if k < 3 { -1.0 } else { (k - 3) as f64 });
        }
    }

    #[test]
    fn a_trace_interpolates_and_bad_delays_are_refused() {
        let d = PlantDelay::Trace { times: vec![0.0, 1.0], delays: vec![0.1, 0.3] };
        assert!((d.delay_at(0, 0.5) - 0.2).abs() < 1e-15 && d.delay_at(0, 2.0) == 0.3 && d.delay_at(0, -1.0) == 0.1);
        assert!(PlantDelay::constant(-0.1).validate(6, 0.001).is_err());
        assert!(PlantDelay::constant(f64::NAN).validate(6, 0.001).is_err());
        assert!(PlantDelay::Constant { delays: vec![0.1, 0.2] }.validate(6, 0.001).is_err());
        assert!(PlantDelay::Trace { times: vec![1.0, 0.0], delays: vec![0.1, 0.2] }.validate(6, 0.001).is_err());
    }
}
