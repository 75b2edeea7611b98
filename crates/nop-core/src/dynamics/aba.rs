//! Articulated-body forward dynamics.

use crate::dynamics::cholesky::{cholesky_in_place, cholesky_solve};
use crate::dynamics::crba::crba_tree;
use crate::dynamics::kinematics::update_frames;
use crate::dynamics::mimic;
use crate::dynamics::rnea::rnea_tree;
use crate::error::{check_len, NopError, Result};
use crate::math::lanes::{Lanes, Real};
use crate::math::spatial::{cross_force, cross_motion, dot6, join, mat_vec, Vec3, Vec6};
use crate::robot::data::Data;
use crate::robot::model::{Model, WORLD};

/// Forward dynamics: `q̈ = M(q)⁻¹ (τ − C(q, q̇) q̇ − G(q))`, in O(n).
///
/// World-frame articulated-body algorithm (Featherstone, table 7.1):
/// 1. forwards: `v_i = v_λ + S_i q̇_i`, bias acceleration `c_i = v_i × S_i q̇_i`,
///    `I^A_i = I_i`, bias force `p^A_i = v_i ×* I_i v_i`;
/// 2. backwards: `U_i = I^A_i S_i`, `D_i = S_iᵀ U_i`, `u_i = τ_i − S_iᵀ p^A_i`, and the
///    parent receives `I^A_i − U_i U_iᵀ / D_i` and `p^A_i + (I^A_i − U_i U_iᵀ/D_i) c_i + U_i u_i / D_i`
///    (no frame change is needed: everything is at the world origin);
/// 3. forwards: `a'_i = a_λ + c_i` (`a_0 = −g`), `q̈_i = (u_i − U_iᵀ a'_i) / D_i`,
///    `a_i = a'_i + S_i q̈_i`.
///
/// Arguments: `q`, `v` (q̇), `tau` (τ), each of length nv. Returns `data.ddq` (length nv).
/// Joint damping and friction are not included (as in Pinocchio's ABA).
pub fn aba<'d>(model: &Model, data: &'d mut Data, q: &[f64], v: &[f64], tau: &[f64]) -> Result<&'d [f64]> {
    let n = model.nv();
    check_len("q", q.len(), n)?;
    check_len("v", v.len(), n)?;
    check_len("tau", tau.len(), n)?;
    aba_unchecked(model, data, q, v, tau);
    Ok(&data.ddq)
}

/// [`aba`] of four robots of one model at once: lane j of the result
/// is `aba(model, q_j, v_j, tau_j)` bit for bit. Arguments: `q`, `v`, `tau`,
/// each nv [`Lanes`] (lane j robot j's). Returns `data.ddq` (nv lanes).
/// `ConfigError` for a model with mimic joints, `ShapeError` for lengths.
pub fn aba_lanes<'d>(model: &Model, data: &'d mut Data<Lanes>, q: &[Lanes], v: &[Lanes], tau: &[Lanes]) -> Result<&'d [Lanes]> {
    if model.has_mimic() {
        return Err(NopError::config("model", &model.name, "a model without mimic joints for the batched dynamics"));
    }
    let n = model.nv();
    check_len("q", q.len(), n)?;
    check_len("v", v.len(), n)?;
    check_len("tau", tau.len(), n)?;
    check_len("data bodies", data.rot.len(), model.nb())?;
    aba_tree_lanes(model, data, q, v, tau);
    Ok(&data.ddq)
}

/// The tree's ABA of four robots, in 256-bit registers where the CPU has AVX
/// (the same operations, so the same results).
#[inline(always)]
pub(crate) fn aba_tree_lanes(model: &Model, data: &mut Data<Lanes>, q: &[Lanes], v: &[Lanes], tau: &[Lanes]) {
    #[cfg(target_arch = "x86_64")]
    if std::arch::is_x86_feature_detected!("avx") {
        // SAFETY: the CPU has AVX (checked just now; the check is a cached load).
        return unsafe { aba_tree_avx(model, data, q, v, tau) };
    }
    aba_tree(model, data, q, v, tau)
}

