//! Composite-rigid-body joint-space mass matrix.

use crate::dynamics::kinematics::update_frames;
use crate::dynamics::mimic;
use crate::error::{check_len, Result};
use crate::robot::data::Data;
use crate::robot::model::{Model, WORLD};

/// Joint-space mass matrix `M(q)` (symmetric positive definite), so that the
/// kinetic energy is `½ q̇ᵀ M q̇`.
///
/// Composite-rigid-body algorithm in the world frame: composite inertias
/// `I^c_i = I_i + Σ_{children} I^c_j` (a plain sum, all at the world origin);
/// `F_i = I^c_i S_i`; `M_ij = M_ji = S_jᵀ F_i` for i and each ancestor j.
///
/// Arguments: `q` of length nv. Returns `data.mass_matrix` (nv × nv, row-major,
/// both triangles filled).
pub fn crba<'d>(model: &Model, data: &'d mut Data, q: &[f64]) -> Result<&'d [f64]> {
    check_len("q", q.len(), model.nv())?;
    if model.has_mimic() {
        crba_mimic(model, data, q);
    } else {
        crba_tree(model, data, q);
    }
    Ok(&data.mass_matrix)
}

/// CRBA on the tree: one coordinate per body (`q` of length nb, `data.mass_matrix` nb × nb).
#[inline(always)]
pub(crate) fn crba_tree(model: &Model, data: &mut Data, q: &[f64]) {
    let n = model.nb();
    update_frames(model, data, q);
    data.composite.copy_from_slice(&data.inertia);
    for i in (0..n).rev() {
        let p = model.parent[i];
        if p != WORLD {
            let c = data.composite[i];
            data.composite[p].add(&c);
        }
    }
    // Entries of bodies on different branches stay zero.
    data.mass_matrix.fill(0.0);
    for i in 0..n {
        let f = data.composite[i].apply(&data.s[i]);
        data.mass_matrix[i * n + i] = data.s[i].dot(&f);
        let mut j = model.parent[i];
        while j != WORLD {
            let mij = data.s[j].dot(&f);
            data.mass_matrix[i * n + j] = mij;
            data.mass_matrix[j * n + i] = mij;
            j = model.parent[j];
        }
    }
}

/// M_r = Gᵀ M(G q_r + o) G into `data.mass_matrix`.
#[cold]
#[inline(never)]
fn crba_mimic(model: &Model, data: &mut Data, q: &[f64]) {
    let w = mimic::expand(model, data, q, None, None);
    crba_tree(model, &mut w.tree, &w.q);
    let Data { mass_matrix, mimic, .. } = data;
    mimic::reduce_matrix(model, &mimic.as_deref().expect("expanded").tree.mass_matrix, mass_matrix);
}
