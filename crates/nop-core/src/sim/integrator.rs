//! The plant ODE and its RK4 step, shared by the simulation and the
//! numerical predictor so that both compute bit-identical trajectories.

use std::ops::Deref;
use std::sync::Arc;

use crate::dynamics::aba::{aba_factor, aba_solve, aba_tree_lanes, aba_unchecked};
use crate::error::{check_len, Result};
use crate::math::lanes::{Lanes, Real, LANES};
use crate::robot::data::Data;
use crate::robot::model::Model;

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

/// RK4's stage buffers for states of one size, and the one RK4 step of nop:
/// the robot's [`Dynamics`], any system's [`crate::system::Flow`] and the
/// batched [`DynamicsLanes`] take their steps here, so all compute the same
/// arithmetic (generic over the scalar, [`Real`]).
#[derive(Clone, Debug)]
pub struct Rk4<T: Real = f64> {
    k1: Vec<T>,
    k2: Vec<T>,
    k3: Vec<T>,
    k4: Vec<T>,
    tmp: Vec<T>,
}

impl<T: Real> Rk4<T> {
    /// Buffers for states of `n` components.
    pub fn new(n: usize) -> Self {
        let zero = T::zero();
        Rk4 { k1: vec![zero; n], k2: vec![zero; n], k3: vec![zero; n], k4: vec![zero; n], tmp: vec![zero; n] }
    }

    /// One RK4 step of length `h` of ẋ = f(x, u) in place on `x`, with a held
    /// input per stage: `u_start` for k1 (at t), `u_mid` for k2 and k3 (at
    /// t + h/2), `u_end` for k4 (at t + h). `f(x, u, dx)` writes f into dx.
    #[inline(always)]
    pub fn step_staged(&mut self, x: &mut [T], h: f64, u_start: &[T], u_mid: &[T], u_end: &[T], mut f: impl FnMut(&[T], &[T], &mut [T])) {
        // The f64 step's constants, in every lane: (0.5 h) k, h k, (h/6)(k1 + 2 k2 + 2 k3 + k4).
        let (half, full, sixth, two) = (T::splat(0.5 * h), T::splat(h), T::splat(h / 6.0), T::splat(2.0));
        f(x, u_start, &mut self.k1);
        for i in 0..x.len() {
            self.tmp[i] = x[i] + half * self.k1[i];
        }
        f(&self.tmp, u_mid, &mut self.k2);
        for i in 0..x.len() {
            self.tmp[i] = x[i] + half * self.k2[i];
        }
        f(&self.tmp, u_mid, &mut self.k3);
        for i in 0..x.len() {
            self.tmp[i] = x[i] + full * self.k3[i];
        }
        f(&self.tmp, u_end, &mut self.k4);
        for i in 0..x.len() {
            x[i] += sixth * (self.k1[i] + two * self.k2[i] + two * self.k3[i] + self.k4[i]);
        }
    }
}

