//! The residual predictor: a coarse numerical predictor, corrected by a network.

use crate::error::{NopError, Result};
use crate::neural::Operator;
use crate::sim::config::SimConfig;
use crate::sim::delay_line::DelayLine;
use crate::sim::integrator::Integrate;
use crate::sim::predictor::{fill_history, NumericalPredictor, Plant, Predictor};
use crate::sim::reference::Reference;

/// `Ẑ(T_i) = P_k(X, U) + R̂(X, U, P_k(X, U))` at every sample, where `P_k` is
/// the [`NumericalPredictor`] at RK4 steps of k plant steps (the operator
/// card's `residual.coarse_step`) and `R̂` a network trained on the error
/// `P(0) − P_k` of that coarse predictor. The sum is formed in float64, so the
/// network's float32 rounding touches only the correction. Between samples Ẑ
/// follows the RK4 flow, as for every P(0) predictor.
///
/// Cost per sample: 4⌈N/k⌉ forward-dynamics calls plus one operator
/// evaluation. The correction is only as good as the training data: outside
/// it, the network can add an error the coarse predictor would not make.
#[derive(Debug)]
pub struct ResidualPredictor {
    base: NumericalPredictor,
    operator: Operator,
    coarse: Vec<f64>,
    correction: Vec<f64>,
}

impl ResidualPredictor {
    /// Wrap a loaded residual operator; its base is the card's coarse step
    /// (a `Model` error if the card is not a residual operator's).
    pub fn new(operator: Operator) -> Result<Self> {
        let steps = operator.card.coarse_steps().ok_or_else(|| {
            NopError::model(
                operator.path(),
                format!("not a residual operator (its card has no 'residual' field; case {})", operator.card.case),
            )
        })?;
        // The card's state size: 2nv for a robot, n for a system.
        let nv2 = operator.card.state_dim;
        Ok(ResidualPredictor { base: NumericalPredictor::with_steps(steps), operator, coarse: vec![0.0; nv2], correction: vec![0.0; nv2] })
    }

    /// The operator.
    pub fn operator(&self) -> &Operator {
        &self.operator
    }

    /// The coarse base predictor.
    pub fn base(&self) -> &NumericalPredictor {
        &self.base
    }

    /// The trait's `predict`, generic over the flow (the robot's `Dynamics`, a
    /// system's `Flow`): a concrete predictor is called without naming its plant.
    pub fn predict<F: Integrate>(&mut self, flow: &mut F, measurement: &[f64], history: &DelayLine, t: f64, z: &mut [f64]) -> Result<()> {
        self.base.predict(flow, measurement, history, t, &mut self.coarse)?;
        self.operator.correct(measurement, &mut |buf| fill_history(history, buf), &self.coarse, &mut self.correction)?;
        for ((z, c), r) in z.iter_mut().zip(&self.coarse).zip(&self.correction) {
            *z = c + r;
        }
        Ok(())
    }
}

impl<P: Plant> Predictor<P> for ResidualPredictor {
    fn name(&self) -> &str {
        "residual"
    }

    fn prepare(&mut self, plant: &P, config: &SimConfig, reference: Option<&Reference>) -> Result<()> {
        plant.check_card(&self.operator.card, config, 2)?;
        Predictor::<P>::prepare(&mut self.base, plant, config, reference)
    }

    #[inline]
    fn predict(&mut self, flow: &mut P::Flow<'_>, measurement: &[f64], history: &DelayLine, t: f64, z: &mut [f64]) -> Result<()> {
        ResidualPredictor::predict(self, flow, measurement, history, t, z)
    }

    fn notes(&self) -> Vec<String> {
        vec![format!(
            "numerical predictor at {}-step RK4 plus the correction of {} ({})",
            self.base.steps(),
            self.operator.path().display(),
            self.operator.describe_engine()
        )]
    }
}
