//! Case 1: the neural operator M̂ gives the predicted trajectory over the
//! horizon h at each sample; between samples the controller reads it.

use crate::error::{NopError, Result};
use crate::neural::Operator;
use crate::sim::config::SimConfig;
use crate::sim::delay_line::DelayLine;
use crate::sim::integrator::Integrate;
use crate::sim::predictor::{fill_history, Plant, Predictor};
use crate::sim::reference::Reference;

/// At a sample T_i, `M̂(X(T_i), U[T_i − D, T_i), X_d[T_i + D, T_i + D + h])`
/// gives Ẑ(T_i + s·dt) for s = 0 … H (H = h/dt). Step s after the sample
/// reads point s. When no sample arrives within h (late or lost
/// measurements), Ẑ continues from the last point with the RK4 flow under the
/// commanded input; the result's notes count these fallbacks. A robot's only
/// (the robot loop, or `system::RigidBody`): another system is refused in
/// `prepare` with a `Config` error saying why.
#[derive(Debug)]
pub struct Case1Predictor {
    operator: Operator,
    reference: Option<Reference>,
    delay: f64,
    dt: f64,
    points: usize,
    desired: Vec<f64>,
    trajectory: Vec<f64>,
    samples: usize,
    fallbacks: usize,
    fallback_steps: usize,
}

impl Case1Predictor {
    /// Wrap a loaded case-1 operator (its card is checked in `prepare`).
    pub fn new(operator: Operator) -> Self {
        let (points, nv) = (operator.card.horizon_points, operator.card.nv);
        Case1Predictor {
            desired: vec![0.0; points * 3 * nv],
            trajectory: vec![0.0; points * 2 * nv],
            operator,
            reference: None,
            delay: 0.0,
            dt: 0.0,
            points,
            samples: 0,
            fallbacks: 0,
            fallback_steps: 0,
        }
    }

    /// The operator.
    pub fn operator(&self) -> &Operator {
        &self.operator
    }

    /// Samples after which the horizon ran out before the next one.
    pub fn fallbacks(&self) -> usize {
        self.fallbacks
    }

    /// The trait's `predict`, generic over the flow (the robot's `Dynamics`, a
    /// system's `Flow`): a concrete predictor is called without naming its plant.
    pub fn predict<F: Integrate>(&mut self, _: &mut F, measurement: &[f64], history: &DelayLine, t: f64, z: &mut [f64]) -> Result<()> {
        let reference = self.reference.as_ref().ok_or_else(|| {
            NopError::config("predictor", "case1", "prepare() before predict(): the closed loop calls it with the reference")
        })?;
        let n = self.operator.card.nv;
        reference.fill_rows(t + self.delay, self.dt, &mut self.desired);
        self.operator.trajectory(measurement, &mut |buf| fill_history(history, buf), &self.desired, &mut self.trajectory)?;
        z.copy_from_slice(&self.trajectory[..2 * n]);
        self.samples += 1;
        Ok(())
    }
}

impl<P: Plant> Predictor<P> for Case1Predictor {
    fn name(&self) -> &str {
        "case1"
    }

    fn prepare(&mut self, plant: &P, config: &SimConfig, reference: Option<&Reference>) -> Result<()> {
        if plant.robot().is_none() {
            return Err(NopError::config(
                "predictor",
                "\"case1\"",
                format!(
                    "a robot for \"case1\": M̂ reads the joint reference (q_d, q̇_d, q̈_d) over its horizon and returns joint trajectories, and '{}' is not a robot (use \"case2\", \"residual\" or a classical predictor)",
                    plant.plant_name()
                ),
            ));
        }
        plant.check_card(&self.operator.card, config, 1)?;
        let reference = reference.ok_or_else(|| {
            NopError::config(
                "reference",
                "None",
                "a Reference for \"case1\": M̂ reads the reference over its horizon (setpoints given call by call are not enough)",
            )
        })?;
        self.reference = Some(reference.clone());
        self.delay = config.delay;
        self.dt = config.dt;
        self.samples = 0;
        self.fallbacks = 0;
        self.fallback_steps = 0;
        Ok(())
    }

    #[inline]
    fn predict(&mut self, flow: &mut P::Flow<'_>, measurement: &[f64], history: &DelayLine, t: f64, z: &mut [f64]) -> Result<()> {
        Case1Predictor::predict(self, flow, measurement, history, t, z)
    }

    fn reference_lookahead_steps(&self) -> usize {
        self.points - 1
    }

    fn advance(&mut self, dynamics: &mut P::Flow<'_>, z: &mut [f64], u: &[f64], since: usize) -> Result<()> {
        let w = z.len();
        if since < self.points {
            z.copy_from_slice(&self.trajectory[since * w..(since + 1) * w]);
        } else {
            if since == self.points {
                self.fallbacks += 1;
            }
            self.fallback_steps += 1;
            dynamics.rk4_step(z, u);
        }
        Ok(())
    }

    fn notes(&self) -> Vec<String> {
        let mut notes = vec![format!("M̂ from {} ({})", self.operator.path().display(), self.operator.describe_engine())];
        if self.fallbacks > 0 {
            notes.push(format!(
                "horizon exceeded after {} of {} samples (late or lost measurements): the RK4 flow from the end of the horizon ran for {} steps",
                self.fallbacks, self.samples, self.fallback_steps
            ));
        }
        notes
    }
}
