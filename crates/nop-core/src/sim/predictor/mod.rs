//! Predictors: estimates of the future state X(t + D) from a measurement and
//! the inputs already in the delay line, behind one trait.

mod case1;
mod case2;
mod guard;
mod none;
mod numerical;
mod picard;
pub mod registry;
mod residual;

pub use case1::Case1Predictor;
pub use case2::Case2Predictor;
pub use guard::GuardedPredictor;
pub use none::NoPrediction;
pub use numerical::NumericalPredictor;
pub use picard::PicardPredictor;
pub use registry::{make_predictor, MadePredictor, ModelSource, PREDICTORS, SYSTEM_PREDICTORS};
pub use residual::ResidualPredictor;

use crate::error::Result;
use crate::math::lanes::{Lanes, LANES};
use crate::neural::ModelCard;
use crate::robot::model::Model;
use crate::sim::config::SimConfig;
use crate::sim::delay_line::DelayLine;
use crate::sim::integrator::{Dynamics, DynamicsLanes, Integrate};
use crate::sim::reference::Reference;
use crate::system::{Flow, System};

/// What a predictor predicts for: the robot's [`Model`] (the robot loop of
/// [`crate::sim::simulate()`], its flow the robot's [`Dynamics`]) or any
/// [`System`] (the generic loop of [`crate::system`], its flow a
/// [`Flow<S>`](crate::system::Flow)). One [`Predictor`] trait serves both
/// through this parameter: each predictor is written once, generic over the
/// plant, and each loop runs it monomorphised on its own flow (no trait
/// object between the predictor and the integrator, so the robot's hot path
/// is the code it was before the two traits became one).
pub trait Plant {
    /// The integrator Ẑ flows with (RK4 steps, right-hand-side evaluations).
    type Flow<'a>: Integrate
    where
        Self: 'a;

    /// Name for errors: the robot's or the system's.
    fn plant_name(&self) -> &str;

    /// State size (2nv for a robot).
    fn state_len(&self) -> usize;

    /// Input size (nv for a robot).
    fn input_len(&self) -> usize;

    /// The robot, for the predictors that need joints and a joint reference
    /// (Case 1); `None` for a system that is not a robot.
    fn robot(&self) -> Option<&Model>;

    /// Refuse a model card trained for another plant or experiment (a `Config` error naming the field).
    fn check_card(&self, card: &ModelCard, config: &SimConfig, case: u8) -> Result<()>;
}

impl Plant for Model {
    type Flow<'a> = Dynamics<'a>;

    fn plant_name(&self) -> &str {
        &self.name
    }

    fn state_len(&self) -> usize {
        2 * self.nv()
    }

    fn input_len(&self) -> usize {
        self.nv()
    }

    fn robot(&self) -> Option<&Model> {
        Some(self)
    }

    fn check_card(&self, card: &ModelCard, config: &SimConfig, case: u8) -> Result<()> {
        card.check(self, config, case)
    }
}

impl<S: System> Plant for S {
    type Flow<'a>
        = Flow<'a, S>
    where
        S: 'a;

    fn plant_name(&self) -> &str {
        self.name()
    }

    fn state_len(&self) -> usize {
        self.state_dim()
    }

    fn input_len(&self) -> usize {
        self.input_dim()
    }

    fn robot(&self) -> Option<&Model> {
        System::robot(self).map(|(model, _)| model)
    }

    fn check_card(&self, card: &ModelCard, config: &SimConfig, case: u8) -> Result<()> {
        match System::robot(self) {
            // A robot as a system (`RigidBody`) runs the robot's model cards.
            Some((model, _)) => card.check(model, config, case),
            None => card.check_system(self, config, case),
        }
    }
}

