//! Small spatial-algebra helpers (Featherstone's notation), all in the world
//! frame at the world origin: a motion vector is `(ω, v)` with `v` the velocity
//! of the body point currently at the origin; a force vector is `(n, f)` with
//! `n` the moment about the origin.

use nalgebra::{Matrix3, Matrix6, SMatrix, SVector, Vector3, Vector6};

use crate::math::lanes::Real;

/// 3-vector (of f64, or of any [`Real`]: [`crate::math::lanes`]).
pub type Vec3<T = f64> = Vector3<T>;
/// 3×3 matrix.
pub type Mat3<T = f64> = Matrix3<T>;
/// Spatial 6-vector, angular part first.
pub type Vec6<T = f64> = Vector6<T>;
/// Spatial 6×6 matrix, angular block first.
pub type Mat6<T = f64> = Matrix6<T>;

/// Angular (upper) part of a spatial vector.
#[inline(always)]
pub fn ang<T: Real>(x: &Vec6<T>) -> Vec3<T> {
    Vec3::new(x[0], x[1], x[2])
}

/// Linear (lower) part of a spatial vector.
#[inline(always)]
pub fn lin<T: Real>(x: &Vec6<T>) -> Vec3<T> {
    Vec3::new(x[3], x[4], x[5])
}

/// Stack an angular and a linear part.
#[inline(always)]
pub fn join<T: Real>(a: &Vec3<T>, l: &Vec3<T>) -> Vec6<T> {
    Vec6::new(a[0], a[1], a[2], l[0], l[1], l[2])
}

/// Motion cross product `m1 × m2 = (ω1×ω2, ω1×v2 + v1×ω2)`.
#[inline(always)]
pub fn cross_motion<T: Real>(m1: &Vec6<T>, m2: &Vec6<T>) -> Vec6<T> {
    let (w1, v1, w2, v2) = (ang(m1), lin(m1), ang(m2), lin(m2));
    join(&w1.cross(&w2), &(w1.cross(&v2) + v1.cross(&w2)))
}

/// Force cross product `m ×* f = (ω×n + v×f, ω×f)`.
#[inline(always)]
pub fn cross_force<T: Real>(m: &Vec6<T>, f: &Vec6<T>) -> Vec6<T> {
    let (w, v, n, fl) = (ang(m), lin(m), ang(f), lin(f));
    join(&(w.cross(&n) + v.cross(&fl)), &w.cross(&fl))
}

/// `m x` of an N×N matrix (a spatial 6×6 or a 3×3), summed as nalgebra's
/// `m * x` sums (Σ_c m_rc x_c from c = 0, bit for bit), with no temporary.
#[inline(always)]
pub fn mat_vec<T: Real, const N: usize>(m: &SMatrix<T, N, N>, x: &SVector<T, N>) -> SVector<T, N> {
    let mut y = SVector::<T, N>::from_fn(|r, _| m[(r, 0)] * x[0]);
    for c in 1..N {
        for r in 0..N {
            y[r] = m[(r, c)] * x[c] + y[r];
        }
    }
    y
}

/// `a b` of 3×3 matrices, summed as nalgebra's `a * b` (column j is `a b_j`).
#[inline(always)]
pub fn mat3_mul<T: Real>(a: &Mat3<T>, b: &Mat3<T>) -> Mat3<T> {
    let mut out = Mat3::zeros();
    for j in 0..3 {
        let col = mat_vec(a, &Vec3::new(b[(0, j)], b[(1, j)], b[(2, j)]));
        out.set_column(j, &col);
    }
    out
}

/// `a · b` of spatial vectors, summed as nalgebra's `a.dot(b)` sums (from 0, k = 0..5).
#[inline(always)]
pub fn dot6<T: Real>(a: &Vec6<T>, b: &Vec6<T>) -> T {
    let mut sum = T::zero();
    for k in 0..6 {
        sum += a[k] * b[k];
    }
    sum
}