/// What the numerical predictor integrates with: RK4 steps of the plant's
/// step `dt` (held input) or of any length (an input per stage). The robot's
/// [`Dynamics`] and any system's [`crate::system::Flow`] are both, so one
/// predictor body ([`crate::sim::predictor::integrate_line`]) serves both.
pub trait Integrate {
    /// The plant's step, s.
    fn step_length(&self) -> f64;
    /// One step of `dt` with `u` held, in place on `x`.
    fn rk4_step(&mut self, x: &mut [f64], u: &[f64]);
    /// One step of length `h` with an input per stage ([`Rk4::step_staged`]).
    fn rk4_step_staged(&mut self, x: &mut [f64], h: f64, u_start: &[f64], u_mid: &[f64], u_end: &[f64]);
    /// f(x, u) into `dx` (the Picard predictor's evaluations).
    fn derivative(&mut self, x: &[f64], u: &[f64], dx: &mut [f64]);
    /// f(x, u_a) and f(x, u_b) at one state (the robot shares the factorisation between them).
    fn derivative_pair(&mut self, x: &[f64], u_a: &[f64], u_b: &[f64], dx_a: &mut [f64], dx_b: &mut [f64]) {
        self.derivative(x, u_a, dx_a);
        self.derivative(x, u_b, dx_b);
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
    rk4: Rk4,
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
        Dynamics { data: Data::new(&model), tau_net: vec![0.0; model.nv()], model, dt, substeps: 1, dynamics_calls: 0, rk4: Rk4::new(n) }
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
        let (m, d, tau_net) = (&*self.model, &mut self.data, &mut self.tau_net);
        self.rk4.step_staged(x, h, tau_start, tau_mid, tau_end, |x, tau, dx| Self::rhs(m, d, tau_net, x, tau, dx));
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

impl Integrate for Dynamics<'_> {
    #[inline(always)]
    fn step_length(&self) -> f64 {
        self.dt
    }

    #[inline(always)]
    fn rk4_step(&mut self, x: &mut [f64], u: &[f64]) {
        Dynamics::rk4_step(self, x, u)
    }

    #[inline(always)]
    fn rk4_step_staged(&mut self, x: &mut [f64], h: f64, u_start: &[f64], u_mid: &[f64], u_end: &[f64]) {
        Dynamics::rk4_step_staged(self, x, h, u_start, u_mid, u_end)
    }

    #[inline(always)]
    fn derivative(&mut self, x: &[f64], u: &[f64], dx: &mut [f64]) {
        Dynamics::derivative(self, x, u, dx)
    }

    #[inline(always)]
    fn derivative_pair(&mut self, x: &[f64], u_a: &[f64], u_b: &[f64], dx_a: &mut [f64], dx_b: &mut [f64]) {
        Dynamics::derivative_pair(self, x, u_a, u_b, dx_a, dx_b)
    }
}

/// Four robots of one model integrated together: the plant ODE of
/// [`Dynamics`] and its RK4 step, each value a [`Lanes`] of the four robots'
/// values (state i of robot j is `x[i].0[j]`). Lane j's step is
/// bit-identical to [`Dynamics::rk4_step`] on robot j: the same operations
/// in the same order ([`crate::math::lanes`]). On x86-64 with AVX the step runs in
/// 256-bit registers (detected at run time; the results do not change).
#[derive(Clone, Debug)]
pub struct DynamicsLanes<'m> {
    /// The robot (every lane's).
    pub model: ModelRef<'m>,
    /// Step, s.
    pub dt: f64,
    work: LanesWork,
    rk4: Rk4<Lanes>,
}

/// The right-hand side's scratch of [`DynamicsLanes`].
#[derive(Clone, Debug)]
struct LanesWork {
    data: Data<Lanes>,
    tau_net: Vec<Lanes>,
    /// One lane's q̇ and friction torque (plants with joint friction).
    lane_v: Vec<f64>,
    lane_friction: Vec<f64>,
}

impl LanesWork {
    /// `f(X, τ)` of the four robots into `dx` (states `[q, q̇]` of 2nv lanes, τ of nv).
    #[inline(always)]
    fn rhs(&mut self, model: &Model, x: &[Lanes], tau: &[Lanes], dx: &mut [Lanes]) {
        let n = model.nv();
        let (q, v) = x.split_at(n);
        let tau = if model.apply_joint_friction {
            // The friction torque lane by lane, as Dynamics::rhs computes it.
            for lane in 0..LANES {
                for j in 0..n {
                    self.lane_v[j] = v[j].0[lane];
                }
                model.joint_friction(&self.lane_v, &mut self.lane_friction);
                for j in 0..n {
                    self.tau_net[j].0[lane] = tau[j].0[lane] - self.lane_friction[j];
                }
            }
            &self.tau_net[..]
        } else {
            tau
        };
        aba_tree_lanes(model, &mut self.data, q, v, tau);
        dx[..n].copy_from_slice(v);
        dx[n..].copy_from_slice(&self.data.ddq);
    }
}

