//! The numerical predictor: RK4 over the delay line, at the plant's step or coarser.

use crate::error::Result;
use crate::sim::config::SimConfig;
use crate::sim::delay_line::DelayLine;
use crate::sim::integrator::Integrate;
use crate::sim::predictor::{integrate_line, Plant, Predictor, StageInputs};
use crate::sim::reference::Reference;

/// `P_i(0)`: integrate the plant from the measurement under the N inputs in
/// the delay line with RK4.
///
/// With `steps = 1` (the default, `predictor_step = dt`) it uses the plant's
/// own scheme and step with the inputs held, so that an exact measurement
/// gives the exact future state: N RK4 steps, 4N forward-dynamics calls.
///
/// With `steps = k > 1` it takes ⌈N/k⌉ RK4 steps of H = k·dt (the last one
/// shorter when k does not divide N): 4⌈N/k⌉ calls. The held inputs of a
/// coarse step enter through their first three moments over it,
/// μ_p = (1/H^{p+1}) ∫ (s − t)^p u(s) ds, p = 0, 1, 2 (exact for the held
/// inputs, [`input_moments`](crate::sim::predictor::input_moments)), as the stage inputs that make Simpson's rule
/// inside RK4 reproduce them: ū₁ = 6μ₀ − 18μ₁ + 12μ₂ for k1 (at t),
/// ū₂₃ = 6(μ₁ − μ₂) for k2 and k3 (at t + H/2), ū₄ = 12μ₂ − 6μ₁ for k4
/// (at t + H). A constant input is returned unchanged, a linear one gives its
/// point values. The robot is affine in τ (q̈ = M⁻¹(τ − h)), and these
/// inputs integrate B(s)u(s) exactly whenever B varies at most quadratically
/// over the step, whatever the held inputs. Measured (tests/coarse_predictor.rs):
/// fourth order in H for smooth inputs (3.4–4.3); with the jumps that noisy
/// measurement resets put into the inputs, 2.6–3.9.
#[derive(Clone, Debug)]
pub struct NumericalPredictor {
    steps: usize,
    stage: StageInputs,
}

impl Default for NumericalPredictor {
    fn default() -> Self {
        NumericalPredictor::exact()
    }
}

impl NumericalPredictor {
    /// The exact predictor: the plant's own RK4 step.
    pub fn exact() -> Self {
        NumericalPredictor::with_steps(1)
    }

    /// RK4 steps of `steps` plant steps each (1: exact).
    pub fn with_steps(steps: usize) -> Self {
        NumericalPredictor { steps: steps.max(1), stage: StageInputs::default() }
    }

    /// The step of `config.predictor_step`.
    pub fn from_config(config: &SimConfig) -> Self {
        NumericalPredictor::with_steps(config.predictor_step_steps())
    }

    /// Plant steps per RK4 step.
    pub fn steps(&self) -> usize {
        self.steps
    }

    /// `P_i(0)` into `z` from `measurement` over `history`, with the robot's
    /// [`Dynamics`](crate::sim::Dynamics) or any system's [`crate::system::Flow`]: the one body of the
    /// numerical predictor of both loops.
    #[inline]
    pub fn integrate<F: Integrate>(&mut self, flow: &mut F, measurement: &[f64], history: &DelayLine, z: &mut [f64]) {
        z.copy_from_slice(measurement);
        integrate_line(flow, self.steps, &mut self.stage, history, z);
    }

    /// [`integrate`](Self::integrate) as the trait's `predict`, callable on a
    /// concrete `NumericalPredictor` with any flow (the robot's `Dynamics`, a
    /// system's `Flow`) without naming the plant. Never fails.
    #[inline]
    pub fn predict<F: Integrate>(&mut self, flow: &mut F, measurement: &[f64], history: &DelayLine, t: f64, z: &mut [f64]) -> Result<()> {
        let _ = t;
        self.integrate(flow, measurement, history, z);
        Ok(())
    }
}

impl<P: Plant> Predictor<P> for NumericalPredictor {
    fn name(&self) -> &str {
        "numerical"
    }

    fn handles_varying_delay(&self) -> bool {
        true
    }

    fn prepare(&mut self, plant: &P, _: &SimConfig, _: Option<&Reference>) -> Result<()> {
        self.stage.resize(plant.input_len());
        Ok(())
    }

    #[inline]
    fn predict(&mut self, flow: &mut P::Flow<'_>, measurement: &[f64], history: &DelayLine, _: f64, z: &mut [f64]) -> Result<()> {
        self.integrate(flow, measurement, history, z);
        Ok(())
    }
}
