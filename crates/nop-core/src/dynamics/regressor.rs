//! The joint-torque regressor Y(q, q̇, q̈): the dynamics are linear in the
//! inertial parameters, `Y θ = rnea(q, q̇, q̈)`.
//!
//! **Parameters** (Pinocchio's convention, `Inertia::toDynamicParameters`):
//! ten per body, bodies in coordinate order, each
//! `π_i = [m, m c_x, m c_y, m c_z, I_xx, I_xy, I_yy, I_xz, I_yz, I_zz]` with
//! the centre of mass c and the rotational inertia I about the body's
//! origin, both in the URDF frame of the body's link (the child link of its
//! joint, with the links welded to it by fixed joints merged in).
//!
//! **Physical consistency** (Wensing, Kim and Slotine, 2017): π_i is a rigid
//! body iff its pseudo-inertia `J = [[½ tr(I) 1 − I, h], [hᵀ, m]]` (4 × 4,
//! h = m c) is positive definite; that implies m > 0 and the triangle
//! inequalities of the principal moments about the centre of mass.

use crate::dynamics::rnea::rnea_tree;
use crate::error::{check_len, NopError, Result};
use crate::math::spatial::{cross_force, join, Mat3, Vec3, Vec6};
use crate::robot::data::Data;
use crate::robot::model::{Model, WORLD};

/// Parameters per body.
pub const PARAMETERS_PER_BODY: usize = 10;

/// The joint-torque regressor at (q, q̇, q̈): `Y` (nv × 10nb (nb bodies: mimic joints have one), row-major, in
/// `data.regressor`) with `Y θ = τ = rnea(q, q̇, q̈)` for the parameters θ
/// of [`inertial_parameters`] (see the [module doc](self)).
///
/// Body j's spatial force is linear in π_j: `f_j = I(π_j) a_j + v_j ×* I(π_j) v_j`,
/// with v_j, a_j the RNEA's (gravity as a base acceleration), taken to the
/// body's URDF link frame; column 10j + k of Y is `S_iᵀ f_j(e_k)` (in the
/// world frame) for every joint i on the path from j to the root, 0 elsewhere.
///
/// Arguments: `q`, `v` (q̇), `a` (q̈), each of length nv. Joint damping and
/// friction are not included (as in [`crate::rnea`]).
pub fn joint_torque_regressor<'d>(model: &Model, data: &'d mut Data, q: &[f64], v: &[f64], a: &[f64]) -> Result<&'d [f64]> {
    let n = model.nv();
    check_len("q", q.len(), n)?;
    check_len("v", v.len(), n)?;
    check_len("a", a.len(), n)?;
    if !model.has_mimic() {
        regressor_tree(model, data, q, v, a);
        return Ok(&data.regressor);
    }
    // Y_r = Gᵀ Y: the tree's rows, each added to its coordinate's times the multiplier.
    let w = crate::dynamics::mimic::expand(model, data, q, Some(v), Some(a));
    regressor_tree(model, &mut w.tree, &w.q, &w.v, &w.a);
    let Data { regressor, mimic, .. } = data;
    let tree = &mimic.as_deref().expect("expanded").tree.regressor;
    let cols = PARAMETERS_PER_BODY * model.nb();
    regressor.fill(0.0);
    for (i, c) in model.body_coordinates.iter().enumerate() {
        for (out, &y) in regressor[c.coordinate * cols..(c.coordinate + 1) * cols].iter_mut().zip(&tree[i * cols..(i + 1) * cols]) {
            *out += c.multiplier * y;
        }
    }
    Ok(&data.regressor)
}

/// The regressor of the tree: one coordinate per body (nb × 10nb in `data.regressor`).
fn regressor_tree(model: &Model, data: &mut Data, q: &[f64], v: &[f64], a: &[f64]) {
    let n = model.nb();
    // The RNEA's frames, velocities and accelerations (a_0 = −g).
    rnea_tree(model, data, q, Some(v), Some(a));
    let cols = PARAMETERS_PER_BODY * n;
    data.regressor.fill(0.0);
    for j in 0..n {
        // The URDF link frame of body j: world rotation R qᵀ, origin o.
        let r = data.rot[j] * model.link_rotation[j].transpose();
        let o = data.pos[j];
        let (vb, ab) = (to_body(&data.v[j], &r, &o), to_body(&data.a[j], &r, &o));
        for k in 0..PARAMETERS_PER_BODY {
            let fb = unit_force(k, &vb, &ab);
            // Back to the world frame, moment about the world origin.
            let fl = r * Vec3::new(fb[3], fb[4], fb[5]);
            let nw = r * Vec3::new(fb[0], fb[1], fb[2]) + o.cross(&fl);
            let fw = join(&nw, &fl);
            let mut i = j;
            while i != WORLD {
                data.regressor[i * cols + PARAMETERS_PER_BODY * j + k] = data.s[i].dot(&fw);
                i = model.parent[i];
            }
        }
    }
}

