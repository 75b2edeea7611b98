//! A plant that differs from its model: payloads, scaled link inertias and
//! joint friction, each a new immutable [`Model`] derived from a nominal one.
//!
//! The controller and the classical predictors keep the nominal model; the
//! closed loop integrates the plant (`sim::simulate::LoopSpec`). Friction is
//! applied only by the plant ODE ([`crate::sim::Dynamics`]): the dynamics
//! algorithms stay Pinocchio's, which ignore it.

use crate::error::{NopError, Result};
use crate::math::spatial::{Mat3, Vec3};
use crate::robot::model::{BodyInertia, Model, MAX_INERTIA, MAX_LENGTH, MAX_MASS};

fn body_of(model: &Model, link: Option<&str>) -> Result<usize> {
    match link {
        None if model.nb() > 0 => Ok(model.nb() - 1),
        None => Err(NopError::config_debug("link", "none", "a robot with a movable joint")),
        Some(name) => model
            .link_names
            .iter()
            .position(|l| l == name)
            .ok_or_else(|| NopError::config_debug("link", name, format!("one of {:?}", model.link_names))),
    }
}

impl Model {
    /// A payload (point mass with an optional rotational inertia) rigidly
    /// attached to `link` (default: the last body, the end effector of a
    /// serial arm): `mass` kg with its centre at `com` m in the link's URDF
    /// frame and `inertia` kg·m² about that centre, in the same axes.
    pub fn with_payload(&self, mass: f64, com: [f64; 3], inertia: [[f64; 3]; 3], link: Option<&str>) -> Result<Model> {
        if !(mass.is_finite() && (0.0..=MAX_MASS).contains(&mass)) {
            return Err(NopError::config_debug("mass", mass, format!("a mass in [0, {MAX_MASS:e}] kg")));
        }
        if com.iter().any(|c| !c.is_finite() || c.abs() > MAX_LENGTH) {
            return Err(NopError::config_debug("com", com, format!("finite coordinates within ±{MAX_LENGTH:e} m")));
        }
        let i = Mat3::from_row_slice(&inertia.concat());
        if i.iter().any(|x| !x.is_finite() || x.abs() > MAX_INERTIA) || (i - i.transpose()).abs().max() > 1e-12 * i.abs().max().max(1.0) {
            return Err(NopError::config_debug("inertia", inertia, "a finite symmetric 3×3 matrix"));
        }
        if i.symmetric_eigenvalues().iter().any(|&e| e < -1e-12 * i.abs().max().max(1e-300)) {
            return Err(NopError::config_debug("inertia", inertia, "a positive semi-definite inertia"));
        }
        let body = body_of(self, link)?;
        // nop's body frame is the URDF link frame rotated by link_rotation.
        let q = self.link_rotation[body];
        let part = BodyInertia::new(mass, Vec3::from(com), i).expressed(&q.transpose(), &Vec3::zeros());
        let mut m = self.clone();
        m.inertia[body] = m.inertia[body].plus(&part);
        m.modifications.push(format!(
            r#"{{"payload": {{"link": {:?}, "mass": {mass}, "com": {com:?}, "inertia": {inertia:?}}}}}"#,
            self.link_names[body]
        ));
        Ok(m)
    }

