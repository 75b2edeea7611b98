//! Kinetic and potential energy, for physics checks.

use crate::dynamics::kinematics::update_frames;
use crate::error::{check_len, Result};
use crate::math::spatial::Vec6;
use crate::robot::data::Data;
use crate::robot::model::{Model, WORLD};

/// Kinetic energy `T = ½ Σ_i v_iᵀ I_i v_i` (J), from body velocities; equals `½ q̇ᵀ M(q) q̇`.
/// Arguments: `q`, `v`, each of length nv.
pub fn kinetic_energy(model: &Model, data: &mut Data, q: &[f64], v: &[f64]) -> Result<f64> {
    let n = model.nv();
    check_len("q", q.len(), n)?;
    check_len("v", v.len(), n)?;
    if model.has_mimic() {
        let w = crate::dynamics::mimic::expand(model, data, q, Some(v), None);
        return Ok(kinetic_tree(model, &mut w.tree, &w.q, &w.v));
    }
    Ok(kinetic_tree(model, data, q, v))
}

fn kinetic_tree(model: &Model, data: &mut Data, q: &[f64], v: &[f64]) -> f64 {
    update_frames(model, data, q);
    let mut t = 0.0;
    for i in 0..model.nb() {
        let p = model.parent[i];
        let vp = if p == WORLD { Vec6::zeros() } else { data.v[p] };
        let vel = vp + data.s[i] * v[i];
        data.v[i] = vel;
        t += 0.5 * vel.dot(&data.inertia[i].apply(&vel));
    }
    t
}

/// Potential energy `V = −Σ_i m_i gᵀ c_i` (J), zero at the world origin.
/// Arguments: `q` of length nv.
pub fn potential_energy(model: &Model, data: &mut Data, q: &[f64]) -> Result<f64> {
    check_len("q", q.len(), model.nv())?;
    let data = if model.has_mimic() {
        let w = crate::dynamics::mimic::expand(model, data, q, None, None);
        update_frames(model, &mut w.tree, &w.q);
        &mut w.tree
    } else {
        update_frames(model, data, q);
        data
    };
    Ok(-data.inertia.iter().map(|b| model.gravity.dot(&b.h)).sum::<f64>())
}
