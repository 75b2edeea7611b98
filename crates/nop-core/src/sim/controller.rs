//! The nominal controller κ: computed torque with clipping.

use crate::dynamics::gravity::gravity;
use crate::dynamics::rnea::rnea_unchecked;
use crate::error::Result;
use crate::robot::data::Data;
use crate::robot::model::Model;
use crate::sim::reference::Reference;

/// Computed-torque law
/// `τ = clip(RNEA(q, q̇, q̈_d + K_d (q̇_d − q̇) + K_p (q_d − q)) + τ_f(q̇), ±τ_max)`
/// on a state `[q, q̇]`, against the reference at a given time; τ_f is the
/// joint friction of a model that applies it (`Model::with_joint_friction`,
/// an identified or adapted damping), zero otherwise.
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
        reference.eval(t, &mut self.qd, &mut self.vd, &mut self.ad);
        let n = model.nv();
        for j in 0..n {
            self.acc[j] = self.ad[j] + self.kd * self.vd[j] + self.kp * self.qd[j];
        }
        self.finish(model, data, state, tau);
    }

    /// κ against an explicit desired row `[q_d, q̇_d, q̈_d]` (length 3nv).
    #[inline]
    pub fn command_to(&mut self, model: &Model, data: &mut Data, desired: &[f64], state: &[f64], tau: &mut [f64]) {
        let n = model.nv();
        for j in 0..n {
            self.acc[j] = desired[2 * n + j] + self.kd * desired[n + j] + self.kp * desired[j];
        }
        self.finish(model, data, state, tau);
    }

    /// `acc` holds q̈_d + K_d q̇_d + K_p q_d; subtract the state feedback, run RNEA, clip.
    #[inline(always)]
    fn finish(&mut self, model: &Model, data: &mut Data, state: &[f64], tau: &mut [f64]) {
        let n = model.nv();
        let (q, v) = state.split_at(n);
        for j in 0..n {
            self.acc[j] -= self.kd * v[j] + self.kp * q[j];
        }
        rnea_unchecked(model, data, q, Some(v), Some(&self.acc));
        if model.apply_joint_friction {
            // The model believes in friction: compensate it (acc is free again).
            model.joint_friction(v, &mut self.acc);
            for j in 0..n {
                data.tau[j] += self.acc[j];
            }
        }
        for j in 0..n {
            tau[j] = data.tau[j].clamp(-self.limits[j], self.limits[j]);
        }
    }
}

/// The input that holds a robot at rest at `q` (length nv): its gravity
/// torque G(q), clipped at `limits` (N·m, length nv), into `tau` (length nv).
/// What every delay line of nop's loops holds before t = 0.
pub fn holding_torque(model: &Model, data: &mut Data, q: &[f64], limits: &[f64], tau: &mut [f64]) -> Result<()> {
    let g = gravity(model, data, q)?;
    for j in 0..tau.len() {
        tau[j] = g[j].clamp(-limits[j], limits[j]);
    }
    Ok(())
}