/// A world-frame motion vector (ω, v_O) in the frame with rotation `r` and origin `o`.
#[inline(always)]
fn to_body(m: &Vec6, r: &Mat3, o: &Vec3) -> Vec6 {
    let (w, v) = (Vec3::new(m[0], m[1], m[2]), Vec3::new(m[3], m[4], m[5]));
    join(&(r.transpose() * w), &(r.transpose() * (v + w.cross(o))))
}

/// `I(e_k) a + v ×* I(e_k) v` for the k-th unit parameter vector.
#[inline(always)]
fn unit_force(k: usize, v: &Vec6, a: &Vec6) -> Vec6 {
    let (m, h, inertia) = unit_parameters(k);
    let apply = |x: &Vec6| {
        let (w, l) = (Vec3::new(x[0], x[1], x[2]), Vec3::new(x[3], x[4], x[5]));
        join(&(inertia * w + h.cross(&l)), &(l * m + w.cross(&h)))
    };
    apply(a) + cross_force(v, &apply(v))
}

/// (m, h, I) of the k-th unit parameter vector.
fn unit_parameters(k: usize) -> (f64, Vec3, Mat3) {
    let mut p = [0.0; PARAMETERS_PER_BODY];
    p[k] = 1.0;
    split(&p)
}

/// (m, h = m c, I about the origin) from π = [m, h, I_xx, I_xy, I_yy, I_xz, I_yz, I_zz].
fn split(p: &[f64]) -> (f64, Vec3, Mat3) {
    let inertia = Mat3::new(p[4], p[5], p[7], p[5], p[6], p[8], p[7], p[8], p[9]);
    (p[0], Vec3::new(p[1], p[2], p[3]), inertia)
}

/// The inertial parameters θ (10nb, one block per body, see the [module doc](self)) of `model`.
pub fn inertial_parameters(model: &Model) -> Vec<f64> {
    let mut out = Vec::with_capacity(PARAMETERS_PER_BODY * model.nb());
    for (b, q) in model.inertia.iter().zip(&model.link_rotation) {
        // URDF frame from nop's body frame: x_urdf = q x_body.
        let c = q * b.com;
        let i_com = q * b.inertia * q.transpose();
        let i_o = i_com + (Mat3::identity() * c.dot(&c) - c * c.transpose()) * b.mass;
        let h = c * b.mass;
        out.extend_from_slice(&[b.mass, h.x, h.y, h.z, i_o[(0, 0)], i_o[(0, 1)], i_o[(1, 1)], i_o[(0, 2)], i_o[(1, 2)], i_o[(2, 2)]]);
    }
    out
}

/// The smallest eigenvalue of body i's pseudo-inertia for π (10 values):
/// positive iff π is a physical rigid body.
pub fn pseudo_inertia_min_eigenvalue(p: &[f64]) -> f64 {
    let (m, h, inertia) = split(p);
    let sigma = Mat3::identity() * (0.5 * inertia.trace()) - inertia;
    let mut j = nalgebra::Matrix4::<f64>::zeros();
    j.fixed_view_mut::<3, 3>(0, 0).copy_from(&sigma);
    for r in 0..3 {
        j[(r, 3)] = h[r];
        j[(3, r)] = h[r];
    }
    j[(3, 3)] = m;
    j.symmetric_eigenvalues().iter().copied().fold(f64::INFINITY, f64::min)
}

/// Whether the ten parameters π of a body are a physical rigid body (a
/// positive mass and a positive definite pseudo-inertia, up to 1e-12 of the
/// body's scale), and the pseudo-inertia's smallest eigenvalue.
pub fn is_physical(p: &[f64]) -> (bool, f64) {
    let min = pseudo_inertia_min_eigenvalue(p);
    let scale = p[4].abs().max(p[6].abs()).max(p[9].abs()).max(p[0].abs()).max(1e-300);
    (p[0] > 0.0 && min > 1e-12 * scale, min)
}

/// Project the ten parameters π of a body with a mass > 0 onto the physical
/// rigid bodies, in place: the second moment about the centre of mass,
/// Σ_c = ½ tr(I) 1 − I − h hᵀ/m (positive definite iff π is physical, given
/// m > 0), gets its eigenvalues raised to at least `floor` (kg·m²), and I is
/// rebuilt from it with m and h unchanged. Returns whether π changed; a mass
/// ≤ 0 is left as it is (and returns false): there is no nearby body.
pub fn project_physical(p: &mut [f64], floor: f64) -> bool {
    let (m, h, inertia) = split(p);
    if m.is_nan() || m <= 0.0 {
        return false;
    }
    let sigma_c = Mat3::identity() * (0.5 * inertia.trace()) - inertia - h * h.transpose() / m;
    let eigen = nalgebra::SymmetricEigen::new(sigma_c);
    if eigen.eigenvalues.iter().all(|&e| e >= floor) && is_physical(p).0 {
        return false;
    }
    let raised = eigen.eigenvalues.map(|e| e.max(floor));
    let sigma = eigen.eigenvectors * Mat3::from_diagonal(&raised) * eigen.eigenvectors.transpose() + h * h.transpose() / m;
    let i = Mat3::identity() * sigma.trace() - sigma;
    p[4..].copy_from_slice(&[
        i[(0, 0)],
        0.5 * (i[(0, 1)] + i[(1, 0)]),
        i[(1, 1)],
        0.5 * (i[(0, 2)] + i[(2, 0)]),
        0.5 * (i[(1, 2)] + i[(2, 1)]),
        i[(2, 2)],
    ]);
    true
}

