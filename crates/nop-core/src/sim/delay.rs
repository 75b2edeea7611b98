//! Time-varying input delay D(t): the profile (a config field) and the
//! arrival schedule the loop and the exact predictor follow.
//!
//! **Convention.** The plant applies at time t the input commanded at
//! φ(t) = t − D(t). On the step grid, N_k = round(D(t_k)/dt) and the plant
//! applies at step k the input commanded at step φ_k = max(φ_{k−1}, k − N_k):
//! the channel is first in, first out, so an input never overtakes a later
//! one. When dD/dt < 1 (validated for the sinusoid: a·ω < 1) φ is
//! increasing and φ_k = k − N_k exactly; an upward jump of a piecewise
//! constant delay makes the plant hold its last input until the new delay
//! has caught up (nothing new arrives meanwhile); a downward jump skips the
//! inputs it overtakes. Inputs commanded before t = 0 are the holding input.
//!
//! **The exact predictor.** At step k the input commanded now, u_k, first
//! reaches the plant at step σ_k = min{j ≥ k : φ_j ≥ k}. The prediction
//! horizon is σ_k − k steps (D(t_k) for a slowly varying delay, not D at the
//! arrival time), and every input the plant receives before σ_k is already
//! commanded: u_{φ_k}, u_{φ_{k+1}}, …, u_{φ_{σ_k − 1}}, in that order, with
//! repeats (holds) and gaps (skipped inputs). The loop keeps exactly that
//! sequence in its [`DelayLine`], so RK4 over the
//! line from X(t_k) gives X(t_{σ_k}) to round-off. The controller acts on
//! Ẑ_k ≈ X(t_{σ_k}) against the reference at t_{σ_k}, and between samples
//! Ẑ flows m_k = σ_{k+1} − σ_k steps under u_k (0 when u_k is skipped, 2 or
//! more when it is held). With a constant delay σ_k = k + N and m_k = 1:
//! the fixed-delay loop.
//!
//! **What a delay-input operator sees.** A neural operator trained for a
//! varying delay takes a history of fixed length N_max = max_t D(t)/dt
//! ([`SimConfig::max_delay_steps`](crate::sim::SimConfig::max_delay_steps))
//! and the horizon L_k·dt, L_k = σ_k − k, as an input `delay` (s). The
//! history is [`pad_history`]: the L_k inputs of the line, oldest first,
//! then the newest of them repeated up to N_max rows (zeros when the line is
//! empty). With a constant delay L_k = N_max = N and nothing is padded.

use serde::{Deserialize, Serialize};

use crate::error::{NopError, Result};
use crate::limits::{self, whole_steps_at_most};
use crate::sim::delay_line::DelayLine;

/// How the input delay varies around the config's `delay` (D_0).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(tag = "kind", rename_all = "snake_case", deny_unknown_fields)]
pub enum DelayVariation {
    /// D(t) = D_0 (the default; the fixed-delay loop, bit for bit). A struct
    /// variant so that an unknown key beside `kind = "constant"` is refused,
    /// as for the other kinds.
    Constant {},
    /// D(t) = D_0 + a·sin(ω t), rounded to whole steps at each step;
    /// requires 0 ≤ a ≤ D_0 and a·ω < 1 (so that t − D(t) increases).
    Sinusoid {
        /// a, s.
        amplitude: f64,
        /// ω, rad/s.
        frequency: f64,
    },
    /// D(t) = `delays[i]` for t in `[times[i], times[i+1])` (the last one held),
    /// D_0 before `times[0]`. Times and delays are whole multiples of dt.
    Piecewise {
        /// Switching times, s (increasing, ≥ 0, whole multiples of dt).
        times: Vec<f64>,
        /// The delay from each switching time on, s.
        delays: Vec<f64>,
    },
}

impl Default for DelayVariation {
    fn default() -> Self {
        DelayVariation::Constant {}
    }
}

impl DelayVariation {
    /// Whether the delay is the constant D_0.
    pub fn is_constant(&self) -> bool {
        matches!(self, DelayVariation::Constant {})
    }

