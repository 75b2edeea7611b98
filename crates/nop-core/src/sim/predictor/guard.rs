//! A guard for deploying a neural predictor: each of its predictions is
//! checked against a cheap classical one, and the exact numerical predictor
//! replaces it when they disagree.

use crate::error::Result;
use crate::neural::Envelope;
use crate::robot::model::Model;
use crate::sim::config::SimConfig;
use crate::sim::delay_line::DelayLine;
use crate::sim::integrator::Integrate;
use crate::sim::predictor::{NumericalPredictor, Plant, Predictor};
use crate::sim::reference::Reference;

/// `inner` (a neural predictor) at every sample, checked against the coarse
/// numerical predictor with RK4 steps of `guard_step` (4 steps, 16
/// forward-dynamics calls at the paper's D = 0.2 s and 50 ms). The
/// disagreement is the max norm `max_i |Ẑ_i − Ẑ^coarse_i|` over q (rad) and
/// q̇ (rad/s). Above `guard_threshold` the sample's Ẑ is the exact numerical
/// predictor's, and until the next sample Ẑ follows the RK4 flow (a Case 1
/// horizon from a rejected sample is not read). Otherwise Ẑ and the steps
/// after it are exactly `inner`'s: a run without fallbacks is bit-identical
/// to the unguarded one (the check only reads the measurement and the delay
/// line, and the coarse prediction goes to a buffer of its own).
///
/// The model card's envelope (reference amplitude and frequency the operator
/// was trained for), when it has one, is compared with the run's sinusoid in
/// [`prepare`](Predictor::prepare) and reported in the notes; the decision
/// itself is the disagreement alone.
///
/// `P` is the plant (the robot by default; any system, whose disagreement is
/// the max norm over its state components).
pub struct GuardedPredictor<P: Plant = Model> {
    inner: Box<dyn Predictor<P> + Send>,
    name: String,
    check: NumericalPredictor,
    exact: NumericalPredictor,
    threshold: f64,
    envelope: Option<Envelope>,
    /// The reference as the envelope sees it: (amplitude, frequency) of a sinusoid.
    outside: Option<(f64, f64)>,
    coarse: Vec<f64>,
    rejected: bool,
    samples: usize,
    fallbacks: usize,
    distances: Vec<f64>,
}

impl<P: Plant> std::fmt::Debug for GuardedPredictor<P> {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("GuardedPredictor")
            .field("name", &self.name)
            .field("threshold", &self.threshold)
            .field("check_steps", &self.check.steps())
            .field("samples", &self.samples)
            .field("fallbacks", &self.fallbacks)
            .finish()
    }
}

impl<P: Plant> GuardedPredictor<P> {
    /// Guard `inner` with the check step and threshold of `config`
    /// (`guard_step`, `guard_threshold`); `envelope` is the model card's.
    pub fn new(inner: Box<dyn Predictor<P> + Send>, config: &SimConfig, envelope: Option<Envelope>) -> Self {
        GuardedPredictor {
            name: format!("{}+guard", inner.name()),
            inner,
            check: NumericalPredictor::with_steps(config.guard_step_steps()),
            exact: NumericalPredictor::exact(),
            threshold: config.guard_threshold,
            envelope,
            outside: None,
            coarse: Vec::new(),
            rejected: false,
            samples: 0,
            fallbacks: 0,
            distances: Vec::new(),
        }
    }

    /// Samples seen.
    pub fn samples(&self) -> usize {
        self.samples
    }

    /// Samples at which the exact numerical predictor replaced the neural one.
    pub fn fallbacks(&self) -> usize {
        self.fallbacks
    }

    /// The disagreement at every sample, in order (rad, rad/s).
    pub fn distances(&self) -> &[f64] {
        &self.distances
    }
}

/// The max norm of `a − b`; NaN (a non-finite neural output) counts as infinite.
fn disagreement(a: &[f64], b: &[f64]) -> f64 {
    a.iter().zip(b).map(|(x, y)| (x - y).abs()).fold(0.0, |m: f64, d| if d.is_nan() { f64::INFINITY } else { m.max(d) })
}

