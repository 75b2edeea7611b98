//! The plant ODE and its RK4 step, shared by the simulation and the
//! numerical predictor so that both compute bit-identical trajectories.

use std::ops::Deref;
use std::sync::Arc;

use crate::data::Data;
use crate::dynamics::aba::{aba_factor, aba_solve, aba_unchecked};
use crate::model::Model;

/// A model borrowed for a run, or shared (an [`Arc`]) by a workspace that
/// must own what it integrates, such as a long-lived
/// [`Compensator`](crate::sim::Compensator) in another thread.
#[derive(Clone, Debug)]
pub enum ModelRef<'m> {
    /// Borrowed for the lifetime `'m`.
    Borrowed(&'m Model),
    /// Shared ownership.
    Shared(Arc<Model>),
    /// Owned: a model that changes as it runs (online adaptation).
    Owned(Box<Model>),
}

impl ModelRef<'_> {
    /// The model, made owned first (a copy, once) when it is borrowed or shared.
    pub fn to_mut(&mut self) -> &mut Model {
        if !matches!(self, ModelRef::Owned(_)) {
            *self = ModelRef::Owned(Box::new((**self).clone()));
        }
        match self {
            ModelRef::Owned(m) => m,
            _ => unreachable!("made owned above"),
        }
    }
}

impl Deref for ModelRef<'_> {
    type Target = Model;

    #[inline(always)]
    fn deref(&self) -> &Model {
        match self {
            ModelRef::Borrowed(m) => m,
            ModelRef::Shared(m) => m,
            ModelRef::Owned(m) => m,
        }
    }
}

/// Everything one thread needs to integrate the robot: the model, a `Data`
/// workspace and RK4 scratch, all sized once.
#[derive(Clone, Debug)]
pub struct Dynamics<'m> {
    /// The robot.
    pub model: ModelRef<'m>,
    /// Its workspace.
    pub data: Data,
    /// Step, s.
    pub dt: f64,
    /// RK4 sub-steps per [`rk4_step`](Self::rk4_step) (1: one step of `dt`).
    /// A model that applies stiff joint friction needs several
    /// ([`Model::stable_substeps`]); the compensator sets them for its model.
    pub substeps: usize,
    /// Forward-dynamics evaluations so far (ABA calls; a shared-factorisation
    /// pair counts as 2): the classical predictors' cost in machine-free units.
    pub dynamics_calls: u64,
    k1: Vec<f64>,
    k2: Vec<f64>,
    k3: Vec<f64>,
    k4: Vec<f64>,
    tmp: Vec<f64>,
    /// The input less the joint friction torque (plants with friction only).
    tau_net: Vec<f64>,
}

impl<'m> Dynamics<'m> {
    /// A workspace for `model` with step `dt`.
    pub fn new(model: &'m Model, dt: f64) -> Self {
        Dynamics::with_model(ModelRef::Borrowed(model), dt)
    }

    /// A workspace for a borrowed or shared model with step `dt`.
    pub fn with_model(model: ModelRef<'m>, dt: f64) -> Self {
        let n = 2 * model.nv();
        Dynamics {
            data: Data::new(&model),
            tau_net: vec![0.0; model.nv()],
            model,
            dt,
            substeps: 1,
            dynamics_calls: 0,
            k1: vec![0.0; n],
            k2: vec![0.0; n],
            k3: vec![0.0; n],
            k4: vec![0.0; n],
            tmp: vec![0.0; n],
        }
    }

    /// Plant right-hand side `f(X, τ) = [q̇, ABA(q, q̇, τ − τ_f(q̇))]` for
    /// `X = [q, q̇]`; τ_f is the joint friction of a plant that applies it
    /// (`Model::with_joint_friction`), zero otherwise.
    #[inline(always)]
    pub(crate) fn rhs(model: &Model, data: &mut Data, tau_net: &mut [f64], x: &[f64], tau: &[f64], dx: &mut [f64]) {
        let n = model.nv();
        let (q, v) = x.split_at(n);
        if model.apply_joint_friction {
            model.joint_friction(v, tau_net);
            for j in 0..n {
                tau_net[j] = tau[j] - tau_net[j];
            }
            aba_unchecked(model, data, q, v, tau_net);
        } else {
            aba_unchecked(model, data, q, v, tau);
        }
        dx[..n].copy_from_slice(v);
        dx[n..].copy_from_slice(&data.ddq);
    }

