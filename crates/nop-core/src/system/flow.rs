//! RK4 for any [`System`]: the generic loop, its plant and its predictors
//! step through [`Rk4`], the step [`crate::sim::Dynamics`] takes too (so a
//! robot gives bit-identical trajectories through either).

use crate::sim::integrator::{Integrate, Rk4};
use crate::system::System;

/// A system with its workspace, a step and RK4 scratch, all sized once.
pub struct Flow<'s, S: System> {
    /// The system.
    pub system: &'s S,
    /// Its scratch (also the controller's).
    pub work: S::Work,
    /// Step, s.
    pub dt: f64,
    /// Right-hand-side evaluations so far.
    pub rhs_calls: u64,
    rk4: Rk4,
}

impl<'s, S: System> Flow<'s, S> {
    /// A workspace for `system` with step `dt`.
    pub fn new(system: &'s S, dt: f64) -> Self {
        let n = system.state_dim();
        Flow { system, work: system.workspace(), dt, rhs_calls: 0, rk4: Rk4::new(n) }
    }

    /// One RK4 step of `dt` with `u` held, in place on `x`.
    #[inline]
    pub fn rk4_step(&mut self, x: &mut [f64], u: &[f64]) {
        self.rk4_step_staged(x, self.dt, u, u, u);
    }

    /// One RK4 step of length `h` with a held input per stage (`u_start` for
    /// k1, `u_mid` for k2 and k3, `u_end` for k4), in place on `x`.
    #[inline]
    pub fn rk4_step_staged(&mut self, x: &mut [f64], h: f64, u_start: &[f64], u_mid: &[f64], u_end: &[f64]) {
        self.rhs_calls += 4;
        let (s, w) = (self.system, &mut self.work);
        self.rk4.step_staged(x, h, u_start, u_mid, u_end, |x, u, dx| s.rhs(w, x, u, dx));
    }

    /// f(x, u) into `dx`, with this flow's scratch.
    #[inline]
    pub fn derivative(&mut self, x: &[f64], u: &[f64], dx: &mut [f64]) {
        self.rhs_calls += 1;
        self.system.rhs(&mut self.work, x, u, dx);
    }

    /// κ(x, t) into `u`, with this flow's scratch.
    #[inline]
    pub fn control(&mut self, x: &[f64], t: f64, u: &mut [f64]) {
        self.system.control(&mut self.work, x, t, u);
    }
}

impl<S: System> Integrate for Flow<'_, S> {
    #[inline(always)]
    fn step_length(&self) -> f64 {
        self.dt
    }

    #[inline(always)]
    fn rk4_step(&mut self, x: &mut [f64], u: &[f64]) {
        Flow::rk4_step(self, x, u)
    }

    #[inline(always)]
    fn rk4_step_staged(&mut self, x: &mut [f64], h: f64, u_start: &[f64], u_mid: &[f64], u_end: &[f64]) {
        Flow::rk4_step_staged(self, x, h, u_start, u_mid, u_end)
    }

    #[inline(always)]
    fn derivative(&mut self, x: &[f64], u: &[f64], dx: &mut [f64]) {
        Flow::derivative(self, x, u, dx)
    }
}
