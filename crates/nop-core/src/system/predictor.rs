//! The generic loop's predictor names, kept for code written before the two
//! predictor traits became one: every predictor of [`crate::sim::predictor`]
//! is generic over its plant ([`crate::sim::predictor::Plant`]: the robot's
//! `Model` or any [`crate::system::System`]), so these are the same items.

/// The one predictor trait, [`crate::sim::Predictor`]; `dyn SystemPredictor<S>` is `dyn Predictor<S>`.
pub use crate::sim::predictor::Predictor as SystemPredictor;

/// `P_i(0)` of any system: the robot's [`crate::sim::NumericalPredictor`]
/// (one type, one body: [`crate::sim::predictor::integrate_line`]).
pub type SystemNumerical = crate::sim::NumericalPredictor;

/// No compensation: [`crate::sim::NoPrediction`].
pub use crate::sim::predictor::NoPrediction as SystemUncompensated;

/// Case 2 for any system: [`crate::sim::Case2Predictor`] (its card is checked against the system).
pub use crate::sim::predictor::Case2Predictor as SystemCase2;
