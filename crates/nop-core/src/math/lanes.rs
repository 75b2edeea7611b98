//! The scalar types the dynamics are written over: `f64`, and [`Lanes`],
//! four independent f64 values that every operation treats lane by lane.
//!
//! The dynamics (kinematics, ABA) and the RK4 step are generic over
//! [`Real`]; instantiated with [`Lanes`] they step four robots of one model
//! at once, in SIMD registers, the model's constants broadcast to every lane.
//! Every operation of [`Lanes`] is the IEEE operation of f64 in each lane, in
//! the order the generic code writes it, so lane j of a batched call is
//! bit-identical to the f64 call on robot j (`tests/lanes.rs`).

use std::ops::{Add, AddAssign, Div, DivAssign, Mul, MulAssign, Neg, Sub, SubAssign};

use num_traits::{One, Zero};

pub use crate::math::real::Real;

/// Lanes of a [`Lanes`] value.
pub const LANES: usize = 4;

impl Real for f64 {
    #[inline(always)]
    fn splat(x: f64) -> Self {
        x
    }

    #[inline(always)]
    fn sin_cos(self) -> (Self, Self) {
        crate::math::trig::sin_cos(self)
    }

    #[inline(always)]
    fn abs(self) -> Self {
        f64::abs(self)
    }
}

/// Four f64 values, one per robot of a batch; arithmetic is lane by lane.
#[derive(Clone, Copy, Debug, Default, PartialEq)]
#[repr(C, align(32))]
pub struct Lanes(pub [f64; LANES]);

macro_rules! lane_op {
    ($trait:ident, $method:ident, $assign:ident, $assign_method:ident, $op:tt) => {
        impl $trait for Lanes {
            type Output = Lanes;
            #[inline(always)]
            fn $method(self, rhs: Lanes) -> Lanes {
                let (a, b) = (self.0, rhs.0);
                Lanes([a[0] $op b[0], a[1] $op b[1], a[2] $op b[2], a[3] $op b[3]])
            }
        }
        impl $assign for Lanes {
            #[inline(always)]
            fn $assign_method(&mut self, rhs: Lanes) {
                *self = *self $op rhs;
            }
        }
    };
}

lane_op!(Add, add, AddAssign, add_assign, +);
lane_op!(Sub, sub, SubAssign, sub_assign, -);
lane_op!(Mul, mul, MulAssign, mul_assign, *);
lane_op!(Div, div, DivAssign, div_assign, /);

impl Neg for Lanes {
    type Output = Lanes;
    #[inline(always)]
    fn neg(self) -> Lanes {
        let a = self.0;
        Lanes([-a[0], -a[1], -a[2], -a[3]])
    }
}

impl Zero for Lanes {
    #[inline(always)]
    fn zero() -> Self {
        Lanes([0.0; LANES])
    }

    #[inline(always)]
    fn is_zero(&self) -> bool {
        self.0.iter().all(|x| *x == 0.0)
    }
}

impl One for Lanes {
    #[inline(always)]
    fn one() -> Self {
        Lanes([1.0; LANES])
    }
}

impl Real for Lanes {
    #[inline(always)]
    fn splat(x: f64) -> Self {
        Lanes([x; LANES])
    }

    #[inline(always)]
    fn sin_cos(self) -> (Self, Self) {
        if self.0.iter().any(|v| crate::math::trig::exceptional_at(*v)) {
            let (mut s, mut c) = ([0.0; LANES], [0.0; LANES]);
            for j in 0..LANES {
                (s[j], c[j]) = crate::math::trig::sin_cos(self.0[j]);
            }
            return (Lanes(s), Lanes(c));
        }
        crate::math::trig::sin_cos_reduced(self)
    }

    #[inline(always)]
    fn abs(self) -> Self {
        let a = self.0;
        Lanes([a[0].abs(), a[1].abs(), a[2].abs(), a[3].abs()])
    }
}

#[cfg(test)]
mod trig_tests {
    use super::{Lanes, Real};

    #[test]
    fn lanes_are_the_scalar_bits() {
        let batches = [[0.3, -1.2, 2.9, 7.5], [0.0, -0.0, 1e10, f64::NAN], [1e-300, -3.0, 1e5, -1e5 - 1.0], [100.0, -50.5, 0.785, -0.785]];
        for xs in batches {
            let (s, c) = Lanes(xs).sin_cos();
            for j in 0..4 {
                let (sj, cj) = crate::math::trig::sin_cos(xs[j]);
                assert_eq!((s.0[j].to_bits(), c.0[j].to_bits()), (sj.to_bits(), cj.to_bits()), "x = {}", xs[j]);
            }
        }
    }
}
