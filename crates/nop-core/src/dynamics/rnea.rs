//! Recursive Newton–Euler inverse dynamics.

use crate::dynamics::kinematics::update_frames;
use crate::dynamics::mimic;
use crate::error::{check_len, Result};
use crate::math::spatial::{cross_force, cross_motion, join, Vec3, Vec6};
use crate::robot::data::Data;
use crate::robot::model::{Model, WORLD};

/// Inverse dynamics: `τ = M(q) q̈ + C(q, q̇) q̇ + G(q)`.
///
/// World-frame RNEA (Featherstone, ch. 5), bodies in tree order:
/// `v_i = v_λ + S_i q̇_i`, `a_i = a_λ + S_i q̈_i + v_i × S_i q̇_i` with
/// `a_0 = −g` (gravity as a base acceleration), `f_i = I_i a_i + v_i ×* I_i v_i`;
/// then backwards `τ_i = S_iᵀ f_i`, `f_λ += f_i`.
///
/// Arguments: `q`, `v` (q̇), `a` (q̈), each of length nv. Returns `data.tau` (length nv).
/// Joint damping and friction are not included.
pub fn rnea<'d>(model: &Model, data: &'d mut Data, q: &[f64], v: &[f64], a: &[f64]) -> Result<&'d [f64]> {
    let n = model.nv();
    check_len("q", q.len(), n)?;
    check_len("v", v.len(), n)?;
    check_len("a", a.len(), n)?;
    rnea_unchecked(model, data, q, Some(v), Some(a));
    Ok(&data.tau)
}

/// RNEA with `v = 0` and/or `a = 0` when `None`; lengths already checked.
#[inline(always)]
pub(crate) fn rnea_unchecked(model: &Model, data: &mut Data, q: &[f64], v: Option<&[f64]>, a: Option<&[f64]>) {
    if model.has_mimic() {
        return rnea_mimic(model, data, q, v, a);
    }
    rnea_tree(model, data, q, v, a);
}

/// RNEA on the tree: one coordinate per body (`q`, `v`, `a` and `data.tau` of length nb).
#[inline(always)]
pub(crate) fn rnea_tree(model: &Model, data: &mut Data, q: &[f64], v: Option<&[f64]>, a: Option<&[f64]>) {
    let nb = model.nb();
    let (v, a) = (v.map(|v| &v[..nb]), a.map(|a| &a[..nb]));
    update_frames(model, data, q);
    let a0 = join(&Vec3::zeros(), &(-model.gravity));
    for i in 0..model.nb() {
        let p = model.parent[i];
        let (vp, ap) = if p == WORLD { (Vec6::zeros(), a0) } else { (data.v[p], data.a[p]) };
        let s = data.s[i];
        let mut acc = ap;
        if let Some(a) = a {
            acc += s * a[i];
        }
        let inertia = data.inertia[i];
        match v {
            Some(v) => {
                let vj = s * v[i];
                let vel = vp + vj;
                acc += cross_motion(&vel, &vj);
                data.f[i] = inertia.apply(&acc) + cross_force(&vel, &inertia.apply(&vel));
                data.v[i] = vel;
            }
            None => {
                data.f[i] = inertia.apply(&acc);
                data.v[i] = Vec6::zeros();
            }
        }
        data.a[i] = acc;
    }
    for i in (0..model.nb()).rev() {
        let f = data.f[i];
        data.tau[i] = data.s[i].dot(&f);
        let p = model.parent[i];
        if p != WORLD {
            data.f[p] += f;
        }
    }
}

/// τ_r = Gᵀ rnea(G q_r + o, G q̇_r, G q̈_r) into `data.tau` (q̇, q̈ = 0 when `None`).
#[cold]
#[inline(never)]
fn rnea_mimic(model: &Model, data: &mut Data, q: &[f64], v: Option<&[f64]>, a: Option<&[f64]>) {
    let w = mimic::expand(model, data, q, v, a);
    rnea_tree(model, &mut w.tree, &w.q, v.map(|_| &w.v[..]), a.map(|_| &w.a[..]));
    let Data { tau, mimic, .. } = data;
    mimic::reduce(model, &mimic.as_deref().expect("expanded").tree.tau, tau);
}
