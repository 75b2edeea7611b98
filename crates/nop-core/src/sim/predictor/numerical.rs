//! The numerical predictor: RK4 over the delay line.

use crate::error::Result;
use crate::sim::delay_line::DelayLine;
use crate::sim::integrator::Dynamics;
use crate::sim::predictor::Predictor;

/// `P_i(0)`: integrate the plant from the measurement under the N inputs in
/// the delay line with the plant's own scheme and step (RK4, zero-order
/// hold), so that an exact measurement gives the exact future state.
/// Cost: N RK4 steps (4N forward-dynamics calls) per prediction.
#[derive(Clone, Debug, Default)]
pub struct NumericalPredictor;

impl Predictor for NumericalPredictor {
    fn name(&self) -> &str {
        "numerical"
    }

    fn predict(&mut self, dynamics: &mut Dynamics, measurement: &[f64], history: &DelayLine, _: f64, z: &mut [f64]) -> Result<()> {
        z.copy_from_slice(measurement);
        for i in 0..history.len() {
            dynamics.rk4_step(z, history.get(i));
        }
        Ok(())
    }
}
