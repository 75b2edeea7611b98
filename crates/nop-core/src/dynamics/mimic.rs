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

use crate::robot::data::{Data, MimicWork};
use crate::robot::model::Model;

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
pub(crate) fn reduce(model: &Model, full: &[f64], out: &mut [f64]) {
    out.fill(0.0);
    for (c, &x) in model.body_coordinates.iter().zip(full) {
        out[c.coordinate] += c.multiplier * x;
    }
}

/// `out = Gᵀ full G` (full nb × nb, out nv × nv, row-major), exactly symmetric.
pub(crate) fn reduce_matrix(model: &Model, full: &[f64], out: &mut [f64]) {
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