impl<'m> DynamicsLanes<'m> {
    /// A workspace for four robots of `model` with step `dt`; `ConfigError`
    /// for a model with mimic joints ([`Data::lanes`]).
    pub fn new(model: ModelRef<'m>, dt: f64) -> Result<Self> {
        let data = Data::lanes(&model)?;
        let n = model.nv();
        Ok(DynamicsLanes {
            work: LanesWork { data, tau_net: vec![Lanes::default(); n], lane_v: vec![0.0; n], lane_friction: vec![0.0; n] },
            rk4: Rk4::new(2 * n),
            model,
            dt,
        })
    }

    /// One RK4 step of length `dt` of the four robots with `tau` held, in
    /// place on `x` (2nv lanes; τ nv lanes). `ShapeError` for other lengths.
    pub fn rk4_step(&mut self, x: &mut [Lanes], tau: &[Lanes]) -> Result<()> {
        let n = self.model.nv();
        check_len("x", x.len(), 2 * n)?;
        check_len("tau", tau.len(), n)?;
        let (model, work) = (&*self.model, &mut self.work);
        self.rk4.step_staged(x, self.dt, tau, tau, tau, |x, tau, dx| work.rhs(model, x, tau, dx));
        Ok(())
    }

    /// One RK4 step of length `h` of the four robots with an input per stage,
    /// in place on `x`: lane j is [`Dynamics::rk4_step_staged`] on robot j bit
    /// for bit. `ShapeError` for other lengths.
    pub fn rk4_step_staged(&mut self, x: &mut [Lanes], h: f64, tau_start: &[Lanes], tau_mid: &[Lanes], tau_end: &[Lanes]) -> Result<()> {
        let n = self.model.nv();
        check_len("x", x.len(), 2 * n)?;
        for tau in [tau_start, tau_mid, tau_end] {
            check_len("tau", tau.len(), n)?;
        }
        self.step_staged_unchecked(x, h, tau_start, tau_mid, tau_end);
        Ok(())
    }

    /// [`Dynamics::rk4_step`] of a workspace with `substeps` sub-steps (and step `dt`), lane by
    /// lane, with `tau` held: one step of `dt`, or `substeps` steps of dt/substeps.
    /// `ShapeError` for other lengths.
    pub fn rk4_step_substeps(&mut self, x: &mut [Lanes], tau: &[Lanes], substeps: usize) -> Result<()> {
        let n = self.model.nv();
        check_len("x", x.len(), 2 * n)?;
        check_len("tau", tau.len(), n)?;
        self.substeps_unchecked(x, tau, substeps);
        Ok(())
    }

    /// [`rk4_step_substeps`](Self::rk4_step_substeps) without the length checks.
    #[inline]
    pub(crate) fn substeps_unchecked(&mut self, x: &mut [Lanes], tau: &[Lanes], substeps: usize) {
        // Dynamics::rk4_step's arithmetic: h = dt, or dt / substeps repeated.
        if substeps <= 1 {
            self.step_staged_unchecked(x, self.dt, tau, tau, tau);
        } else {
            let h = self.dt / substeps as f64;
            for _ in 0..substeps {
                self.step_staged_unchecked(x, h, tau, tau, tau);
            }
        }
    }

    /// [`rk4_step_staged`](Self::rk4_step_staged) without the length checks.
    #[inline]
    pub(crate) fn step_staged_unchecked(&mut self, x: &mut [Lanes], h: f64, tau_start: &[Lanes], tau_mid: &[Lanes], tau_end: &[Lanes]) {
        let (model, work) = (&*self.model, &mut self.work);
        self.rk4.step_staged(x, h, tau_start, tau_mid, tau_end, |x, tau, dx| work.rhs(model, x, tau, dx));
    }
}
