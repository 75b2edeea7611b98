//! Predictors of the generic loop: the exact (or coarse) numerical predictor,
//! no compensation, and the neural Case 2 operator, for any [`System`].

use crate::error::Result;
use crate::neural::Operator;
use crate::sim::delay_line::DelayLine;
use crate::sim::NumericalPredictor;
use crate::sim::SimConfig;
use crate::system::{Flow, System};

/// What [`crate::system::run_system`] asks of a predictor (the generic twin
/// of [`crate::sim::Predictor`]): Ẑ(T_i) ≈ X(T_i + D) from the measurement
/// and the delay line at a sample, and the flow between samples.
pub trait SystemPredictor<S: System> {
    /// Short name recorded in results.
    fn name(&self) -> &str;

    /// Whether the controller acts on Ẑ against the reference at t + D.
    fn compensates(&self) -> bool {
        true
    }

    /// Whether it follows a time-varying delay (a line whose length varies).
    fn handles_varying_delay(&self) -> bool {
        false
    }

    /// Called once before the first step (neural predictors check their card).
    fn prepare(&mut self, system: &S, config: &SimConfig) -> Result<()> {
        let _ = (system, config);
        Ok(())
    }

    /// Ẑ(T_i) into `z` from `measurement` and the inputs in `history`, oldest first.
    fn predict(&mut self, flow: &mut Flow<S>, measurement: &[f64], history: &DelayLine, t: f64, z: &mut [f64]) -> Result<()>;

    /// Ẑ one step on under the commanded `u` (the RK4 flow by default).
    fn advance(&mut self, flow: &mut Flow<S>, z: &mut [f64], u: &[f64]) -> Result<()> {
        flow.rk4_step(z, u);
        Ok(())
    }

    /// Remarks for the result.
    fn notes(&self) -> Vec<String> {
        Vec::new()
    }
}

/// `P_i(0)` of any system: RK4 from the measurement over the inputs in the
/// delay line, at the plant's own step (exact for exact measurements, under a
/// constant or a time-varying delay) or coarser, fed by the held inputs'
/// moments. It is the robot's [`crate::sim::NumericalPredictor`]: one type,
/// one body ([`crate::sim::predictor::integrate_line`]).
pub type SystemNumerical = NumericalPredictor;

impl<S: System> SystemPredictor<S> for NumericalPredictor {
    fn name(&self) -> &str {
        "numerical"
    }

    fn handles_varying_delay(&self) -> bool {
        true
    }

    fn prepare(&mut self, system: &S, _: &SimConfig) -> Result<()> {
        self.resize(system.input_dim());
        Ok(())
    }

    fn predict(&mut self, flow: &mut Flow<S>, measurement: &[f64], history: &DelayLine, _: f64, z: &mut [f64]) -> Result<()> {
        self.integrate(flow, measurement, history, z);
        Ok(())
    }
}

/// No compensation: the controller acts on the latest measurement, at t.
#[derive(Clone, Debug, Default)]
pub struct SystemUncompensated;

impl<S: System> SystemPredictor<S> for SystemUncompensated {
    fn name(&self) -> &str {
        "none"
    }

    fn compensates(&self) -> bool {
        false
    }

    fn handles_varying_delay(&self) -> bool {
        true
    }

    fn predict(&mut self, _: &mut Flow<S>, measurement: &[f64], _: &DelayLine, _: f64, z: &mut [f64]) -> Result<()> {
        z.copy_from_slice(measurement);
        Ok(())
    }

    fn advance(&mut self, _: &mut Flow<S>, _: &mut [f64], _: &[f64]) -> Result<()> {
        Ok(())
    }
}
/// Case 2 for any system: `Ẑ(T_i) = P̂(X(T_i), U[T_i − D, T_i))` from an
/// exported operator whose card names this system, then the RK4 flow.
#[derive(Debug)]
pub struct SystemCase2 {
    operator: Operator,
}

impl SystemCase2 {
    /// Wrap a loaded case-2 operator (its card is checked in `prepare`).
    pub fn new(operator: Operator) -> Self {
        SystemCase2 { operator }
    }
}

impl<S: System> SystemPredictor<S> for SystemCase2 {
    fn name(&self) -> &str {
        "case2"
    }

    fn prepare(&mut self, system: &S, config: &SimConfig) -> Result<()> {
        self.operator.card.check_system(system, config, 2)
    }

    fn predict(&mut self, _: &mut Flow<S>, measurement: &[f64], history: &DelayLine, _: f64, z: &mut [f64]) -> Result<()> {
        self.operator.predict(measurement, &mut |buf| crate::sim::predictor::fill_history(history, buf), z)
    }

    fn notes(&self) -> Vec<String> {
        vec![format!("P̂ from {} ({} ONNX Runtime thread(s))", self.operator.path().display(), self.operator.threads())]
    }
}
