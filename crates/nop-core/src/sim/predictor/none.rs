//! No compensation: the controller sees the latest measurement as it is.

use crate::error::Result;
use crate::sim::delay_line::DelayLine;
use crate::sim::predictor::{Plant, Predictor};

/// The nominal controller on the latest measurement, held between samples,
/// against the reference at the current time: shows what the delay does
/// (any plant; `system::SystemUncompensated` is this type).
#[derive(Clone, Debug, Default)]
pub struct NoPrediction;

impl<P: Plant> Predictor<P> for NoPrediction {
    fn name(&self) -> &str {
        "none"
    }

    fn handles_varying_delay(&self) -> bool {
        true
    }

    fn compensates(&self) -> bool {
        false
    }

    fn predict(&mut self, _: &mut P::Flow<'_>, measurement: &[f64], _: &DelayLine, _: f64, z: &mut [f64]) -> Result<()> {
        z.copy_from_slice(measurement);
        Ok(())
    }

    fn advance(&mut self, _: &mut P::Flow<'_>, _: &mut [f64], _: &[f64], _: usize) -> Result<()> {
        Ok(())
    }
}
