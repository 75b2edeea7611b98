//! The nominal controller κ: computed torque with clipping.

use crate::data::Data;
use crate::dynamics::rnea::rnea_unchecked;
use crate::model::Model;
use crate::sim::reference::Reference;

/// Computed-torque law
/// `τ = clip(RNEA(q, q̇, q̈_d + K_d (q̇_d − q̇) + K_p (q_d − q)), ±τ_max)`
/// on a state `[q, q̇]`, against the reference at a given time.
#[derive(Clone, Debug)]
pub struct ComputedTorque {
    /// K_p, 1/s².
    pub kp: f64,
    /// K_d, 1/s.
    pub kd: f64,
    /// τ_max per joint, N·m.
    pub limits: Vec<f64>,
    qd: Vec<f64>,
    vd: Vec<f64>,
    ad: Vec<f64>,
    acc: Vec<f64>,
}

impl ComputedTorque {
    /// A controller with gains and per-joint torque limits.
    pub fn new(kp: f64, kd: f64, limits: Vec<f64>) -> Self {
        let n = limits.len();
        ComputedTorque { kp, kd, limits, qd: vec![0.0; n], vd: vec![0.0; n], ad: vec![0.0; n], acc: vec![0.0; n] }
    }

    /// κ(state, t): writes the clipped torque into `tau` (length nv). `state` has length 2nv.
    #[inline]
    pub fn command(&mut self, model: &Model, data: &mut Data, reference: &Reference, state: &[f64], t: f64, tau: &mut [f64]) {
        let n = model.nv();
        let (q, v) = state.split_at(n);
        reference.eval(t, &mut self.qd, &mut self.vd, &mut self.ad);
        for j in 0..n {
            self.acc[j] = self.ad[j] + self.kd * (self.vd[j] - v[j]) + self.kp * (self.qd[j] - q[j]);
        }
        rnea_unchecked(model, data, q, Some(v), Some(&self.acc));
        for j in 0..n {
            tau[j] = data.tau[j].clamp(-self.limits[j], self.limits[j]);
        }
    }
}