    /// Link masses and rotational inertias scaled by `scale[i]` for body i (one
    /// per body, in body order: per movable joint, mimic joints included;
    /// centres of mass unchanged).
    pub fn with_scaled_inertias(&self, scale: &[f64]) -> Result<Model> {
        if scale.len() != self.nb() {
            return Err(NopError::Shape { what: "scale".into(), expected: self.nb(), got: scale.len() });
        }
        if let Some(s) = scale.iter().find(|s| !(s.is_finite() && **s > 0.0 && **s <= 1e3)) {
            return Err(NopError::config_debug("scale", s, "factors in (0, 1000]"));
        }
        let mut m = self.clone();
        for (b, &s) in m.inertia.iter_mut().zip(scale) {
            b.mass *= s;
            b.inertia *= s;
        }
        m.modifications.push(format!(r#"{{"scaled_inertias": {scale:?}}}"#));
        Ok(m)
    }

    /// Joint friction applied by the plant ODE: viscous `damping` (N·m·s/rad)
    /// and Coulomb `friction` (N·m) per joint, the latter smoothed as
    /// `F_c tanh(q̇ / velocity)` so that RK4 stays accurate (its slope F_c/v_s
    /// acts like damping: keep `F_c dt / (v_s I)` below about 2 for the link
    /// inertia I it moves).
    pub fn with_joint_friction(&self, damping: &[f64], friction: &[f64], velocity: f64) -> Result<Model> {
        for (what, v) in [("damping", damping), ("friction", friction)] {
            if v.len() != self.nv() {
                return Err(NopError::Shape { what: what.into(), expected: self.nv(), got: v.len() });
            }
            if let Some(x) = v.iter().find(|x| !(x.is_finite() && **x >= 0.0 && **x <= 1e6)) {
                return Err(NopError::config_debug(what, x, "values in [0, 1e6]"));
            }
        }
        if !(velocity.is_finite() && velocity > 0.0) {
            return Err(NopError::config_debug("friction_velocity", velocity, "a velocity > 0"));
        }
        let mut m = self.clone();
        m.damping = damping.to_vec();
        m.friction = friction.to_vec();
        m.friction_velocity = velocity;
        m.apply_joint_friction = true;
        m.modifications
            .push(format!(r#"{{"joint_friction": {{"damping": {damping:?}, "friction": {friction:?}, "velocity": {velocity}}}}}"#));
        Ok(m)
    }

    /// The joint friction torque at velocity `v` (length nv) into `out`:
    /// `b q̇ + F_c tanh(q̇ / v_s)`, zero unless `apply_joint_friction`.
    #[inline]
    pub fn joint_friction(&self, v: &[f64], out: &mut [f64]) {
        if !self.apply_joint_friction {
            out.fill(0.0);
            return;
        }
        for j in 0..v.len() {
            out[j] = self.damping[j] * v[j] + self.friction[j] * (v[j] / self.friction_velocity).tanh();
        }
    }

    /// RK4 sub-steps per step `dt` that keep this plant's joint friction
    /// stable: the friction's slope s_j = b_j + F_j/v_s on a joint of
    /// effective inertia I_j = 1/(M⁻¹)_jj (at q = 0) needs s_j·h/I_j ≤ 2 for a
    /// sub-step h (RK4 is stable up to 2.78 on a decaying mode). 1 without
    /// friction. A step `dt` that is not finite and in (0, MAX_DT] is a
    /// [`NopError::Config`] naming `dt`.
    pub fn stable_substeps(&self, dt: f64) -> Result<usize> {
        use crate::limits::{MAX_DT, MIN_DT};
        if !(dt.is_finite() && (MIN_DT..=MAX_DT).contains(&dt)) {
            return Err(NopError::config("dt", dt, format!("a step in [{MIN_DT}, {MAX_DT}] s")));
        }
        if !self.apply_joint_friction || self.nv() == 0 {
            return Ok(1);
        }
        let n = self.nv();
        let mut data = crate::Data::new(self);
        let Ok(m) = crate::crba(self, &mut data, &vec![0.0; n]).map(|m| nalgebra::DMatrix::from_row_slice(n, n, m)) else { return Ok(1) };
        let Some(inv) = m.try_inverse() else { return Ok(1) };
        let worst =
            (0..n).map(|j| (self.damping[j] + self.friction[j] / self.friction_velocity) * dt * inv[(j, j)] / 2.0).fold(1.0_f64, f64::max);
        Ok(worst.ceil().min(crate::limits::MAX_PLANT_SUBSTEPS as f64) as usize)
    }

    /// Whether `other` has the same coordinates (joint names in order): a
    /// plant and its model must.
    pub fn same_joints(&self, other: &Model) -> bool {
        self.joint_names == other.joint_names
    }
}