/// What a closed loop asks of a predictor, for the robot (`P` = [`Model`],
/// the default: `dyn Predictor` is the robot's) or any [`System`] (`P` = the
/// system).
///
/// At a sample time T_i, [`predict`](Predictor::predict) maps the measurement
/// X(T_i) and the delay line (the N inputs U(T_i − D) … U(T_i − dt), oldest
/// first, that the plant will still receive) to Ẑ(T_i) ≈ X(T_i + D). Between
/// samples, [`advance`](Predictor::advance) moves Ẑ one step; the default is
/// the numerical flow `Z_{k+1} = RK4(Z_k, u_k)` under the input just commanded.
///
/// Every predictor implements it for every plant; one that cannot serve a
/// plant says why in [`prepare`](Predictor::prepare) (Case 1 needs a robot's
/// joint reference). Calling `predict` on a concrete predictor (not through
/// `dyn Predictor`) names the plant when the flow alone cannot:
/// `Predictor::<Model>::predict(&mut p, &mut dynamics, ...)`
/// ([`NumericalPredictor::predict`] is inherent and generic over the flow).
pub trait Predictor<P: Plant = Model> {
    /// Short name recorded in results.
    fn name(&self) -> &str;

    /// Whether the controller should act on Ẑ against the reference at t + D
    /// (delay compensation) rather than at t.
    fn compensates(&self) -> bool {
        true
    }

    /// Called once before the first step with the simulation it will serve:
    /// neural predictors check their model card here and keep the reference.
    /// `reference` is `None` when the controller gets its setpoints call by
    /// call or is the user's own ([`crate::sim::Compensator`]), or for a
    /// system that has no joint reference; a predictor that reads the
    /// reference (Case 1) refuses that.
    fn prepare(&mut self, plant: &P, config: &SimConfig, reference: Option<&Reference>) -> Result<()> {
        let _ = (plant, config, reference);
        Ok(())
    }