#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx")]
fn aba_tree_avx(model: &Model, data: &mut Data<Lanes>, q: &[Lanes], v: &[Lanes], tau: &[Lanes]) {
    aba_tree(model, data, q, v, tau)
}

/// [`aba`] without the length checks (for inner loops that checked once):
/// the three passes fused, the fastest path for one torque.
#[inline(always)]
pub(crate) fn aba_unchecked(model: &Model, data: &mut Data, q: &[f64], v: &[f64], tau: &[f64]) {
    if model.has_mimic() {
        // The tree's ABA solves the unconstrained tree: a mimic model's is M_r⁻¹ (τ − h_r).
        mimic_factor(model, data, q, v);
        return mimic_solve(model, data, tau);
    }
    aba_tree(model, data, q, v, tau);
}

/// The tree's ABA (no mimic joints), generic over the scalar: f64, or
/// [`crate::math::lanes::Lanes`] for four robots at once ([`crate::aba_lanes`]).
#[inline(always)]
pub(crate) fn aba_tree<T: Real>(model: &Model, data: &mut Data<T>, q: &[T], v: &[T], tau: &[T]) {
    // Without mimic joints nb = nv; the loops run over the bodies (as the model's arrays), and
    // one bounds check per argument here spares one per body.
    let tau = &tau[..model.nb()];
    velocity_pass(model, data, q, v);
    for i in (0..model.nb()).rev() {
        let s = data.s[i];
        let u = mat_vec(&data.ia[i], &s);
        let d_inv = T::one() / dot6(&s, &u);
        let uu = tau[i] - dot6(&s, &data.f[i]);
        data.u[i] = u;
        data.d_inv[i] = d_inv;
        data.uu[i] = uu;
        let p = model.parent[i];
        if p != WORLD {
            // I^a_i = I^A_i − U_i U_iᵀ / D_i, added into the parent's I^A, and I^a_i c_i, in one
            // sweep over I^A_i (not needed again, so not stored): element by element the
            // operations of `ia − (u/D) uᵀ`, `ia_λ += ia` and `ia c` (nalgebra's column order),
            // without their temporaries, hence the same results.
            let ud = u * d_inv;
            let c_i = data.c[i];
            let (lo, hi) = data.ia.split_at_mut(i);
            let (ia, parent) = (&hi[0], &mut lo[p]);
            let mut iac = Vec6::zeros();
            for r in 0..6 {
                let a = ia[(r, 0)] - ud[r] * u[0];
                iac[r] = a * c_i[0];
                parent[(r, 0)] += a;
            }
            for c in 1..6 {
                for r in 0..6 {
                    let a = ia[(r, c)] - ud[r] * u[c];
                    iac[r] = a * c_i[c] + iac[r];
                    parent[(r, c)] += a;
                }
            }
            let pa = data.f[i] + iac + u * (uu * d_inv);
            data.f[p] += pa;
        }
    }
    acceleration_pass(model, data);
}

/// Pass 1: kinematics, body velocities, velocity-product accelerations `c_i`,
/// `I^A_i = I_i` and bias forces `p^A_i = v_i ×* I_i v_i` (in `data.f`).
#[inline(always)]
fn velocity_pass<T: Real>(model: &Model, data: &mut Data<T>, q: &[T], v: &[T]) {
    let v = &v[..model.nb()];
    update_frames(model, data, q);
    for i in 0..model.nb() {
        let p = model.parent[i];
        let vp = if p == WORLD { Vec6::zeros() } else { data.v[p] };
        let vj = data.s[i] * v[i];
        let vel = vp + vj;
        data.v[i] = vel;
        data.c[i] = cross_motion(&vel, &vj);
        let inertia = data.inertia[i];
        data.ia[i] = inertia.matrix();
        data.f[i] = cross_force(&vel, &inertia.apply(&vel));
    }
}

