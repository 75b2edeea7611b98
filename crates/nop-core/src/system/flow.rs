//! RK4 for any [`System`]: the one step the generic loop, its plant and its
//! predictors share, with the arithmetic of [`crate::sim::Dynamics`] (so a
//! robot gives bit-identical trajectories through either).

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
    k1: Vec<f64>,
    k2: Vec<f64>,
    k3: Vec<f64>,
    k4: Vec<f64>,
    tmp: Vec<f64>,
}

impl<'s, S: System> Flow<'s, S> {
    /// A workspace for `system` with step `dt`.
    pub fn new(system: &'s S, dt: f64) -> Self {
        let n = system.state_dim();
        Flow {
            system,
            work: system.workspace(),
            dt,
            rhs_calls: 0,
            k1: vec![0.0; n],
            k2: vec![0.0; n],
            k3: vec![0.0; n],
            k4: vec![0.0; n],
            tmp: vec![0.0; n],
        }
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
        s.rhs(w, x, u_start, &mut self.k1);
        for i in 0..x.len() {
            self.tmp[i] = x[i] + 0.5 * h * self.k1[i];
        }
        s.rhs(w, &self.tmp, u_mid, &mut self.k2);
        for i in 0..x.len() {
            self.tmp[i] = x[i] + 0.5 * h * self.k2[i];
        }
        s.rhs(w, &self.tmp, u_mid, &mut self.k3);
        for i in 0..x.len() {
            self.tmp[i] = x[i] + h * self.k3[i];
        }
        s.rhs(w, &self.tmp, u_end, &mut self.k4);
        for i in 0..x.len() {
            x[i] += h / 6.0 * (self.k1[i] + 2.0 * self.k2[i] + 2.0 * self.k3[i] + self.k4[i]);
        }
    }

    /// κ(x, t) into `u`, with this flow's scratch.
    #[inline]
    pub fn control(&mut self, x: &[f64], t: f64, u: &mut [f64]) {
        self.system.control(&mut self.work, x, t, u);
    }
}