impl<P: Plant> Predictor<P> for GuardedPredictor<P> {
    fn name(&self) -> &str {
        &self.name
    }

    fn prepare(&mut self, plant: &P, config: &SimConfig, reference: Option<&Reference>) -> Result<()> {
        self.inner.prepare(plant, config, reference)?;
        self.check = NumericalPredictor::with_steps(config.guard_step_steps());
        self.threshold = config.guard_threshold;
        Predictor::<P>::prepare(&mut self.check, plant, config, reference)?;
        Predictor::<P>::prepare(&mut self.exact, plant, config, reference)?;
        self.coarse = vec![0.0; plant.state_len()];
        self.rejected = false;
        self.samples = 0;
        self.fallbacks = 0;
        self.distances = Vec::with_capacity(config.steps().min(1 << 20));
        self.outside = match (&self.envelope, reference) {
            (Some(e), Some(Reference::Sinusoid { amplitude, frequency, .. })) if !e.contains(*amplitude, *frequency) => {
                Some((*amplitude, *frequency))
            }
            _ => None,
        };
        Ok(())
    }

    fn predict(&mut self, dynamics: &mut P::Flow<'_>, measurement: &[f64], history: &DelayLine, t: f64, z: &mut [f64]) -> Result<()> {
        self.samples += 1;
        let neural = self.inner.predict(dynamics, measurement, history, t, z);
        self.check.predict(dynamics, measurement, history, t, &mut self.coarse)?;
        // An operator that fails on this input is a disagreement too.
        let distance = if neural.is_ok() { disagreement(z, &self.coarse) } else { f64::INFINITY };
        self.distances.push(distance);
        self.rejected = distance > self.threshold;
        if self.rejected {
            self.fallbacks += 1;
            self.exact.predict(dynamics, measurement, history, t, z)?;
        }
        Ok(())
    }

    fn advance(&mut self, dynamics: &mut P::Flow<'_>, z: &mut [f64], u: &[f64], since: usize) -> Result<()> {
        if self.rejected {
            dynamics.rk4_step(z, u);
            Ok(())
        } else {
            self.inner.advance(dynamics, z, u, since)
        }
    }

    fn reference_lookahead_steps(&self) -> usize {
        self.inner.reference_lookahead_steps()
    }

    fn notes(&self) -> Vec<String> {
        let mut notes = self.inner.notes();
        let largest = self.distances.iter().copied().fold(0.0, f64::max);
        notes.push(format!(
            "guard: the exact numerical predictor replaced {} at {} of {} samples (disagreement with the {}-plant-step coarse check above {}; largest {:.3e})",
            self.inner.name(),
            self.fallbacks,
            self.samples,
            self.check.steps(),
            self.threshold,
            largest
        ));
        if let (Some((a, w)), Some(e)) = (self.outside, &self.envelope) {
            notes.push(format!(
                "guard: the reference (A = {a} rad, ω = {w} rad/s) is outside the model card's envelope (A in [{}, {}] rad, ω in [{}, {}] rad/s)",
                e.amplitude[0], e.amplitude[1], e.frequency[0], e.frequency[1]
            ));
        }
        notes
    }

    fn stats(&self) -> Vec<(&'static str, f64)> {
        let largest = self.distances.iter().copied().fold(0.0, f64::max);
        vec![
            ("guard_samples", self.samples as f64),
            ("guard_fallbacks", self.fallbacks as f64),
            ("guard_threshold", self.threshold),
            ("guard_check_steps", self.check.steps() as f64),
            ("guard_max_disagreement", largest),
            ("guard_outside_envelope", if self.outside.is_some() { 1.0 } else { 0.0 }),
        ]
    }

    fn series(&self) -> Vec<(&'static str, &[f64])> {
        vec![("guard_disagreement", &self.distances)]
    }
}
