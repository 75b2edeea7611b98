//! Sampling schedules: when the state is measured.

use rand::RngExt;
use rand_chacha::ChaCha8Rng;
use serde::{Deserialize, Serialize};

use crate::error::{NopError, Result};
use crate::limits::whole_steps;

/// When measurements arrive. The first sample is always at t = 0.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(tag = "kind", rename_all = "snake_case")]
pub enum Sampling {
    /// Every `h` seconds (a whole multiple of dt).
    Uniform {
        /// Gap, s.
        h: f64,
    },
    /// Gaps drawn uniformly among the whole steps in [h_min, h_max].
    Bounded {
        /// Smallest gap, s.
        h_min: f64,
        /// Largest gap, s.
        h_max: f64,
    },
    /// A base schedule whose samples after t = 0 are each lost with probability p (a faulty sensor).
    Dropout {
        /// The schedule the sensor tries to follow.
        base: Box<Sampling>,
        /// Probability that one scheduled measurement is lost, in [0, 1).
        p: f64,
    },
    /// An explicit list of sample times, s (whole multiples of dt, increasing).
    At {
        /// Sample times, s.
        times: Vec<f64>,
    },
}

/// A drawn schedule on the step grid.
#[derive(Clone, Debug, Default, PartialEq)]
pub struct Schedule {
    /// Steps at which a measurement arrives (increasing, starts with 0).
    pub sample_steps: Vec<usize>,
    /// Steps at which a scheduled measurement was lost.
    pub dropped_steps: Vec<usize>,
}

impl Sampling {
    /// The paper's schedule of the closed-loop experiment: gaps drawn among
    /// the whole steps in [0.02, 0.1] s. The default of `nop.simulate`.
    pub fn paper() -> Sampling {
        Sampling::Bounded { h_min: 0.02, h_max: 0.1 }
    }

    /// Check the parameters against the step `dt`.
    pub fn validate(&self, dt: f64) -> Result<()> {
        match self {
            Sampling::Uniform { h } => {
                if whole_steps("sampling.h", *h, dt)? == 0 {
                    return Err(NopError::config("sampling.h", h, "a gap of at least one step dt"));
                }
            }
            Sampling::Bounded { h_min, h_max } => {
                let lo = whole_steps("sampling.h_min", *h_min, dt)?;
                let hi = whole_steps("sampling.h_max", *h_max, dt)?;
                if lo == 0 {
                    return Err(NopError::config("sampling.h_min", h_min, "a gap of at least one step dt"));
                }
                if lo > hi {
                    return Err(NopError::config("sampling.h_min", h_min, format!("h_min ≤ h_max = {h_max}")));
                }
            }
            Sampling::Dropout { base, p } => {
                if !(p.is_finite() && (0.0..1.0).contains(p)) {
                    return Err(NopError::config("sampling.p", p, "a probability in [0, 1)"));
                }
                if matches!(**base, Sampling::Dropout { .. }) {
                    return Err(NopError::config("sampling.base", "dropout", "a uniform, bounded or explicit schedule"));
                }
                base.validate(dt)?;
            }
            Sampling::At { times } => {
                let mut last: Option<usize> = None;
                for t in times {
                    let k = whole_steps("sampling.times", *t, dt)?;
                    if last.is_some_and(|l| k <= l) {
                        return Err(NopError::config("sampling.times", t, "strictly increasing times"));
                    }
                    last = Some(k);
                }
            }
        }
        Ok(())
    }

    /// The largest gap the schedule can produce without dropouts, s (None for explicit lists).
    pub fn max_gap(&self) -> Option<f64> {
        match self {
            Sampling::Uniform { h } => Some(*h),
            Sampling::Bounded { h_max, .. } => Some(*h_max),
            Sampling::Dropout { base, .. } => base.max_gap(),
            Sampling::At { .. } => None,
        }
    }

    /// Draw the schedule over `steps` steps of `dt` (validated first).
    pub fn draw(&self, dt: f64, steps: usize, rng: &mut ChaCha8Rng) -> Result<Schedule> {
        let mut s = Schedule::default();
        self.draw_into(dt, steps, rng, &mut s)?;
        Ok(s)
    }

    /// [`draw`](Self::draw) into `s`, reusing its vectors: the same draws and
    /// steps; nothing is allocated once their capacity holds the schedule
    /// (an environment's reset, `sim::vec_env`).
    pub fn draw_into(&self, dt: f64, steps: usize, rng: &mut ChaCha8Rng, s: &mut Schedule) -> Result<()> {
        self.validate(dt)?;
        s.sample_steps.clear();
        s.dropped_steps.clear();
        match self {
            Sampling::Uniform { h } => {
                let gap = (h / dt).round() as usize;
                s.sample_steps.extend((0..steps).step_by(gap));
            }
            Sampling::Bounded { h_min, h_max } => {
                let (lo, hi) = ((h_min / dt).round() as usize, (h_max / dt).round() as usize);
                let mut k = 0;
                while k < steps {
                    s.sample_steps.push(k);
                    k += rng.random_range(lo..=hi);
                }
            }
            Sampling::Dropout { base, p } => {
                // The base schedule first (all its draws), then one draw per sample after the first, in order.
                base.draw_into(dt, steps, rng, s)?;
                let mut kept = 0;
                for i in 0..s.sample_steps.len() {
                    let k = s.sample_steps[i];
                    if i > 0 && rng.random::<f64>() < *p {
                        s.dropped_steps.push(k);
                    } else {
                        s.sample_steps[kept] = k;
                        kept += 1;
                    }
                }
                s.sample_steps.truncate(kept);
            }
            Sampling::At { times } => {
                s.sample_steps.push(0);
                for t in times {
                    let k = (t / dt).round() as usize;
                    if k > 0 && k < steps {
                        s.sample_steps.push(k);
                    }
                }
            }
        }
        Ok(())
    }

