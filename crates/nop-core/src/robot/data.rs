//! The [`Data`] workspace: every buffer the algorithms need, sized once from a
//! [`Model`]. Hot paths write into it and allocate nothing.

use crate::error::{NopError, Result};
use crate::math::lanes::Real;
use crate::math::spatial::{Mat3, Mat6, Vec3, Vec6, WorldInertia};
use crate::robot::model::Model;

/// Scratch space and results for one model. Create one per thread.
/// `Data<Lanes>` ([`crate::math::lanes::Lanes`]) is the workspace of four robots
/// of one model stepped together ([`Data::lanes`]).
#[derive(Clone, Debug)]
pub struct Data<T: Real = f64> {
    pub(crate) rot: Vec<Mat3<T>>,
    pub(crate) pos: Vec<Vec3<T>>,
    pub(crate) s: Vec<Vec6<T>>,
    pub(crate) inertia: Vec<WorldInertia<T>>,
    pub(crate) v: Vec<Vec6<T>>,
    pub(crate) a: Vec<Vec6<T>>,
    pub(crate) f: Vec<Vec6<T>>,
    pub(crate) ia: Vec<Mat6<T>>,
    pub(crate) u: Vec<Vec6<T>>,
    pub(crate) d_inv: Vec<T>,
    pub(crate) uu: Vec<T>,
    pub(crate) c: Vec<Vec6<T>>,
    pub(crate) pbias: Vec<Vec6<T>>,
    pub(crate) iac: Vec<Vec6<T>>,
    pub(crate) composite: Vec<WorldInertia<T>>,
    /// Joint torques from [`rnea`](crate::rnea), [`nonlinear_effects`](crate::nonlinear_effects), [`gravity`](crate::gravity), length nv.
    pub tau: Vec<T>,
    /// Joint accelerations from [`aba`](crate::aba), length nv.
    pub ddq: Vec<T>,
    /// Joint-space mass matrix from [`crba`](crate::crba), nv × nv, row-major, both triangles filled.
    pub mass_matrix: Vec<T>,
    /// Joint-torque regressor from [`joint_torque_regressor`](crate::joint_torque_regressor), nv × 10nb, row-major.
    pub regressor: Vec<T>,
    /// The whole tree's workspace for a model with mimic joints (`None` without).
    pub(crate) mimic: Option<Box<MimicWork>>,
}

/// What the algorithms of a model with mimic joints need besides the reduced
/// results: the tree's own workspace (one body per movable joint, mimic ones
/// included) and the expanded q, q̇, q̈ (length nb), and for forward dynamics
/// the Cholesky factor of the reduced mass matrix and the reduced bias.
#[derive(Clone, Debug)]
pub(crate) struct MimicWork {
    /// Workspace of the tree (nb bodies, nb coordinates).
    pub(crate) tree: Data,
    /// Body positions `G q + o`.
    pub(crate) q: Vec<f64>,
    /// Body velocities `G q̇`.
    pub(crate) v: Vec<f64>,
    /// Body accelerations `G q̈`.
    pub(crate) a: Vec<f64>,
    /// Lower Cholesky factor of `Gᵀ M G` (nv × nv, row-major).
    pub(crate) cholesky: Vec<f64>,
    /// `Gᵀ h(q, q̇)`, the reduced bias (nv).
    pub(crate) bias: Vec<f64>,
}

impl Data {
    /// A workspace sized for `model`.
    pub fn new(model: &Model) -> Data {
        if !model.has_mimic() {
            return Data::sized(model.nv(), model.nb());
        }
        let (nv, nb) = (model.nv(), model.nb());
        // The reduced results only; the bodies' buffers are the tree's.
        let mut data = Data::sized(nv, 0);
        data.regressor = vec![0.0; nv * 10 * nb];
        data.mimic = Some(Box::new(MimicWork {
            tree: Data::sized(nb, nb),
            q: vec![0.0; nb],
            v: vec![0.0; nb],
            a: vec![0.0; nb],
            cholesky: vec![0.0; nv * nv],
            bias: vec![0.0; nv],
        }));
        data
    }
}

impl<T: Real> Data<T> {
    /// The workspace of [`crate::aba_lanes`]: four robots of `model` at
    /// once. `ConfigError` for a model with mimic joints (their forward
    /// dynamics is a Cholesky solve, not the tree's ABA).
    pub fn lanes(model: &Model) -> Result<Data<T>> {
        if model.has_mimic() {
            return Err(NopError::config(
                "model",
                &model.name,
                "a model without mimic joints for the batched dynamics (step such a robot one at a time)",
            ));
        }
        Ok(Data::sized(model.nv(), model.nb()))
    }

    /// `nv` coordinates' results and `nb` bodies' buffers (equal without mimic joints).
    fn sized(nv: usize, nb: usize) -> Data<T> {
        let n = nb;
        let zero = T::zero();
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
            d_inv: vec![zero; n],
            uu: vec![zero; n],
            c: vec![Vec6::zeros(); n],
            pbias: vec![Vec6::zeros(); n],
            iac: vec![Vec6::zeros(); n],
            composite: vec![WorldInertia::default(); n],
            tau: vec![zero; nv],
            ddq: vec![zero; nv],
            mass_matrix: vec![zero; nv * nv],
            regressor: vec![zero; nv * 10 * nb],
            mimic: None,
        }
    }
}
