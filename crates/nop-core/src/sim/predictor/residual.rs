//! The residual predictor: a coarse numerical predictor, corrected by a network.

use crate::error::{NopError, Result};
use crate::model::Model;
use crate::neural::Operator;
use crate::sim::config::SimConfig;
use crate::sim::delay_line::DelayLine;
use crate::sim::integrator::Dynamics;
use crate::sim::predictor::{fill_history, NumericalPredictor, Predictor};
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
        let nv2 = 2 * operator.card.nv;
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
}

impl Predictor for ResidualPredictor {
    fn name(&self) -> &str {
        "residual"
    }

    fn prepare(&mut self, model: &Model, config: &SimConfig, reference: Option<&Reference>) -> Result<()> {
        self.operator.card.check(model, config, 2)?;
        self.base.prepare(model, config, reference)
    }

    fn predict(&mut self, dynamics: &mut Dynamics, measurement: &[f64], history: &DelayLine, t: f64, z: &mut [f64]) -> Result<()> {
        self.base.predict(dynamics, measurement, history, t, &mut self.coarse)?;
        self.operator.correct(measurement, &mut |buf| fill_history(history, buf), &self.coarse, &mut self.correction)?;
        for ((z, c), r) in z.iter_mut().zip(&self.coarse).zip(&self.correction) {
            *z = c + r;
        }
        Ok(())
    }

    fn notes(&self) -> Vec<String> {
        vec![format!(
            "numerical predictor at {}-step RK4 plus the correction of {} ({} ONNX Runtime thread(s))",
            self.base.steps(),
            self.operator.path().display(),
            self.operator.threads()
        )]
    }
}