    /// One classical RK4 step of length `dt` with `tau` held (zero-order hold),
    /// in place on `x` (length 2nv): `substeps` steps of dt/substeps when set.
    #[inline]
    pub fn rk4_step(&mut self, x: &mut [f64], tau: &[f64]) {
        // The same arithmetic as the staged step with one input: bit-identical.
        if self.substeps <= 1 {
            self.rk4_step_staged(x, self.dt, tau, tau, tau);
        } else {
            let h = self.dt / self.substeps as f64;
            for _ in 0..self.substeps {
                self.rk4_step_staged(x, h, tau, tau, tau);
            }
        }
    }

    /// One RK4 step of length `h` (any multiple of dt) with a different held
    /// input per stage: `tau_start` for k1 (at t), `tau_mid` for k2 and k3
    /// (at t + h/2), `tau_end` for k4 (at t + h); in place on `x`.
    #[inline]
    pub fn rk4_step_staged(&mut self, x: &mut [f64], h: f64, tau_start: &[f64], tau_mid: &[f64], tau_end: &[f64]) {
        self.dynamics_calls += 4;
        let (m, d) = (&*self.model, &mut self.data);
        Self::rhs(m, d, &mut self.tau_net, x, tau_start, &mut self.k1);
        for i in 0..x.len() {
            self.tmp[i] = x[i] + 0.5 * h * self.k1[i];
        }
        Self::rhs(m, d, &mut self.tau_net, &self.tmp, tau_mid, &mut self.k2);
        for i in 0..x.len() {
            self.tmp[i] = x[i] + 0.5 * h * self.k2[i];
        }
        Self::rhs(m, d, &mut self.tau_net, &self.tmp, tau_mid, &mut self.k3);
        for i in 0..x.len() {
            self.tmp[i] = x[i] + h * self.k3[i];
        }
        Self::rhs(m, d, &mut self.tau_net, &self.tmp, tau_end, &mut self.k4);
        for i in 0..x.len() {
            x[i] += h / 6.0 * (self.k1[i] + 2.0 * self.k2[i] + 2.0 * self.k3[i] + self.k4[i]);
        }
    }

    /// `f(X, τ)` into `dx`.
    #[inline]
    pub fn derivative(&mut self, x: &[f64], tau: &[f64], dx: &mut [f64]) {
        self.dynamics_calls += 1;
        Self::rhs(&self.model, &mut self.data, &mut self.tau_net, x, tau, dx);
    }

    /// `f(X, τ_a)` and `f(X, τ_b)` at one state, sharing the articulated-body
    /// factorisation (about 60 % of the cost of two calls).
    #[inline]
    pub fn derivative_pair(&mut self, x: &[f64], tau_a: &[f64], tau_b: &[f64], dx_a: &mut [f64], dx_b: &mut [f64]) {
        self.dynamics_calls += 2;
        let n = self.model.nv();
        let (q, v) = x.split_at(n);
        if self.model.apply_joint_friction {
            // Two full calls, each subtracting the friction (no shared factorisation).
            self.dynamics_calls -= 2;
            self.derivative(x, tau_a, dx_a);
            self.derivative(x, tau_b, dx_b);
            return;
        }
        aba_factor(&self.model, &mut self.data, q, v);
        aba_solve(&self.model, &mut self.data, tau_a);
        dx_a[..n].copy_from_slice(v);
        dx_a[n..].copy_from_slice(&self.data.ddq);
        aba_solve(&self.model, &mut self.data, tau_b);
        dx_b[..n].copy_from_slice(v);
        dx_b[n..].copy_from_slice(&self.data.ddq);
    }
}
