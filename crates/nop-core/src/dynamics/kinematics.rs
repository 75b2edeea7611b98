//! Forward kinematics shared by the dynamics algorithms.
//!
//! For body i with parent λ(i), joint placement `(E_i, p_i)` and joint frame
//! `J_i = R_λ E_i`: a revolute joint gives `R_i = J_i R_z(q_i)`, `o_i = o_λ + R_λ p_i`
//! and the world-frame motion subspace `S_i = (z_i, o_i × z_i)`; a prismatic joint
//! gives `R_i = J_i`, `o_i = o_λ + R_λ p_i + z_i q_i` and `S_i = (0, z_i)`, where
//! `z_i` is the third column of `J_i`.

use crate::math::lanes::Real;
use crate::math::spatial::{join, mat3_mul, mat_vec, Mat3, Vec3, WorldInertia};
use crate::robot::data::Data;
use crate::robot::model::{Model, WORLD};

/// Fill body poses, motion subspaces and world-frame inertias for `q`, one
/// position per body (length nb). The caller has checked lengths. Generic
/// over the scalar ([`Real`]): with [`crate::math::lanes::Lanes`] it poses four
/// robots of the model at once, the model's constants in every lane.
#[inline(always)]
pub(crate) fn update_frames<T: Real>(model: &Model, data: &mut Data<T>, q: &[T]) {
    // One bounds check here instead of one per body (the callers check q against nv, not nb).
    let q = &q[..model.nb()];
    for i in 0..model.nb() {
        let p = model.parent[i];
        let (rot_parent, pos_parent) = if p == WORLD { (Mat3::identity(), Vec3::zeros()) } else { (data.rot[p], data.pos[p]) };
        let joint = mat3_mul(&rot_parent, &model.placement_rotation[i].map(T::splat));
        let z = joint.column(2).into_owned();
        let mut origin = pos_parent + mat_vec(&rot_parent, &model.placement_translation[i].map(T::splat));
        let rot;
        if model.kind[i].is_rotational() {
            let (s, c) = q[i].sin_cos();
            let x = joint.column(0).into_owned();
            let y = joint.column(1).into_owned();
            rot = Mat3::from_columns(&[x * c + y * s, y * c - x * s, z]);
            data.s[i] = join(&z, &origin.cross(&z));
        } else {
            rot = joint;
            origin += z * q[i];
            data.s[i] = join(&Vec3::zeros(), &z);
        }
        let b = &model.inertia[i];
        let com = origin + mat_vec(&rot, &b.com.map(T::splat));
        let i_com = mat3_mul(&mat3_mul(&rot, &b.inertia.map(T::splat)), &rot.transpose());
        data.inertia[i] = WorldInertia::from_com(T::splat(b.mass), &com, &i_com);
        data.rot[i] = rot;
        data.pos[i] = origin;
    }
}