    /// The profile's name, for messages.
    pub fn kind(&self) -> &'static str {
        match self {
            DelayVariation::Constant {} => "constant",
            DelayVariation::Sinusoid { .. } => "sinusoid",
            DelayVariation::Piecewise { .. } => "piecewise",
        }
    }

    /// N_k = round(D(t_k)/dt): the delay at step k in whole steps, for the
    /// base delay `d0`.
    pub fn delay_steps_at(&self, d0: f64, dt: f64, k: usize) -> usize {
        let d = match self {
            DelayVariation::Constant {} => d0,
            DelayVariation::Sinusoid { amplitude, frequency } => d0 + amplitude * (frequency * k as f64 * dt).sin(),
            // Switching times are whole steps: compare on the grid, not in floats.
            DelayVariation::Piecewise { times, delays } => match times.iter().rposition(|&s| (s / dt).round() as usize <= k) {
                Some(i) => delays[i],
                None => d0,
            },
        };
        (d / dt).round() as usize
    }

    /// The largest delay, s.
    pub fn max_delay(&self, d0: f64) -> f64 {
        match self {
            DelayVariation::Constant {} => d0,
            DelayVariation::Sinusoid { amplitude, .. } => d0 + amplitude,
            DelayVariation::Piecewise { delays, .. } => delays.iter().copied().fold(d0, f64::max),
        }
    }

    /// Check the profile against the base delay `d0` and the step `dt`.
    pub fn validate(&self, d0: f64, dt: f64) -> Result<()> {
        match self {
            DelayVariation::Constant {} => {}
            DelayVariation::Sinusoid { amplitude, frequency } => {
                let (a, w) = (*amplitude, *frequency);
                if !(a.is_finite() && a >= 0.0 && a <= d0) {
                    return Err(NopError::config("delay_variation.amplitude", a, format!("a finite amplitude in [0, delay = {d0}] s")));
                }
                if !(w.is_finite() && w >= 0.0) {
                    return Err(NopError::config("delay_variation.frequency", w, "a finite number ≥ 0"));
                }
                if a * w >= 1.0 {
                    return Err(NopError::config(
                        "delay_variation.frequency",
                        w,
                        format!("amplitude·frequency < 1 (dD/dt < 1, inputs arrive in order), got {}", a * w),
                    ));
                }
                whole_steps_at_most("delay_variation.amplitude", ((d0 + a) / dt).ceil() * dt, dt, limits::MAX_DELAY_STEPS)?;
            }
            DelayVariation::Piecewise { times, delays } => {
                if times.is_empty() || times.len() != delays.len() {
                    return Err(NopError::config(
                        "delay_variation.delays",
                        format!("{} delays for {} times", delays.len(), times.len()),
                        "one delay per switching time, at least one",
                    ));
                }
                for t in times {
                    whole_steps_at_most("delay_variation.times", *t, dt, limits::MAX_STEPS)?;
                }
                if times.windows(2).any(|w| w[1] <= w[0]) {
                    return Err(NopError::config("delay_variation.times", format!("{times:?}"), "strictly increasing times"));
                }
                for d in delays {
                    whole_steps_at_most("delay_variation.delays", *d, dt, limits::MAX_DELAY_STEPS)?;
                }
            }
        }
        Ok(())
    }
}

/// The delay line as a delay-input operator's history (see the module doc):
/// its `line.len()` inputs oldest first, then the newest one repeated, into
/// `out` (rows × nv, rows ≥ `line.len()`), converted by `convert`. Returns
/// the rows that are real inputs (L_k). Allocates nothing.
#[inline]
pub fn pad_history<T: Copy>(line: &DelayLine, out: &mut [T], convert: impl Fn(f64) -> T) -> usize {
    let nv = line.width();
    let (len, rows) = (line.len(), out.len().checked_div(nv).unwrap_or(0));
    assert!(len <= rows, "a delay line of {len} inputs in a history of {rows} rows");
    for (i, row) in out.chunks_exact_mut(nv.max(1)).enumerate() {
        if len == 0 {
            row.iter_mut().for_each(|d| *d = convert(0.0));
        } else {
            row.iter_mut().zip(line.get(i.min(len - 1))).for_each(|(d, s)| *d = convert(*s));
        }
    }
    len
}

/// The arrival schedule of a run of `steps` steps (see the module doc):
/// σ_k for k = 0 ..= steps, computed once before the loop.
#[derive(Clone, Debug)]
pub struct ArrivalSchedule {
    /// σ_k: the step at which the input commanded at step k first reaches the plant.
    pub arrival: Vec<usize>,
    /// The most inputs the delay line holds at once (its capacity).
    pub capacity: usize,
}

