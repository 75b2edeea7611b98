//! Coriolis, centrifugal and gravity torques.

use crate::dynamics::rnea::rnea_unchecked;
use crate::error::{check_len, Result};
use crate::robot::data::Data;
use crate::robot::model::Model;

/// Nonlinear effects `h(q, q̇) = C(q, q̇) q̇ + G(q)`, i.e. RNEA with `q̈ = 0`.
///
/// Arguments: `q`, `v` (q̇), each of length nv. Returns `data.tau` (length nv).
pub fn nonlinear_effects<'d>(model: &Model, data: &'d mut Data, q: &[f64], v: &[f64]) -> Result<&'d [f64]> {
    let n = model.nv();
    check_len("q", q.len(), n)?;
    check_len("v", v.len(), n)?;
    rnea_unchecked(model, data, q, Some(v), None);
    Ok(&data.tau)
}
