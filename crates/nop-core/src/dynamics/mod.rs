//! Rigid-body dynamics algorithms: one file and one free function each.

pub mod aba;
pub(crate) mod cholesky;
pub mod crba;
pub mod energy;
pub mod gravity;
pub(crate) mod kinematics;
pub(crate) mod mimic;
pub mod nonlinear_effects;
pub mod regressor;
pub mod rnea;
