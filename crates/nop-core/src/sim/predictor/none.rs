//! No compensation: the controller sees the latest measurement as it is.

use crate::error::Result;
use crate::sim::delay_line::DelayLine;
use crate::sim::integrator::Dynamics;
use crate::sim::predictor::Predictor;

/// The nominal controller on the latest measurement, held between samples,
/// against the reference at the current time: shows what the delay does.
#[derive(Clone, Debug, Default)]
pub struct NoPrediction;

impl Predictor for NoPrediction {
    fn name(&self) -> &str {
        "none"
    }

    fn handles_varying_delay(&self) -> bool {
        true
    }

    fn compensates(&self) -> bool {
        false
    }

    fn predict(&mut self, _: &mut Dynamics, measurement: &[f64], _: &DelayLine, _: f64, z: &mut [f64]) -> Result<()> {
        z.copy_from_slice(measurement);
        Ok(())
    }

    fn advance(&mut self, _: &mut Dynamics, _: &mut [f64], _: &[f64], _: usize) -> Result<()> {
        Ok(())
    }
}
