//! The [`Data`] workspace: every buffer the algorithms need, sized once from a
//! [`Model`]. Hot paths write into it and allocate nothing.

use crate::model::Model;
use crate::spatial::{Mat3, Mat6, Vec3, Vec6, WorldInertia};

/// Scratch space and results for one model. Create one per thread.
#[derive(Clone, Debug)]
pub struct Data {
    pub(crate) rot: Vec<Mat3>,
    pub(crate) pos: Vec<Vec3>,
    pub(crate) s: Vec<Vec6>,
    pub(crate) inertia: Vec<WorldInertia>,
    pub(crate) v: Vec<Vec6>,
    pub(crate) a: Vec<Vec6>,
    pub(crate) f: Vec<Vec6>,
    pub(crate) ia: Vec<Mat6>,
    pub(crate) u: Vec<Vec6>,
    pub(crate) d_inv: Vec<f64>,
    pub(crate) uu: Vec<f64>,
    pub(crate) c: Vec<Vec6>,
    pub(crate) pbias: Vec<Vec6>,
    pub(crate) iac: Vec<Vec6>,
    pub(crate) composite: Vec<WorldInertia>,
    /// Joint torques from [`rnea`](crate::rnea), [`nonlinear_effects`](crate::nonlinear_effects), [`gravity`](crate::gravity), length nv.
    pub tau: Vec<f64>,
    /// Joint accelerations from [`aba`](crate::aba), length nv.
    pub ddq: Vec<f64>,
    /// Joint-space mass matrix from [`crba`](crate::crba), nv × nv, row-major, both triangles filled.
    pub mass_matrix: Vec<f64>,
    /// Joint-torque regressor from [`joint_torque_regressor`](crate::joint_torque_regressor), nv × 10nv, row-major.
    pub regressor: Vec<f64>,
}

impl Data {
    /// A workspace sized for `model`.
    pub fn new(model: &Model) -> Data {
        let n = model.nv();
        Data {
            rot: vec![Mat3::identity(); n],
            pos: vec![Vec3::zeros(); n],
            s: vec![Vec6::zeros(); n],
            inertia: vec![WorldInertia::default(); n],
            v: vec![Vec6::zeros(); n],
            a: vec![Vec6::zeros(); n],
            f: vec![Vec6::zeros(); n],
            ia: vec![Mat6::zeros(); n],
            u: vec![Vec6::zeros(); n],
            d_inv: vec![0.0; n],
            uu: vec![0.0; n],
            c: vec![Vec6::zeros(); n],
            pbias: vec![Vec6::zeros(); n],
            iac: vec![Vec6::zeros(); n],
            composite: vec![WorldInertia::default(); n],
            tau: vec![0.0; n],
            ddq: vec![0.0; n],
            mass_matrix: vec![0.0; n * n],
            regressor: vec![0.0; n * 10 * n],
        }
    }
}