/// A body's [`crate::robot::model::BodyInertia`] in nop's body frame from its ten
/// parameters π (URDF link frame; `link_rotation` as in [`Model::link_rotation`]).
/// π must have a mass ≠ 0.
pub fn body_inertia_from_parameters(p: &[f64], link_rotation: &Mat3) -> crate::robot::model::BodyInertia {
    let (mass, h, i_o) = split(p);
    let c = h / mass;
    let i_com = i_o - (Mat3::identity() * c.dot(&c) - c * c.transpose()) * mass;
    let q = link_rotation;
    crate::robot::model::BodyInertia::new(mass, q.transpose() * c, q.transpose() * i_com * q)
}

impl Model {
    /// The inertial parameters θ (10nb): [`inertial_parameters`].
    pub fn inertial_parameters(&self) -> Vec<f64> {
        inertial_parameters(self)
    }

    /// The same robot with the inertial parameters θ (10nb, the convention
    /// of [`inertial_parameters`]): an identified or adapted model. A θ that
    /// is not finite is a [`NopError::Config`] naming `theta`. With
    /// `require_physical`, so is a body that is not a physical rigid body (a
    /// pseudo-inertia that is not positive definite), naming the link: an
    /// estimate is never projected silently. Without it such a body is
    /// accepted and named in the model's `warnings` (published descriptions
    /// have them: the xArm6's link2 and link3 violate the triangle inequality).
    pub fn with_inertial_parameters(&self, theta: &[f64], require_physical: bool) -> Result<Model> {
        check_len("theta", theta.len(), PARAMETERS_PER_BODY * self.nb())?;
        if let Some(i) = theta.iter().position(|x| !x.is_finite()) {
            return Err(NopError::config(format!("theta[{i}]"), theta[i], "finite inertial parameters"));
        }
        let mut m = self.clone();
        for (i, p) in theta.chunks_exact(PARAMETERS_PER_BODY).enumerate() {
            let (physical, min) = is_physical(p);
            if !physical {
                if !require_physical {
                    m.warnings.push(format!(
                        "inertial parameters of link '{}' are not a physical rigid body (pseudo-inertia eigenvalue {min:e}, mass {})",
                        self.link_names[i], p[0]
                    ));
                    if p[0] <= 0.0 {
                        return Err(NopError::config(
                            format!("theta[{}]", PARAMETERS_PER_BODY * i),
                            p[0],
                            format!("a mass > 0 for link '{}'", self.link_names[i]),
                        ));
                    }
                } else {
                    return Err(NopError::config(
                    format!("theta[{}..{}]", PARAMETERS_PER_BODY * i, PARAMETERS_PER_BODY * (i + 1)),
                    format!("{p:?}"),
                    format!(
                        "a physical rigid body for link '{}': mass > 0 and a positive definite pseudo-inertia (its smallest eigenvalue is {min:e}); accept it knowingly with require_physical = false",
                        self.link_names[i]
                    ),
                    ));
                }
            }
            m.inertia[i] = body_inertia_from_parameters(p, &self.link_rotation[i]);
        }
        m.modifications.push(format!(r#"{{"inertial_parameters": {theta:?}}}"#));
        Ok(m)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn projection_makes_a_body_physical_and_leaves_a_physical_one_alone() {
        // A rod along x: physical. Its inertia about x raised beyond the triangle inequality: not.
        let physical = [2.0, 0.1, 0.0, 0.0, 0.01, 0.0, 0.05, 0.0, 0.0, 0.05];
        let mut p = physical;
        assert!(!project_physical(&mut p, 1e-9));
        assert_eq!(p, physical);
        let mut bad = [2.0, 0.1, 0.0, 0.0, 0.2, 0.0, 0.05, 0.0, 0.0, 0.05];
        assert!(!is_physical(&bad).0);
        assert!(project_physical(&mut bad, 1e-9));
        assert!(is_physical(&bad).0, "{bad:?}");
        assert_eq!(&bad[..4], &[2.0, 0.1, 0.0, 0.0], "mass and first moments are kept");
        // No nearby body for a mass ≤ 0.
        let mut negative = [-1.0, 0.0, 0.0, 0.0, 0.01, 0.0, 0.01, 0.0, 0.0, 0.01];
        assert!(!project_physical(&mut negative, 1e-9));
    }
}
