//! Predictors of the generic loop: the exact (or coarse) numerical predictor,
//! no compensation, and the neural Case 2 operator, for any [`System`].

use crate::error::Result;
use crate::neural::Operator;
use crate::sim::delay_line::DelayLine;
use crate::sim::predictor::input_moments;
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

/// `P_i(0)`: RK4 from the measurement over the inputs in the delay line.
/// With `steps = 1` the plant's own step and scheme: exact for exact
/// measurements, under a constant or a time-varying delay. With `steps = k`
/// RK4 steps of k·dt fed by the held inputs' moments, as
/// [`crate::sim::NumericalPredictor`] does for the robot.
#[derive(Clone, Debug)]
pub struct SystemNumerical {
    steps: usize,
    u_start: Vec<f64>,
    u_mid: Vec<f64>,
    u_end: Vec<f64>,
}

impl SystemNumerical {
    /// RK4 steps of `steps` plant steps (1: exact).
    pub fn with_steps(steps: usize) -> Self {
        SystemNumerical { steps: steps.max(1), u_start: vec![], u_mid: vec![], u_end: vec![] }
    }

    /// The step of `config.predictor_step`.
    pub fn from_config(config: &SimConfig) -> Self {
        SystemNumerical::with_steps(config.predictor_step_steps())
    }
}

impl<S: System> SystemPredictor<S> for SystemNumerical {
    fn name(&self) -> &str {
        "numerical"
    }

    fn handles_varying_delay(&self) -> bool {
        true
    }

    fn prepare(&mut self, system: &S, _: &SimConfig) -> Result<()> {
        for buf in [&mut self.u_start, &mut self.u_mid, &mut self.u_end] {
            buf.resize(system.input_dim(), 0.0);
        }
        Ok(())
    }

    fn predict(&mut self, flow: &mut Flow<S>, measurement: &[f64], history: &DelayLine, _: f64, z: &mut [f64]) -> Result<()> {
        z.copy_from_slice(measurement);
        if self.steps == 1 {
            for i in 0..history.len() {
                flow.rk4_step(z, history.get(i));
            }
            return Ok(());
        }
        let (n, m) = (history.len(), self.u_start.len());
        let mut start = 0;
        while start < n {
            let end = (start + self.steps).min(n);
            input_moments(history, start as f64, end as f64, &mut self.u_start, &mut self.u_mid, &mut self.u_end);
            for j in 0..m {
                let (m0, m1, m2) = (self.u_start[j], self.u_mid[j], self.u_end[j]);
                self.u_start[j] = 6.0 * m0 - 18.0 * m1 + 12.0 * m2;
                self.u_mid[j] = 6.0 * (m1 - m2);
                self.u_end[j] = 12.0 * m2 - 6.0 * m1;
            }
            let h = (end - start) as f64 * flow.dt;
            flow.rk4_step_staged(z, h, &self.u_start, &self.u_mid, &self.u_end);
            start = end;
        }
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
