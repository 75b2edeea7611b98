//! Generalised gravity torques.

use crate::dynamics::rnea::rnea_unchecked;
use crate::error::{check_len, Result};
use crate::robot::data::Data;
use crate::robot::model::Model;

/// Generalised gravity `G(q)`: the torques that hold the robot still, i.e.
/// RNEA with `q̇ = q̈ = 0`.
///
/// Arguments: `q` of length nv. Returns `data.tau` (length nv).
pub fn gravity<'d>(model: &Model, data: &'d mut Data, q: &[f64]) -> Result<&'d [f64]> {
    check_len("q", q.len(), model.nv())?;
    rnea_unchecked(model, data, q, None, None);
    Ok(&data.tau)
}