/// Skew-symmetric matrix `[x]×` with `[x]× y = x × y`.
#[inline(always)]
pub fn skew<T: Real>(x: &Vec3<T>) -> Mat3<T> {
    let zero = T::zero();
    Mat3::new(zero, -x[2], x[1], x[2], zero, -x[0], -x[1], x[0], zero)
}

/// Rotation from URDF roll-pitch-yaw: `R = Rz(yaw) Ry(pitch) Rx(roll)`.
pub fn rpy_to_matrix(r: f64, p: f64, y: f64) -> Mat3 {
    let (sr, cr) = r.sin_cos();
    let (sp, cp) = p.sin_cos();
    let (sy, cy) = y.sin_cos();
    Mat3::new(
        cy * cp,
        cy * sp * sr - sy * cr,
        cy * sp * cr + sy * sr,
        sy * cp,
        sy * sp * sr + cy * cr,
        sy * sp * cr - cy * sr,
        -sp,
        cp * sr,
        cp * cr,
    )
}

/// A rotation `Q` with `Q e_z = a` for a unit vector `a` (the shortest one).
pub fn rotation_z_to(a: &Vec3) -> Mat3 {
    let z = Vec3::z();
    let c = z.dot(a);
    if c < -1.0 + 1e-12 {
        // Antiparallel: half a turn about x.
        return Mat3::new(1.0, 0.0, 0.0, 0.0, -1.0, 0.0, 0.0, 0.0, -1.0);
    }
    let k = z.cross(a);
    let kx = skew(&k);
    // Rodrigues for unit vectors: R = I + [k]× + [k]×² / (1 + c).
    Mat3::identity() + kx + kx * kx / (1.0 + c)
}

/// Rigid-body inertia expressed at the world origin: mass `m`, first moment
/// `h = m c` and rotational inertia `I_O` about the origin. Adding two bodies
/// is adding these ten numbers, which is why the algorithms work in this frame.
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct WorldInertia<T: Real = f64> {
    /// Mass, kg.
    pub mass: T,
    /// First moment of mass `m c`, kg·m.
    pub h: Vec3<T>,
    /// Rotational inertia about the world origin, kg·m².
    pub inertia: Mat3<T>,
}

impl<T: Real> WorldInertia<T> {
    /// Inertia of a body with `mass`, centre of mass `com` and rotational
    /// inertia `i_com` about its centre of mass, all in the world frame.
    #[inline(always)]
    pub fn from_com(mass: T, com: &Vec3<T>, i_com: &Mat3<T>) -> Self {
        let cc = com.dot(com);
        let outer = com * com.transpose();
        let inertia = i_com + (Mat3::identity() * cc - outer) * mass;
        WorldInertia { mass, h: com * mass, inertia }
    }

    /// `I m`: the momentum (force vector) of motion `m`.
    #[inline(always)]
    pub fn apply(&self, m: &Vec6<T>) -> Vec6<T> {
        let (w, v) = (ang(m), lin(m));
        let n = mat_vec(&self.inertia, &w) + self.h.cross(&v);
        let f = v * self.mass + w.cross(&self.h);
        join(&n, &f)
    }

    /// Accumulate another inertia (both at the world origin).
    #[inline(always)]
    pub fn add(&mut self, other: &WorldInertia<T>) {
        self.mass += other.mass;
        self.h += other.h;
        self.inertia += other.inertia;
    }

    /// The 6×6 matrix `[[I_O, [h]×], [[h]×ᵀ, m 1]]`.
    #[inline(always)]
    pub fn matrix(&self) -> Mat6<T> {
        let hx = skew(&self.h);
        let mut out = Mat6::zeros();
        out.fixed_view_mut::<3, 3>(0, 0).copy_from(&self.inertia);
        out.fixed_view_mut::<3, 3>(0, 3).copy_from(&hx);
        out.fixed_view_mut::<3, 3>(3, 0).copy_from(&hx.transpose());
        out.fixed_view_mut::<3, 3>(3, 3).copy_from(&(Mat3::identity() * self.mass));
        out
    }
}