    /// The most samples and dropped steps a schedule over `steps` steps of `dt` can hold
    /// (capacity that makes [`draw_into`](Self::draw_into) allocation-free).
    pub fn max_samples(&self, dt: f64, steps: usize) -> usize {
        match self {
            Sampling::Uniform { h } => steps.div_ceil(((h / dt).round() as usize).max(1)),
            Sampling::Bounded { h_min, .. } => steps.div_ceil(((h_min / dt).round() as usize).max(1)),
            Sampling::Dropout { base, .. } => base.max_samples(dt, steps),
            Sampling::At { times } => times.len() + 1,
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::sim::rng::{stream_rng, Stream};

    fn rng() -> ChaCha8Rng {
        stream_rng(3, 0, Stream::Sampling)
    }

    #[test]
    fn bounded_gaps_respect_their_bounds_and_cover_the_range() {
        let s = Sampling::Bounded { h_min: 0.02, h_max: 0.1 }.draw(0.001, 200_000, &mut rng()).unwrap();
        let gaps: Vec<usize> = s.sample_steps.windows(2).map(|w| w[1] - w[0]).collect();
        assert_eq!(s.sample_steps[0], 0);
        assert!(gaps.iter().all(|&g| (20..=100).contains(&g)));
        assert_eq!(*gaps.iter().min().unwrap(), 20);
        assert_eq!(*gaps.iter().max().unwrap(), 100);
        let mean = gaps.iter().sum::<usize>() as f64 / gaps.len() as f64;
        assert!((mean - 60.0).abs() < 1.0, "mean gap {mean}");
    }

    #[test]
    fn uniform_and_explicit() {
        let s = Sampling::Uniform { h: 0.05 }.draw(0.001, 200, &mut rng()).unwrap();
        assert_eq!(s.sample_steps, [0, 50, 100, 150]);
        let s = Sampling::At { times: vec![0.01, 0.05, 0.3] }.draw(0.001, 200, &mut rng()).unwrap();
        assert_eq!(s.sample_steps, [0, 10, 50]);
    }

    #[test]
    fn dropouts_lose_about_p_of_the_samples_but_never_the_first() {
        let sampling = Sampling::Dropout { base: Box::new(Sampling::Uniform { h: 0.01 }), p: 0.3 };
        let s = sampling.draw(0.001, 1_000_000, &mut rng()).unwrap();
        assert_eq!(s.sample_steps[0], 0);
        let lost = s.dropped_steps.len() as f64 / (s.dropped_steps.len() + s.sample_steps.len()) as f64;
        assert!((lost - 0.3).abs() < 0.01, "{lost}");
        let mut all: Vec<usize> = s.sample_steps.iter().chain(&s.dropped_steps).copied().collect();
        all.sort();
        assert!(all.windows(2).all(|w| w[1] - w[0] == 10));
    }

    #[test]
    fn draw_into_reuses_a_schedule_and_draws_what_draw_draws() {
        let schedules = [
            Sampling::Uniform { h: 0.05 },
            Sampling::paper(),
            Sampling::Dropout { base: Box::new(Sampling::paper()), p: 0.3 },
            Sampling::At { times: vec![0.01, 0.05, 0.3] },
        ];
        let mut reused = Schedule::default();
        for sampling in &schedules {
            let steps = 5000;
            let fresh = sampling.draw(0.001, steps, &mut rng()).unwrap();
            sampling.draw_into(0.001, steps, &mut rng(), &mut reused).unwrap();
            assert_eq!(fresh, reused, "{sampling:?}");
            assert!(fresh.sample_steps.len() + fresh.dropped_steps.len() <= sampling.max_samples(0.001, steps));
        }
    }

    #[test]
    fn invalid_schedules_name_the_field() {
        let err = |s: Sampling| match s.validate(0.001) {
            Err(NopError::Config { field, .. }) => field,
            other => panic!("{other:?}"),
        };
        assert_eq!(err(Sampling::Uniform { h: 0.0105 }), "sampling.h");
        assert_eq!(err(Sampling::Bounded { h_min: 0.1, h_max: 0.02 }), "sampling.h_min");
        assert_eq!(err(Sampling::Bounded { h_min: f64::NAN, h_max: 0.02 }), "sampling.h_min");
        assert_eq!(err(Sampling::Dropout { base: Box::new(Sampling::Uniform { h: 0.01 }), p: 1.5 }), "sampling.p");
        assert_eq!(err(Sampling::At { times: vec![0.2, 0.1] }), "sampling.times");
        assert_eq!(err(Sampling::Uniform { h: 0.0 }), "sampling.h");
    }
}
