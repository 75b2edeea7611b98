//! The real scalar the dynamics are written over (`f64`, or
//! [`Lanes`](crate::math::lanes::Lanes) of four robots): the trait alone, so
//! that nop's own trigonometry (`trig.rs`) and the lanes (`lanes.rs`) both
//! build on it without depending on each other in a circle.

use std::ops::{Add, AddAssign, Div, DivAssign, Mul, MulAssign, Neg, Sub, SubAssign};

use num_traits::{One, Zero};

/// A real scalar of the dynamics: `f64`, or [`Lanes`](crate::math::lanes::Lanes) of four.
pub trait Real:
    nalgebra::Scalar
    + Copy
    + Default
    + Send
    + Sync
    + Zero
    + One
    + Add<Output = Self>
    + Sub<Output = Self>
    + Mul<Output = Self>
    + Div<Output = Self>
    + Neg<Output = Self>
    + AddAssign
    + SubAssign
    + MulAssign
    + DivAssign
{
    /// The value `x` (in every lane).
    fn splat(x: f64) -> Self;
    /// `(sin x, cos x)`, lane by lane with [`crate::math::trig::sin_cos`] (nop's own,
    /// the same bits in every lane as for one f64).
    fn sin_cos(self) -> (Self, Self);
    /// `|x|`, lane by lane.
    fn abs(self) -> Self;
}