/// Pass 3: `q̈_i = (u_i − U_iᵀ (a_λ + c_i)) / D_i`, `a_i = a_λ + c_i + S_i q̈_i`.
#[inline(always)]
fn acceleration_pass<T: Real>(model: &Model, data: &mut Data<T>) {
    let a0 = join(&Vec3::zeros(), &(-model.gravity).map(T::splat));
    for i in 0..model.nb() {
        let p = model.parent[i];
        let ap = if p == WORLD { a0 } else { data.a[p] };
        let acc = ap + data.c[i];
        let qdd = (data.uu[i] - data.u[i].dot(&acc)) * data.d_inv[i];
        data.ddq[i] = qdd;
        data.a[i] = acc + data.s[i] * qdd;
    }
}

/// The τ-independent part of ABA at `(q, v)`: pass 1, then articulated
/// inertias, `U_i`, `1/D_i` and `I^a_i c_i` (in `data.iac`). Several torques
/// at one state then cost one cheap [`aba_solve`] each.
#[inline(always)]
pub(crate) fn aba_factor(model: &Model, data: &mut Data, q: &[f64], v: &[f64]) {
    if model.has_mimic() {
        return mimic_factor(model, data, q, v);
    }
    velocity_pass(model, data, q, v);
    data.pbias.copy_from_slice(&data.f);
    for i in (0..model.nb()).rev() {
        let s = data.s[i];
        let u = data.ia[i] * s;
        let d_inv = 1.0 / s.dot(&u);
        data.u[i] = u;
        data.d_inv[i] = d_inv;
        let p = model.parent[i];
        if p != WORLD {
            let ia = data.ia[i] - (u * d_inv) * u.transpose();
            data.iac[i] = ia * data.c[i];
            data.ia[p] += ia;
        }
    }
}

/// The τ-dependent part of ABA after [`aba_factor`]: bias forces
/// `p^A_λ += p^A_i + I^a_i c_i + U_i u_i / D_i` with `u_i = τ_i − S_iᵀ p^A_i`,
/// then pass 3. Writes `data.ddq`.
#[inline(always)]
pub(crate) fn aba_solve(model: &Model, data: &mut Data, tau: &[f64]) {
    if model.has_mimic() {
        return mimic_solve(model, data, tau);
    }
    let tau = &tau[..model.nb()];
    data.f.copy_from_slice(&data.pbias);
    for i in (0..model.nb()).rev() {
        let uu = tau[i] - data.s[i].dot(&data.f[i]);
        data.uu[i] = uu;
        let p = model.parent[i];
        if p != WORLD {
            let pa = data.f[i] + data.iac[i] + data.u[i] * (uu * data.d_inv[i]);
            data.f[p] += pa;
        }
    }
    acceleration_pass(model, data);
}

/// The τ-independent part of forward dynamics at (q_r, q̇_r): the Cholesky
/// factor of M_r and the bias h_r, kept in the tree's workspace.
#[cold]
#[inline(never)]
fn mimic_factor(model: &Model, data: &mut Data, q: &[f64], v: &[f64]) {
    let nv = model.nv();
    let w = mimic::expand(model, data, q, Some(v), None);
    crba_tree(model, &mut w.tree, &w.q);
    mimic::reduce_matrix(model, &w.tree.mass_matrix, &mut w.cholesky);
    rnea_tree(model, &mut w.tree, &w.q, Some(&w.v), None);
    mimic::reduce(model, &w.tree.tau, &mut w.bias);
    // M_r = L Lᵀ in place. A pivot that is not positive leaves NaN, which the integrators
    // report as a divergence.
    if cholesky_in_place(&mut w.cholesky, nv).is_err() {
        w.cholesky.fill(f64::NAN);
    }
}

/// q̈_r = M_r⁻¹ (τ_r − h_r) into `data.ddq`, after [`mimic_factor`].
#[cold]
#[inline(never)]
fn mimic_solve(model: &Model, data: &mut Data, tau: &[f64]) {
    let nv = model.nv();
    let Data { ddq, mimic, .. } = data;
    let w = mimic.as_deref().expect("a Data made by Data::new for this model (with mimic joints)");
    for i in 0..nv {
        ddq[i] = tau[i] - w.bias[i];
    }
    cholesky_solve(&w.cholesky, nv, ddq);
}
