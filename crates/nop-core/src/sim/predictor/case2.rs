//! Case 2: the neural predictor P̂ at each sample, then the numerical flow.

use crate::error::{NopError, Result};
use crate::neural::Operator;
use crate::sim::config::SimConfig;
use crate::sim::delay::pad_history;
use crate::sim::delay_line::DelayLine;
use crate::sim::integrator::Integrate;
use crate::sim::predictor::{fill_history, Plant, Predictor};
use crate::sim::reference::Reference;

/// `Ẑ(T_i) = P̂(X(T_i), U[T_i − D, T_i))` at every sample (any schedule:
/// uniform, bounded, with dropouts); between samples Ẑ follows the RK4 flow
/// under the commanded input, as for the numerical predictor. Cost per
/// sample: one operator evaluation, independent of the delay's step count
/// except through the input size. Any plant whose model card it fits: a
/// robot's, or a system's (`system::SystemCase2` is this type).
///
/// A delay-input P̂ (card field `delay_input`) follows a time-varying delay:
/// at each sample it gets the delay line padded to its N_max rows
/// ([`pad_history`]) and the horizon L·dt, the line's length in seconds.
#[derive(Debug)]
pub struct Case2Predictor {
    operator: Operator,
    /// The simulation's dt (set in `prepare`), for the horizon L·dt.
    dt: f64,
}

impl Case2Predictor {
    /// Wrap a loaded case-2 operator (its card is checked in `prepare`).
    pub fn new(operator: Operator) -> Self {
        Case2Predictor { operator, dt: 0.0 }
    }

    /// The operator.
    pub fn operator(&self) -> &Operator {
        &self.operator
    }

    /// The trait's `predict`, generic over the flow (the robot's `Dynamics`, a
    /// system's `Flow`), so a concrete predictor needs no plant named.
    pub fn predict<F: Integrate>(&mut self, _: &mut F, measurement: &[f64], history: &DelayLine, _: f64, z: &mut [f64]) -> Result<()> {
        if self.operator.card.takes_delay() {
            let delay = history.len() as f64 * self.dt;
            return self.operator.predict_with_delay(
                measurement,
                &mut |buf| {
                    pad_history(history, buf, |x| x as f32);
                },
                delay,
                z,
            );
        }
        self.operator.predict(measurement, &mut |buf| fill_history(history, buf), z)
    }
}

impl<P: Plant> Predictor<P> for Case2Predictor {
    fn name(&self) -> &str {
        "case2"
    }

    fn prepare(&mut self, plant: &P, config: &SimConfig, _: Option<&Reference>) -> Result<()> {
        if self.operator.card.is_residual() {
            return Err(NopError::config(
                "predictor",
                "\"case2\"",
                format!(
                    "\"residual\" for {}: it is a residual operator (a correction to a coarse numerical predictor)",
                    self.operator.path().display()
                ),
            ));
        }
        self.dt = config.dt;
        plant.check_card(&self.operator.card, config, 2)
    }

    #[inline]
    fn predict(&mut self, flow: &mut P::Flow<'_>, measurement: &[f64], history: &DelayLine, t: f64, z: &mut [f64]) -> Result<()> {
        Case2Predictor::predict(self, flow, measurement, history, t, z)
    }

    fn handles_varying_delay(&self) -> bool {
        self.operator.card.takes_delay()
    }

    fn notes(&self) -> Vec<String> {
        vec![format!("P̂ from {} ({})", self.operator.path().display(), self.operator.describe_engine())]
    }
}
