//! The arithmetic below the dynamics: the scalar trait ([`real`]), four
//! robots in SIMD lanes ([`lanes`]), nop's own sine and cosine ([`trig`]) and
//! the spatial vectors ([`spatial`]).

pub mod lanes;
pub mod real;
pub mod spatial;
pub mod trig;