    /// Ẑ(T_i) into `z` (length n, 2nv for a robot) from `measurement` (length n) at time `t`.
    fn predict(&mut self, flow: &mut P::Flow<'_>, measurement: &[f64], history: &DelayLine, t: f64, z: &mut [f64]) -> Result<()>;

    /// Advance Ẑ by one step under the commanded input `u` (length m, nv for
    /// a robot); `since` counts steps since the last sample (1 right after it).
    fn advance(&mut self, flow: &mut P::Flow<'_>, z: &mut [f64], u: &[f64], since: usize) -> Result<()> {
        let _ = since;
        flow.rk4_step(z, u);
        Ok(())
    }

    /// Whether it predicts under a time-varying delay (`SimConfig::delay_variation`):
    /// its delay line then holds the σ_k − k inputs the plant receives before
    /// the newest command arrives, a number that varies (see `sim::delay`).
    /// Predictors trained on a fixed N say no, and the loop refuses the run.
    fn handles_varying_delay(&self) -> bool {
        false
    }

    /// Steps past t + D at which the predictor reads the reference (Case 1:
    /// its horizon H); a tabulated reference must cover them.
    fn reference_lookahead_steps(&self) -> usize {
        0
    }

    /// Remarks for the result (fallbacks taken, iterations used, ...).
    fn notes(&self) -> Vec<String> {
        Vec::new()
    }

    /// Counts and figures for the result, by name (a guard's fallbacks, ...).
    fn stats(&self) -> Vec<(&'static str, f64)> {
        Vec::new()
    }

    /// Per-sample series for the result, by name (one value per sample).
    fn series(&self) -> Vec<(&'static str, &[f64])> {
        Vec::new()
    }
}

/// The first three moments of the held inputs over `[lo, hi)` (in plant
/// steps from the oldest input of `history`; input i is held over [i, i + 1)):
/// `m[p] = (1/H^{p+1}) ∫ (s − lo)^p u(s) ds` for p = 0, 1, 2, with H = hi − lo,
/// each of length nv. A constant input u gives u, u/2, u/3. The coarse
/// classical predictors feed their stages from these.
pub fn input_moments(history: &DelayLine, lo: f64, hi: f64, m0: &mut [f64], m1: &mut [f64], m2: &mut [f64]) {
    m0.fill(0.0);
    m1.fill(0.0);
    m2.fill(0.0);
    let span = hi - lo;
    if span <= 0.0 || history.is_empty() {
        return;
    }
    let first = lo.floor().max(0.0) as usize;
    let last = (hi.ceil() as usize).min(history.len());
    for i in first..last {
        // The overlap of input i with the window, in units of H from lo.
        let (a, b) = ((lo.max(i as f64) - lo) / span, (hi.min(i as f64 + 1.0) - lo) / span);
        if b <= a {
            continue;
        }
        let (w0, w1, w2) = (b - a, (b * b - a * a) / 2.0, (b * b * b - a * a * a) / 3.0);
        for (j, u) in history.get(i).iter().enumerate() {
            m0[j] += w0 * u;
            m1[j] += w1 * u;
            m2[j] += w2 * u;
        }
    }
}

/// The stage inputs of the coarse numerical predictor, sized once.
#[derive(Clone, Debug, Default)]
pub struct StageInputs {
    u_start: Vec<f64>,
    u_mid: Vec<f64>,
    u_end: Vec<f64>,
}

impl StageInputs {
    /// Buffers for inputs of `m` components (nothing is allocated when they are already that size).
    pub fn resize(&mut self, m: usize) {
        for buf in [&mut self.u_start, &mut self.u_mid, &mut self.u_end] {
            buf.resize(m, 0.0);
        }
    }
}

/// `P_i(0)` of the numerical predictor for any system ([`NumericalPredictor`]
/// documents the scheme): `z` starts at the measurement and is integrated over
/// the inputs of `history` by RK4 steps of `steps` plant steps, one at the
/// plant's own step when `steps` is 1, the held inputs of a coarse step
/// entering through their moments ([`input_moments`]) as stage inputs.
pub fn integrate_line<F: Integrate>(flow: &mut F, steps: usize, stage: &mut StageInputs, history: &DelayLine, z: &mut [f64]) {
    if steps <= 1 {
        for i in 0..history.len() {
            flow.rk4_step(z, history.get(i));
        }
        return;
    }
    let n = history.len();
    stage.resize(history.width());
    let mut start = 0;
    while start < n {
        let end = (start + steps).min(n);
        coarse_stage_inputs(history, start, end, stage);
        let h = (end - start) as f64 * flow.step_length();
        flow.rk4_step_staged(z, h, &stage.u_start, &stage.u_mid, &stage.u_end);
        start = end;
    }
}

/// The stage inputs of the coarse step over the held inputs `start..end` of `history` (plant
/// steps from its oldest) into `stage` (sized for the line's width): the moments, then
/// ū₁ = 6μ₀ − 18μ₁ + 12μ₂, ū₂₃ = 6(μ₁ − μ₂), ū₄ = 12μ₂ − 6μ₁ in place ([`NumericalPredictor`]).
#[inline]
fn coarse_stage_inputs(history: &DelayLine, start: usize, end: usize, stage: &mut StageInputs) {
    input_moments(history, start as f64, end as f64, &mut stage.u_start, &mut stage.u_mid, &mut stage.u_end);
    for j in 0..history.width() {
        let (m0, m1, m2) = (stage.u_start[j], stage.u_mid[j], stage.u_end[j]);
        stage.u_start[j] = 6.0 * m0 - 18.0 * m1 + 12.0 * m2;
        stage.u_mid[j] = 6.0 * (m1 - m2);
        stage.u_end[j] = 12.0 * m2 - 6.0 * m1;
    }
}

/// The scratch of [`integrate_lines`]: one line's stage inputs, and the four lines' in lanes
/// (the inputs of a step at the plant's step in the first), sized once for inputs of `m`.
#[derive(Clone, Debug)]
pub(crate) struct LaneStage {
    one: StageInputs,
    lanes: [Vec<Lanes>; 3],
}

impl LaneStage {
    pub(crate) fn new(m: usize) -> Self {
        let mut one = StageInputs::default();
        one.resize(m);
        LaneStage { one, lanes: std::array::from_fn(|_| vec![Lanes::default(); m]) }
    }
}

/// [`integrate_line`] of four robots of one model at once, for the robot's flow
/// (`flow`: the lanes of a [`Dynamics`] of step `flow.dt` and `substeps` sub-steps): lane j of
/// `z` (2nv lanes, robot j's measurement on entry) is integrated over `lines[j]` by RK4 steps of
/// `steps` plant steps as `integrate_line` integrates it, bit for bit (the same stage inputs,
/// the same operations in each lane). The lines are of one length and width (nv).
pub(crate) fn integrate_lines(
    flow: &mut DynamicsLanes<'_>,
    substeps: usize,
    steps: usize,
    stage: &mut LaneStage,
    lines: &[&DelayLine; LANES],
    z: &mut [Lanes],
) {
    let n = lines[0].len();
    debug_assert!(lines.iter().all(|l| l.len() == n && l.width() == lines[0].width()));
    if steps <= 1 {
        for i in 0..n {
            for (lane, line) in lines.iter().enumerate() {
                for (u, v) in stage.lanes[0].iter_mut().zip(line.get(i)) {
                    u.0[lane] = *v;
                }
            }
            flow.substeps_unchecked(z, &stage.lanes[0], substeps);
        }
        return;
    }
    let mut start = 0;
    while start < n {
        let end = (start + steps).min(n);
        for (lane, line) in lines.iter().enumerate() {
            coarse_stage_inputs(line, start, end, &mut stage.one);
            let one = [&stage.one.u_start, &stage.one.u_mid, &stage.one.u_end];
            for (to, from) in stage.lanes.iter_mut().zip(one) {
                for (u, v) in to.iter_mut().zip(from) {
                    u.0[lane] = *v;
                }
            }
        }
        let h = (end - start) as f64 * flow.dt;
        let [u_start, u_mid, u_end] = &stage.lanes;
        flow.step_staged_unchecked(z, h, u_start, u_mid, u_end);
        start = end;
    }
}

/// The delay line as the operators' `input_history` (N × nv, oldest first, f32).
pub(crate) fn fill_history(history: &DelayLine, buf: &mut [f32]) {
    let n = if history.is_empty() { 0 } else { buf.len() / history.len() };
    for i in 0..history.len() {
        for (d, s) in buf[i * n..(i + 1) * n].iter_mut().zip(history.get(i)) {
            *d = *s as f32;
        }
    }
}

/// A boxed or borrowed predictor is a predictor (for the same plant): the compensator owns a
/// `Box<dyn Predictor + Send>` in a long-lived loop and borrows a
/// `&mut dyn Predictor` in [`crate::sim::simulate::run_loop`].
macro_rules! forward_predictor {
    ($($ty:ty),*) => {$(
        impl<P: Plant, T: Predictor<P> + ?Sized> Predictor<P> for $ty {
            #[inline(always)]
            fn name(&self) -> &str {
                (**self).name()
            }
            #[inline(always)]
            fn compensates(&self) -> bool {
                (**self).compensates()
            }
            fn prepare(&mut self, plant: &P, config: &SimConfig, reference: Option<&Reference>) -> Result<()> {
                (**self).prepare(plant, config, reference)
            }
            #[inline(always)]
            fn predict(&mut self, flow: &mut P::Flow<'_>, measurement: &[f64], history: &DelayLine, t: f64, z: &mut [f64]) -> Result<()> {
                (**self).predict(flow, measurement, history, t, z)
            }
            #[inline(always)]
            fn advance(&mut self, flow: &mut P::Flow<'_>, z: &mut [f64], u: &[f64], since: usize) -> Result<()> {
                (**self).advance(flow, z, u, since)
            }
            fn handles_varying_delay(&self) -> bool {
                (**self).handles_varying_delay()
            }
            fn reference_lookahead_steps(&self) -> usize {
                (**self).reference_lookahead_steps()
            }
            fn notes(&self) -> Vec<String> {
                (**self).notes()
            }
            fn stats(&self) -> Vec<(&'static str, f64)> {
                (**self).stats()
            }
            fn series(&self) -> Vec<(&'static str, &[f64])> {
                (**self).series()
            }
        }
    )*};
}

forward_predictor!(Box<T>, &mut T);