impl ArrivalSchedule {
    /// The schedule for base delay `d0`, profile `variation` and step `dt`.
    pub fn new(variation: &DelayVariation, d0: f64, dt: f64, steps: usize) -> ArrivalSchedule {
        let n_max = (variation.max_delay(d0) / dt).round() as usize;
        // φ_j for j up to steps + N_max + 1: every σ_k (k ≤ steps) lies within.
        let len = steps + n_max + 2;
        let mut phi = Vec::with_capacity(len);
        let mut last = i64::MIN;
        for j in 0..len {
            let n = variation.delay_steps_at(d0, dt, j) as i64;
            last = last.max(j as i64 - n);
            phi.push(last);
        }
        let mut arrival = Vec::with_capacity(steps + 1);
        let mut j = 0;
        for k in 0..=steps {
            while phi[j] < k as i64 {
                j += 1;
            }
            arrival.push(j);
        }
        // After step k's push the line holds the inputs of steps k .. σ_{k+1} − 1.
        let capacity = (0..steps).map(|k| arrival[k + 1] - k).max().unwrap_or(0).max(arrival[0]);
        ArrivalSchedule { arrival, capacity }
    }

    /// Steps Ẑ flows under the input of step k: m_k = σ_{k+1} − σ_k.
    #[inline(always)]
    pub fn repeats(&self, k: usize) -> usize {
        self.arrival[k + 1] - self.arrival[k]
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn constant_delay_arrives_n_steps_later() {
        let s = ArrivalSchedule::new(&DelayVariation::Constant {}, 0.005, 0.001, 10);
        assert_eq!(s.arrival, (5..16).collect::<Vec<_>>());
        assert_eq!(s.capacity, 6); // N + 1 between the push and the pop
    }

    #[test]
    fn upward_jump_holds_and_downward_jump_skips() {
        // D = 2 steps, 4 steps from t = 3 dt, 1 step from t = 8 dt.
        let v = DelayVariation::Piecewise { times: vec![0.003, 0.008], delays: vec![0.004, 0.001] };
        let s = ArrivalSchedule::new(&v, 0.002, 0.001, 10);
        // φ: 0-2=-2, -1, 0, max(0, 3-4)=0, 0, 1, 2, 3, 8-1=7, 8, 9, ...
        // σ_k = first j with φ_j ≥ k.
        assert_eq!(s.arrival, vec![2, 5, 6, 7, 8, 8, 8, 8, 9, 10, 11]);
        assert_eq!(s.repeats(0), 3); // u_0 held over steps 2, 3, 4
        assert_eq!(s.repeats(4), 0); // u_4 .. u_6 are overtaken
        assert!(v.validate(0.002, 0.001).is_ok());
    }

    #[test]
    fn a_short_line_is_padded_with_its_newest_input() {
        let mut out = [9.0f32; 8];
        assert_eq!(pad_history(&DelayLine::with_capacity(4, 0, &[5.0, 5.0]), &mut out, |x| x as f32), 0);
        assert_eq!(out, [0.0; 8], "an empty line pads with zeros");
        let mut line = DelayLine::with_capacity(4, 2, &[-1.0, -2.0]);
        let mut sink = [0.0; 2];
        line.push_repeated(&[1.0, 10.0], 1, &mut sink); // [h, h, 1] → h out: [h, 1]
        assert_eq!(pad_history(&line, &mut out, |x| x as f32), 2);
        assert_eq!(out, [-1.0, -2.0, 1.0, 10.0, 1.0, 10.0, 1.0, 10.0]);
        let mut full = [0.0f64; 4];
        assert_eq!(pad_history(&line, &mut full, |x| x), 2);
        assert_eq!(full, [-1.0, -2.0, 1.0, 10.0]);
    }

    #[test]
    fn fast_variation_is_refused() {
        let v = DelayVariation::Sinusoid { amplitude: 0.1, frequency: 10.0 };
        let e = v.validate(0.2, 0.001).unwrap_err().to_string();
        assert!(e.contains("delay_variation.frequency"), "{e}");
        assert!(DelayVariation::Sinusoid { amplitude: 0.3, frequency: 1.0 }.validate(0.2, 0.001).is_err());
        assert!(DelayVariation::Piecewise { times: vec![1.0, 0.5], delays: vec![0.1, 0.1] }.validate(0.2, 0.001).is_err());
        assert!(DelayVariation::Piecewise { times: vec![1.0], delays: vec![0.1005] }.validate(0.2, 0.001).is_err());
    }
}
