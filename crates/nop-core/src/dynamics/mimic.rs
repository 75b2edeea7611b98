//! The algorithms of a model with mimic joints, on its independent coordinates.
//!
//! With `q = G q_r + o` (G: nb × nv, one non-zero per row, the body's
//! multiplier in its coordinate's column; o the offsets), `q̇ = G q̇_r` and
//! `q̈ = G q̈_r`, because G is constant. The principle of virtual work gives
//! the reduced dynamics `τ_r = Gᵀ τ(q, q̇, q̈)`, `M_r = Gᵀ M(q) G`,
//! `h_r = Gᵀ h(q, q̇)`, and forward dynamics `q̈_r = M_r⁻¹ (τ_r − h_r)` (the
//! tree's ABA would solve the unconstrained tree). Each function expands into
//! the tree's workspace in `data`, runs the tree's algorithm there and
//! reduces into `data`'s results; nothing allocates.

use crate::data::{Data, MimicWork};
use crate::dynamics::cholesky::{cholesky_in_place, cholesky_solve};
use crate::dynamics::crba::crba_tree;
use crate::dynamics::rnea::rnea_tree;
use crate::model::Model;

/// The tree's workspace, with q (and q̇, q̈ when given) expanded to the bodies.
pub(crate) fn expand<'d>(model: &Model, data: &'d mut Data, q: &[f64], v: Option<&[f64]>, a: Option<&[f64]>) -> &'d mut MimicWork {
    let w = data.mimic.as_deref_mut().expect("a Data made by Data::new for this model (with mimic joints)");
    for (x, c) in w.q.iter_mut().zip(&model.body_coordinates) {
        *x = c.multiplier * q[c.coordinate] + c.offset;
    }
    for (given, out) in [(v, &mut w.v), (a, &mut w.a)] {
        if let Some(given) = given {
            for (x, c) in out.iter_mut().zip(&model.body_coordinates) {
                *x = c.multiplier * given[c.coordinate];
            }
        }
    }
    w
}

/// `out = Gᵀ full` (out of length nv).
fn reduce(model: &Model, full: &[f64], out: &mut [f64]) {
    out.fill(0.0);
    for (c, &x) in model.body_coordinates.iter().zip(full) {
        out[c.coordinate] += c.multiplier * x;
    }
}

/// `out = Gᵀ full G` (full nb × nb, out nv × nv, row-major), exactly symmetric.
fn reduce_matrix(model: &Model, full: &[f64], out: &mut [f64]) {
    let (nb, nv) = (model.nb(), model.nv());
    out.fill(0.0);
    for (i, ci) in model.body_coordinates.iter().enumerate() {
        for (j, cj) in model.body_coordinates.iter().enumerate() {
            if ci.coordinate >= cj.coordinate {
                out[ci.coordinate * nv + cj.coordinate] += ci.multiplier * cj.multiplier * full[i * nb + j];
            }
        }
    }
    for k in 0..nv {
        for l in 0..k {
            out[l * nv + k] = out[k * nv + l];
        }
    }
}

/// τ_r = Gᵀ rnea(G q_r + o, G q̇_r, G q̈_r) into `data.tau` (q̇, q̈ = 0 when `None`).
#[cold]
#[inline(never)]
pub(crate) fn rnea(model: &Model, data: &mut Data, q: &[f64], v: Option<&[f64]>, a: Option<&[f64]>) {
    let w = expand(model, data, q, v, a);
    rnea_tree(model, &mut w.tree, &w.q, v.map(|_| &w.v[..]), a.map(|_| &w.a[..]));
    let Data { tau, mimic, .. } = data;
    reduce(model, &mimic.as_deref().expect("expanded").tree.tau, tau);
}

/// M_r = Gᵀ M(G q_r + o) G into `data.mass_matrix`.
#[cold]
#[inline(never)]
pub(crate) fn crba(model: &Model, data: &mut Data, q: &[f64]) {
    let w = expand(model, data, q, None, None);
    crba_tree(model, &mut w.tree, &w.q);
    let Data { mass_matrix, mimic, .. } = data;
    reduce_matrix(model, &mimic.as_deref().expect("expanded").tree.mass_matrix, mass_matrix);
}

/// The τ-independent part of forward dynamics at (q_r, q̇_r): the Cholesky
/// factor of M_r and the bias h_r, kept in the tree's workspace.
#[cold]
#[inline(never)]
pub(crate) fn aba_factor(model: &Model, data: &mut Data, q: &[f64], v: &[f64]) {
    let nv = model.nv();
    let w = expand(model, data, q, Some(v), None);
    crba_tree(model, &mut w.tree, &w.q);
    reduce_matrix(model, &w.tree.mass_matrix, &mut w.cholesky);
    rnea_tree(model, &mut w.tree, &w.q, Some(&w.v), None);
    reduce(model, &w.tree.tau, &mut w.bias);
    // M_r = L Lᵀ in place. A pivot that is not positive leaves NaN, which the integrators
    // report as a divergence.
    if cholesky_in_place(&mut w.cholesky, nv).is_err() {
        w.cholesky.fill(f64::NAN);
    }
}

/// q̈_r = M_r⁻¹ (τ_r − h_r) into `data.ddq`, after [`aba_factor`].
#[cold]
#[inline(never)]
pub(crate) fn aba_solve(model: &Model, data: &mut Data, tau: &[f64]) {
    let nv = model.nv();
    let Data { ddq, mimic, .. } = data;
    let w = mimic.as_deref().expect("a Data made by Data::new for this model (with mimic joints)");
    for i in 0..nv {
        ddq[i] = tau[i] - w.bias[i];
    }
    cholesky_solve(&w.cholesky, nv, ddq);
}
