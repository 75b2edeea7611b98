//! N delayed arms stepped together: the core of nop's Gymnasium environments
//! (`nop.gym`), one call for all of them, in parallel, with no Python per arm.
//!
//! Each arm is nop's own loop (`simulate::run_loop`) opened up at the command:
//! nop's RK4 plant, the delay line that brings each input D later, the
//! measurements on nop's sampling schedule with nop's noise, and (for Ẑ or a
//! correction policy) a [`Compensator`] in predict-only mode on the model.
//! One env step is `action_repeat` control ticks. At tick k the policy's
//! action gives u_k: the torque itself (clipped at the torque limits) or, with
//! `residual`, a correction added to nop's computed torque κ(Ẑ_k, t_k + D)
//! (the sum clipped); u_k enters the line, the input leaving it (plus torque
//! noise) drives the plant over [t_k, t_{k+1}]; then, if t_{k+1} is a sample
//! time, the noisy measurement arrives and the compensator predicts.
//!
//! With `residual` and a zero action every arm reproduces
//! `simulate(predictor = numerical)` bit for bit: the same streams (initial
//! state, schedule, measurement and torque noise from (seed, index)), the
//! same operations in the same order.
//!
//! **Observation** (float64, [`VecEnv::layout`]): the latest measurement
//! [q, q̇] (2nv), its age (s), the desired [q_d, q̇_d, q̈_d] at t_k + D (3nv,
//! when the input sent now acts), the inputs still in flight, oldest first
//! (N·nv, with `observe_inputs`: what makes the delayed problem Markov), and
//! Ẑ(t_k) ≈ X(t_k + D) (2nv, with `observe_prediction`).
//!
//! **Reward**: −|X(t_{k+1}) − X_d(t_{k+1})| (the tracking error over q and q̇
//! as `SimResult::tracking_error`, summed over the step's ticks).
//! **Termination**: the plant's or Ẑ's |q̇| beyond `config.max_velocity` (or a
//! non-finite Ẑ); the reward then also loses `termination_cost` per tick left
//! in the episode. A non-finite plant state terminates that arm's episode alone, with the
//! same cost, its reason in [`VecEnv::divergence`]; the other arms step on.
//! **Truncation**: at `config.duration`.
//! **Auto-reset** (Gymnasium's next-step mode): the step after an arm's episode
//! ended resets that arm (its action ignored, reward 0, neither flag set).
//!
//! **Batched plants**: the arms step in groups of four whose plants take
//! their RK4 step together ([`DynamicsLanes`]: one batched ABA for four arms,
//! in AVX registers where the CPU has them), each lane bit-identical to the
//! arm's own step; an arm's ticks, resets and errors stay its own. A plant
//! with mimic joints steps one arm at a time. So does Ẑ (`Group::flow_predictions`): at a tick,
//! the arms of a group whose Ẑ flows one step under the last input take that RK4 step together
//! on the model's lanes, and the arms measured at that tick integrate their delay lines together
//! (the numerical predictor's steps, each lane its own line and stage inputs); an arm alone in
//! its work (the only one measured at its tick, as usual on the paper's schedule) is flowed by
//! its own compensator. Every lane is bit-identical to the arm's own compensator
//! ([`VecEnv::flow_counts`] counts both kinds). The reference the reward and
//! the observation read is tabulated once per environment (at t_k and
//! t_k + D, as the arms would evaluate it).
//!
//! **Seeding**: episode e of arm i draws every stream from nop's (seed,
//! first_index + i + e·2³²): episode 0 of arm i is rollout i of the seed, and
//! results do not depend on the number of threads. Steps allocate nothing,
//! auto-resets included (`tests/no_alloc.rs`).

use std::sync::Arc;

use crate::declare_params;
use crate::error::{NopError, Result};
use crate::limits::check_threads;
use crate::math::lanes::{Lanes, LANES};
use crate::robot::data::Data;
use crate::robot::model::Model;
use crate::sim::compensator::{Compensator, CompensatorOptions};
use crate::sim::config::SimConfig;
use crate::sim::controlled::check_state;
use crate::sim::controller::{holding_torque, ComputedTorque};
use crate::sim::delay_estimate::DelayEstimateOptions;
use crate::sim::delay_line::DelayLine;
use crate::sim::episode::{EpisodeIo, EpisodeStart};
use crate::sim::integrator::{Dynamics, DynamicsLanes, ModelRef};
use crate::sim::plant_delay::{PlantChannel, PlantDelay};
use crate::sim::predictor::{integrate_lines, LaneStage, NumericalPredictor};
use crate::sim::reference::Reference;
use crate::sim::rng::{stream_rng, uniform, Stream};
use crate::sim::sampling::Sampling;
use crate::sim::simulate::initial_state_into;
use crate::sim::team::{Shares, Team};

/// Episode e of arm i draws from the stream index first_index + i + e·EPISODE_STRIDE.
pub const EPISODE_STRIDE: u64 = 1 << 32;

/// The fields of [`EnvOptions`], declared once (see [`crate::sim_config_fields`]).
#[macro_export]
macro_rules! env_options_fields {
    ($callback:ident ! { $($extra:tt)* }) => {
        $callback! {
            { $($extra)* }
            /// The action is a torque correction added to nop's computed torque on Ẑ
            /// (κ(Ẑ, t + D), the sum clipped at the torque limits); false: the action is
            /// the joint torque itself, clipped at the torque limits.
            residual: bool = false, "-";
            /// Control ticks (of dt) per env step; the action is held over them.
            action_repeat: usize = 1, "-";
            /// Observe the inputs still in flight (the delay line, N·nv values).
            observe_inputs: bool = true, "-";
            /// Observe Ẑ(t) ≈ X(t + D), the numerical predictor's (config.predictor_step), 2nv values.
            observe_prediction: bool = false, "-";
            /// On termination the reward also loses this for every tick left in the episode
            /// (as if the tracking error stayed at this value: ending early never pays).
            termination_cost: f64 = 10.0, "rad, rad/s";
            /// Randomised delays (with `max_delay` > 0): each arm's plant draws its input
            /// delay per episode uniformly from the whole ticks of [min_delay, max_delay],
            /// never told; Ẑ and the residual's κ then come from the compensator estimating
            /// it within that range (`config.delay` its first guess).
            min_delay: f64 = 0.0, "s";
            /// The range's high end; 0: every arm's delay is `config.delay`.
            max_delay: f64 = 0.0, "s";
        }
    };
}

env_options_fields!(declare_params! {
    /// What an environment's arms observe, how its action acts and what its reward costs.
    pub struct EnvOptions;
    what = "environment options";
});

/// What every arm shares, read-only while they step.
#[derive(Debug)]
struct Shared {
    model: Arc<Model>,
    plant: Arc<Model>,
    config: SimConfig,
    sampling: Sampling,
    reference: Reference,
    options: EnvOptions,
    limits: Vec<f64>,
    sigma: Vec<f64>,
    seed: u64,
    steps: usize,
    /// The line's length in the observation: D/dt, or max_delay/dt with randomised delays.
    delay_steps: usize,
    /// Randomised delays: the whole ticks each arm draws from (inclusive).
    delay_draw: Option<(usize, usize)>,
    /// [q_d, q̇_d, q̈_d] at t_k and at t_k + D for k = 0..=steps (3nv each row),
    /// evaluated once as the arms would (empty when too large: then per tick).
    desired_now: Vec<f64>,
    desired_ahead: Vec<f64>,
}

/// The reference tables' limit, bytes (beyond it the arms evaluate the reference per tick).
const MAX_REFERENCE_TABLE_BYTES: usize = 64 << 20;

impl Shared {
    /// Tabulate the reference at t_k and t_k + D, k = 0..=steps, when the tables fit.
    fn tabulate(&mut self) {
        let n = self.model.nv();
        let rows = self.steps + 1;
        if rows.saturating_mul(2 * 3 * n * 8) > MAX_REFERENCE_TABLE_BYTES {
            return;
        }
        let (mut now, mut ahead) = (vec![0.0; rows * 3 * n], vec![0.0; rows * 3 * n]);
        let dt = self.config.dt;
        for k in 0..rows {
            let t = k as f64 * dt;
            eval_into(&self.reference, t, &mut now[k * 3 * n..(k + 1) * 3 * n]);
            eval_into(&self.reference, t + self.config.delay, &mut ahead[k * 3 * n..(k + 1) * 3 * n]);
        }
        (self.desired_now, self.desired_ahead) = (now, ahead);
    }

    /// [q_d, q̇_d, q̈_d] at t_k (`ahead`: at t_k + D) into `out` (3nv).
    #[inline]
    fn desired(&self, k: usize, ahead: bool, out: &mut [f64]) {
        let w = out.len();
        let table = if ahead { &self.desired_ahead } else { &self.desired_now };
        if table.is_empty() {
            let t = k as f64 * self.config.dt;
            eval_into(&self.reference, if ahead { t + self.config.delay } else { t }, out);
        } else {
            out.copy_from_slice(&table[k * w..(k + 1) * w]);
        }
    }
}

/// The reference at `t` into `out` = [q_d, q̇_d, q̈_d] (3nv).
fn eval_into(reference: &Reference, t: f64, out: &mut [f64]) {
    let n = out.len() / 3;
    let (q, rest) = out.split_at_mut(n);
    let (v, a) = rest.split_at_mut(n);
    reference.eval(t, q, v, a);
}

/// The compensator of an arm with Ẑ.
fn compensator(arm: &Arm) -> &Compensator<'static, NumericalPredictor> {
    arm.compensator.as_ref().expect("an arm with Ẑ has a compensator")
}

/// Fewest arms of a group whose Ẑ work of a tick is computed in lanes: one arm alone takes
/// its own scalar step (a batched step of four costs more than one scalar step, less than two).
const MIN_LANE_ARMS: usize = 2;

/// Up to [`LANES`] arms whose plants step together in one batched RK4
/// ([`DynamicsLanes`]); `None` for a plant the batch cannot step (mimic
/// joints), whose arms step one at a time. With Ẑ, the model's flow in lanes
/// too ([`Group::flow_predictions`]).
struct Group {
    plant: Option<DynamicsLanes<'static>>,
    x: Vec<Lanes>,
    tau: Vec<Lanes>,
    /// Ẑ's flow on the model, four arms at once (`None` without Ẑ, or for a model with mimic joints).
    flow: Option<DynamicsLanes<'static>>,
    z: Vec<Lanes>,
    u: Vec<Lanes>,
    stage: LaneStage,
    counts: FlowCounts,
}

/// How the arms' Ẑ was flowed at their ticks ([`VecEnv::flow_counts`]): in lanes with other arms
/// of the group, or alone (by the arm's compensator: the only arm of its group with that work).
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub struct FlowCounts {
    /// One-tick advances of Ẑ under the last input, in lanes.
    pub advances_in_lanes: u64,
    /// One-tick advances taken alone.
    pub advances_alone: u64,
    /// Predictions from a measurement (over the whole delay line), in lanes.
    pub predictions_in_lanes: u64,
    /// Predictions taken alone.
    pub predictions_alone: u64,
}

impl std::ops::AddAssign for FlowCounts {
    fn add_assign(&mut self, o: FlowCounts) {
        self.advances_in_lanes += o.advances_in_lanes;
        self.advances_alone += o.advances_alone;
        self.predictions_in_lanes += o.predictions_in_lanes;
        self.predictions_alone += o.predictions_alone;
    }
}

impl Group {
    fn new(shared: &Shared) -> Group {
        let (config, n) = (&shared.config, shared.model.nv());
        let substeps = config.plant_substeps;
        let h = if substeps == 1 { config.dt } else { config.dt / substeps as f64 };
        let plant = DynamicsLanes::new(ModelRef::Shared(shared.plant.clone()), h).ok();
        let compensated = shared.options.residual || shared.options.observe_prediction;
        // The compensator's flow has the step dt (its own sub-steps are read from it).
        let flow = if compensated { DynamicsLanes::new(ModelRef::Shared(shared.model.clone()), config.dt).ok() } else { None };
        Group {
            plant,
            x: vec![Lanes::default(); 2 * n],
            tau: vec![Lanes::default(); n],
            flow,
            z: vec![Lanes::default(); 2 * n],
            u: vec![Lanes::default(); n],
            stage: LaneStage::new(n),
            counts: FlowCounts::default(),
        }
    }

    /// Ẑ of the `arriving` arms brought to their tick, in lanes where [`MIN_LANE_ARMS`] or more
    /// need the same work: the advance under the last input of the arms not measured at this
    /// tick, and the prediction of those measured (over lines of one length). Each lane is the
    /// arm's own compensator's arithmetic (`Compensator::due_advance`,
    /// `Compensator::deferred_numerical`); what is left (an arm alone in its work, a line of
    /// another length) the arm's compensator computes itself when Ẑ is taken.
    fn flow_predictions(&mut self, shared: &Shared, arms: &mut [Arm], arriving: &[bool; LANES]) {
        let Some(flow) = &mut self.flow else { return };
        let model = &*shared.model;
        // The advances: (Ẑ, u) of every arm whose tick is one step of Ẑ's flow.
        let mut due = [false; LANES];
        let mut substeps = None;
        for (j, arm) in arms.iter().enumerate() {
            if arriving[j] && compensator(arm).due_advance(arm.io.tick(), model).is_some() {
                let s = compensator(arm).flow_substeps();
                due[j] = *substeps.get_or_insert(s) == s;
            }
        }
        let count = due.iter().filter(|d| **d).count() as u64;
        if count < MIN_LANE_ARMS as u64 {
            self.counts.advances_alone += count;
        } else if let Some(substeps) = substeps {
            self.counts.advances_in_lanes += count;
            let first = due.iter().position(|d| *d).expect("a due arm");
            // Lanes without a due arm compute a copy of the first due arm's (finite) values.
            for lane in 0..LANES {
                let arm = &arms[if due[lane] { lane } else { first }];
                let (z, u) = compensator(arm).due_advance(arm.io.tick(), model).expect("due");
                for (l, v) in self.z.iter_mut().zip(z) {
                    l.0[lane] = *v;
                }
                for (l, v) in self.u.iter_mut().zip(u) {
                    l.0[lane] = *v;
                }
            }
            flow.substeps_unchecked(&mut self.z, &self.u, substeps);
            for (lane, arm) in arms.iter_mut().enumerate() {
                if due[lane] {
                    let c = arm.compensator.as_mut().expect("an arm with Ẑ has a compensator");
                    c.complete_advance_from(|z| z.iter_mut().zip(&self.z).for_each(|(v, l)| *v = l.0[lane]));
                }
            }
        }
        // The predictions of the arms measured at this tick, batched by (line length, steps).
        let mut pending = [false; LANES];
        for (j, arm) in arms.iter().enumerate() {
            pending[j] = arriving[j] && compensator(arm).deferred_numerical(model).is_some();
        }
        while let Some(first) = pending.iter().position(|p| *p) {
            let key = |arm: &Arm| {
                let c = compensator(arm);
                c.deferred_numerical(model).map(|(_, line, steps)| (line.len(), steps, c.flow_substeps()))
            };
            let (_, steps, substeps) = key(&arms[first]).expect("pending");
            let mut batch = [false; LANES];
            for (j, arm) in arms.iter().enumerate() {
                batch[j] = pending[j] && key(arm) == key(&arms[first]);
                pending[j] &= !batch[j];
            }
            let count = batch.iter().filter(|b| **b).count() as u64;
            if count < MIN_LANE_ARMS as u64 {
                self.counts.predictions_alone += count;
                continue;
            }
            self.counts.predictions_in_lanes += count;
            let mut lines: [Option<&DelayLine>; LANES] = [None; LANES];
            for (lane, line) in lines.iter_mut().enumerate() {
                let (x, l, _) = compensator(&arms[if batch[lane] { lane } else { first }]).deferred_numerical(model).expect("pending");
                for (z, v) in self.z.iter_mut().zip(x) {
                    z.0[lane] = *v;
                }
                *line = Some(l);
            }
            let lines = lines.map(|l| l.expect("every lane has a line"));
            integrate_lines(flow, substeps, steps, &mut self.stage, &lines, &mut self.z);
            for (lane, arm) in arms.iter_mut().enumerate() {
                if batch[lane] {
                    let c = arm.compensator.as_mut().expect("an arm with Ẑ has a compensator");
                    c.complete_deferred_from(|z| z.iter_mut().zip(&self.z).for_each(|(v, l)| *v = l.0[lane]));
                }
            }
        }
    }

    /// The plant sub-steps of one tick of the `ticking` arms, each under its applied input.
    fn step_plants(&mut self, shared: &Shared, arms: &mut [Arm], ticking: &[bool; LANES]) {
        let substeps = shared.config.plant_substeps;
        let Some(plant) = &mut self.plant else {
            for (arm, _) in arms.iter_mut().zip(ticking).filter(|(_, t)| **t) {
                for _ in 0..substeps {
                    let (x, tau) = arm.io.plant_io();
                    arm.plant.rk4_step(x, tau);
                }
            }
            return;
        };
        // Lanes without a ticking arm compute a copy of the first ticking one's (finite) values.
        let Some(first) = ticking.iter().position(|t| *t) else { return };
        for lane in 0..LANES {
            let arm = if lane < arms.len() && ticking[lane] { &arms[lane] } else { &arms[first] };
            for (l, v) in self.x.iter_mut().zip(arm.io.state()) {
                l.0[lane] = *v;
            }
            for (l, v) in self.tau.iter_mut().zip(arm.io.applied()) {
                l.0[lane] = *v;
            }
        }
        for _ in 0..substeps {
            plant.rk4_step(&mut self.x, &self.tau).expect("lanes sized for the plant");
        }
        for (lane, arm) in arms.iter_mut().enumerate() {
            if ticking[lane] {
                for (v, l) in arm.io.x.iter_mut().zip(&self.x) {
                    *v = l.0[lane];
                }
            }
        }
    }
}

/// One arm: its episode's plant side ([`EpisodeIo`]: schedule, noise, the plant's channel,
/// state and tick), the plant's dynamics and (for Ẑ or a correction) a compensator.
struct Arm {
    index: u64,
    episode: u64,
    io: EpisodeIo,
    plant: Dynamics<'static>,
    /// With a told delay the compensator's line is the plant's channel (`io` has none).
    compensator: Option<Compensator<'static, NumericalPredictor>>,
    controller: ComputedTorque,
    data: Data,
    x0: Vec<f64>,
    u: Vec<f64>,
    z: Vec<f64>,
    hold: Vec<f64>,
    /// The inputs commanded in the latest step (action_repeat × nv; `ticks` of them).
    commands: Vec<f64>,
    ticks: usize,
    desired: Vec<f64>,
    tracking_error: f64,
    /// Why the episode ended early (see [`VecEnv::divergence`]), until the arm resets: written
    /// into capacity reserved once, so that an episode's end allocates nothing.
    divergence: String,
    /// Whether `divergence` holds a reason.
    has_divergence: bool,
    /// The plant's |q̇| beyond max_velocity at the current tick (between the halves of `finish_tick`).
    too_fast: bool,
    /// The episode ended at the latest step: the next one resets.
    done: bool,
    /// The episode ended at its reset (Ẑ of its first measurement diverged): the next step
    /// reports it terminated, with its reason, instead of resetting again unseen.
    ended_at_reset: bool,
    error: Option<NopError>,
}

/// N arms stepped in one call; see the [module doc](self).
pub struct VecEnv {
    shared: Shared,
    arms: Vec<Arm>,
    groups: Vec<Group>,
    /// The caller and threads − 1 workers; each steps its own contiguous run of groups first.
    team: Team,
    obs_dim: usize,
}

impl std::fmt::Debug for VecEnv {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("VecEnv").field("num_envs", &self.arms.len()).field("obs_dim", &self.obs_dim).finish()
    }
}

impl VecEnv {
    /// `num_envs` arms of `model` (the plant too unless `plant` is given: a
    /// plant that differs from the model, with the same joints) under
    /// `config` (dt, D, duration = the episode, gains, clip, noise), measured
    /// on `sampling`, tracking `reference` (default the config's sinusoid),
    /// stepped by `threads` worker threads (1: in the caller's thread).
    /// Arms are numbered from `first_index` (their streams). A time-varying
    /// delay is refused.
    #[allow(clippy::too_many_arguments)] // the environment's parts
    pub fn new(
        model: Arc<Model>,
        plant: Option<Arc<Model>>,
        config: &SimConfig,
        sampling: &Sampling,
        reference: Option<Reference>,
        options: &EnvOptions,
        num_envs: usize,
        threads: usize,
        first_index: u64,
    ) -> Result<VecEnv> {
        config.validate(&model)?;
        sampling.validate(config.dt)?;
        check_threads("threads", threads)?;
        if num_envs == 0 || num_envs > crate::limits::MAX_STEPS {
            return Err(NopError::config("num_envs", num_envs, format!("an integer in 1..={}", crate::limits::MAX_STEPS)));
        }
        if !config.delay_variation.is_constant() {
            return Err(NopError::config("delay_variation", config.delay_variation.kind(), "a constant delay in an environment"));
        }
        if options.action_repeat == 0 || options.action_repeat > config.steps() {
            return Err(NopError::config("action_repeat", options.action_repeat, format!("an integer in 1..={}", config.steps())));
        }
        if !(options.termination_cost.is_finite() && options.termination_cost >= 0.0) {
            return Err(NopError::config("termination_cost", options.termination_cost, "a finite number ≥ 0"));
        }
        let plant = plant.unwrap_or_else(|| model.clone());
        if !plant.same_joints(&model) {
            return Err(NopError::config_debug(
                "plant",
                &plant.joint_names,
                format!("the model's joints {:?}: a plant and its model share coordinates", model.joint_names),
            ));
        }
        let reference = reference.unwrap_or_else(|| Reference::from_config(config, &model));
        if reference.nv() != model.nv() {
            return Err(NopError::Shape { what: "reference joints".into(), expected: model.nv(), got: reference.nv() });
        }
        let delay_draw = check_delay_range(config, options, model.nv())?;
        let n = model.nv();
        let shared = Shared {
            limits: config.torque_limits(&model),
            sigma: (0..2 * n).map(|i| if i < n { config.noise_std_q } else { config.noise_std_v }).collect(),
            steps: config.steps(),
            delay_steps: delay_draw.map_or(config.delay_steps(), |(_, hi)| hi),
            delay_draw,
            model,
            plant,
            config: config.clone(),
            sampling: sampling.clone(),
            reference,
            options: options.clone(),
            seed: 0,
            desired_now: Vec::new(),
            desired_ahead: Vec::new(),
        };
        let mut shared = shared;
        shared.tabulate();
        let per_arm = arm_bytes(&shared);
        let max = crate::limits::MAX_ENV_BYTES;
        if num_envs as u128 * per_arm as u128 > max {
            return Err(NopError::config(
                "num_envs",
                num_envs,
                format!(
                    "at most {} arms here: each holds about {} KiB (delay lines, schedule, observation and model workspaces for this robot, delay and duration), at most {} GiB in all (nop_core::limits::MAX_ENV_BYTES)",
                    max / per_arm.max(1) as u128,
                    per_arm.div_ceil(1024),
                    max >> 30
                ),
            ));
        }
        let arms = (0..num_envs).map(|i| Arm::new(&shared, first_index + i as u64)).collect::<Result<Vec<_>>>()?;
        let groups = (0..num_envs.div_ceil(LANES)).map(|_| Group::new(&shared)).collect();
        let team = Team::new(threads).map_err(|e| NopError::Internal { message: format!("cannot start {threads} worker threads: {e}") })?;
        let obs_dim = layout_of(&shared).iter().map(|(_, _, len)| len).sum();
        Ok(VecEnv { shared, arms, groups, team, obs_dim })
    }

    /// Stop the worker threads (joined here); the env then steps in the
    /// caller's thread alone. What a closed Python env calls.
    pub fn close(&mut self) -> Result<()> {
        self.team = Team::new(1).map_err(|e| NopError::Internal { message: format!("cannot rebuild a one-thread team: {e}") })?;
        Ok(())
    }

    /// Threads per step: the caller and the workers.
    pub fn threads(&self) -> usize {
        self.team.threads()
    }

    /// Environments N.
    pub fn num_envs(&self) -> usize {
        self.arms.len()
    }

    /// Joints nv (an action has nv components).
    pub fn nv(&self) -> usize {
        self.shared.model.nv()
    }

    /// Width of one observation.
    pub fn obs_dim(&self) -> usize {
        self.obs_dim
    }

    /// The observation's parts: (name, start, length) in order.
    pub fn layout(&self) -> Vec<(&'static str, usize, usize)> {
        layout_of(&self.shared)
    }

    /// The torque limits per joint, N·m (the action's bounds, also in `residual` mode).
    pub fn torque_limits(&self) -> &[f64] {
        &self.shared.limits
    }

    /// Env steps per episode (config.duration / dt ticks over action_repeat, rounded up).
    pub fn episode_steps(&self) -> usize {
        self.shared.steps.div_ceil(self.shared.options.action_repeat)
    }

    /// The configuration.
    pub fn config(&self) -> &SimConfig {
        &self.shared.config
    }

    /// The options.
    pub fn options(&self) -> &EnvOptions {
        &self.shared.options
    }

    /// Reset every arm to episode `episode` of `seed` and write the first
    /// observations into `obs` (N × obs_dim).
    pub fn reset(&mut self, seed: u64, episode: u64, obs: &mut [f64]) -> Result<()> {
        crate::error::check_len("obs", obs.len(), self.arms.len() * self.obs_dim)?;
        self.shared.seed = seed;
        let (shared, d) = (&self.shared, self.obs_dim);
        let count = self.arms.len();
        let (arms, obs) = (Shares::new(&mut self.arms), Shares::new(obs));
        self.team.run_items(count, |i| {
            // SAFETY: the team hands out each arm index once per call: arm i and its row.
            let (arm, o) = unsafe { (&mut arms.range(i, i + 1)[0], obs.range(i * d, (i + 1) * d)) };
            arm.episode = episode;
            if let Err(e) = arm.reset(shared) {
                arm.error = Some(e);
            }
            arm.observe(shared, o);
        });
        self.first_error()
    }

    /// One env step of every arm under `actions` (N × nv, finite): the
    /// observations after it into `obs` (N × obs_dim), rewards, terminations
    /// and truncations (N each). An arm whose episode ended at the previous
    /// step is reset instead. Bad actions are an error that changes nothing;
    /// a non-finite plant state is [`NopError::Divergence`] naming the arm
    /// (reset before stepping again).
    pub fn step(
        &mut self,
        actions: &[f64],
        obs: &mut [f64],
        rewards: &mut [f64],
        terminated: &mut [bool],
        truncated: &mut [bool],
    ) -> Result<()> {
        let (n, d, count) = (self.nv(), self.obs_dim, self.arms.len());
        crate::error::check_len("actions", actions.len(), count * n)?;
        crate::error::check_len("obs", obs.len(), count * d)?;
        crate::error::check_len("rewards", rewards.len(), count)?;
        crate::error::check_len("terminated", terminated.len(), count)?;
        crate::error::check_len("truncated", truncated.len(), count)?;
        if let Some(i) = actions.iter().position(|a| !a.is_finite()) {
            return Err(NopError::input("actions", format!("finite torques, got {} for env {} joint {}", actions[i], i / n, i % n)));
        }
        let shared = &self.shared;
        // Each thread steps its own contiguous run of the groups (the same arms every call: their
        // state stays in that core's cache), then helps with a late thread's.
        let count = self.groups.len();
        let groups = Shares::new(&mut self.groups);
        let arms = Shares::new(&mut self.arms);
        let (obs, rewards) = (Shares::new(obs), Shares::new(rewards));
        let (terminated, truncated) = (Shares::new(terminated), Shares::new(truncated));
        self.team.run_items(count, |g| {
            let (a0, a1) = (g * LANES, (g + 1) * LANES);
            // SAFETY: the team hands out each group index once per call: group g and the rows of its arms.
            let (group, arms, obs, rewards, terminated, truncated) = unsafe {
                (
                    &mut groups.range(g, g + 1)[0],
                    arms.range(a0, a1),
                    obs.range(a0 * d, a1 * d),
                    rewards.range(a0, a1),
                    terminated.range(a0, a1),
                    truncated.range(a0, a1),
                )
            };
            let actions = &actions[(a0 * n).min(actions.len())..(a1 * n).min(actions.len())];
            step_group(shared, group, arms, actions, obs, rewards, terminated, truncated);
        });
        self.first_error()
    }

    /// How the arms' Ẑ was flowed at their ticks since the env was built, all groups together
    /// (zero without Ẑ; the first measurement of an episode is each arm's own and not counted).
    pub fn flow_counts(&self) -> FlowCounts {
        let mut sum = FlowCounts::default();
        for g in &self.groups {
            sum += g.counts;
        }
        sum
    }

    /// The lowest-numbered arm's error (every arm's is cleared).
    fn first_error(&mut self) -> Result<()> {
        let mut first = None;
        for arm in &mut self.arms {
            if let Some(e) = arm.error.take() {
                first.get_or_insert(e);
            }
        }
        first.map_or(Ok(()), Err)
    }

    /// The true plant state X(t) of every arm (N × 2nv), for tests and diagnostics (not observed).
    pub fn states(&self, out: &mut [f64]) {
        let w = 2 * self.nv();
        for (arm, o) in self.arms.iter().zip(out.chunks_mut(w)) {
            o.copy_from_slice(arm.io.state());
        }
    }

    /// The current time of every arm, s (N).
    pub fn times(&self, out: &mut [f64]) {
        for (arm, o) in self.arms.iter().zip(out.iter_mut()) {
            *o = arm.io.tick() as f64 * self.shared.config.dt;
        }
    }

    /// Arm i's inputs commanded in its latest step (ticks × nv, oldest first; none after a reset).
    pub fn commands(&self, i: usize) -> &[f64] {
        let arm = &self.arms[i];
        &arm.commands[..arm.ticks * self.nv()]
    }

    /// Arm i's input held before t = 0 (the gravity-holding torque at X(0), clipped), nv.
    pub fn initial_input(&self, i: usize) -> &[f64] {
        &self.arms[i].hold
    }

    /// Arm i's tracking error |X − X_d| at its current time.
    pub fn tracking_error(&self, i: usize) -> f64 {
        self.arms[i].tracking_error
    }

    /// Arm i's episode number.
    pub fn episode(&self, i: usize) -> u64 {
        self.arms[i].episode
    }

    /// Why arm i's episode ended early (terminated): its plant diverged (a non-finite state:
    /// the time, the joint and the value) or moved beyond `max_velocity` (the joint and the
    /// value), its Ẑ did, or Ẑ of its first measurement did (the episode ends at its reset,
    /// and the next step reports it terminated); `None` otherwise. Kept until the arm resets
    /// (its next step).
    pub fn divergence(&self, i: usize) -> Option<&str> {
        let arm = &self.arms[i];
        arm.has_divergence.then_some(arm.divergence.as_str())
    }

    /// Arm i's plant input delay this episode, s (drawn with randomised delays, never observed).
    pub fn plant_delay(&self, i: usize) -> f64 {
        self.arms[i].plant_delay_steps(&self.shared) as f64 * self.shared.config.dt
    }

    /// Arm i's delay estimate now, s (randomised delays with Ẑ or the residual; else `None`).
    pub fn delay_estimate(&self, i: usize) -> Option<f64> {
        let c = self.arms[i].compensator.as_ref()?;
        c.delay_estimator().and_then(|e| e.estimate_seconds().next())
    }
}

/// Bytes reserved once per arm for why its episode ended (longer reasons grow the buffer).
const REASON_CAPACITY: usize = 512;

/// One env step of a group's arms (see [`VecEnv::step`]): each arm's ticks
/// as one arm alone would take them, the plants of the arms still ticking
/// stepped together. An arm whose episode ended is reset instead; an arm's
/// error stops that arm only (recorded for [`VecEnv::step`] to return).
#[allow(clippy::too_many_arguments)] // one group's share of every output
fn step_group(
    shared: &Shared,
    group: &mut Group,
    arms: &mut [Arm],
    actions: &[f64],
    obs: &mut [f64],
    rewards: &mut [f64],
    terminated: &mut [bool],
    truncated: &mut [bool],
) {
    let (n, d) = (shared.model.nv(), obs.len() / arms.len());
    let mut ticking = [false; LANES];
    for (j, arm) in arms.iter_mut().enumerate() {
        (rewards[j], terminated[j], truncated[j]) = (0.0, false, false);
        if arm.done && arm.ended_at_reset {
            // The episode ended at its reset: reported now, terminated with the cost of every
            // tick; the arm resets at its next step.
            arm.ended_at_reset = false;
            terminated[j] = true;
            rewards[j] = -shared.options.termination_cost * (shared.steps + 1) as f64;
            arm.observe(shared, &mut obs[j * d..(j + 1) * d]);
        } else if arm.done {
            arm.episode += 1;
            if let Err(e) = arm.reset(shared) {
                arm.error = Some(e);
            }
            arm.observe(shared, &mut obs[j * d..(j + 1) * d]);
        } else {
            arm.ticks = 0;
            ticking[j] = true;
        }
    }
    let stepping = ticking;
    for tick in 0..shared.options.action_repeat {
        for (j, arm) in arms.iter_mut().enumerate() {
            if ticking[j] {
                if let Err(e) = arm.command_tick(shared, &actions[j * n..(j + 1) * n], tick) {
                    (arm.error, ticking[j]) = (Some(e), false);
                }
            }
        }
        group.step_plants(shared, arms, &ticking);
        for (j, arm) in arms.iter_mut().enumerate() {
            if ticking[j] {
                match arm.begin_tick(shared, &mut rewards[j], &mut terminated[j]) {
                    Ok(false) => {}
                    Ok(true) => {
                        (arm.done, ticking[j]) = (true, false);
                    }
                    Err(e) => {
                        (arm.error, ticking[j]) = (Some(e), false);
                    }
                }
            }
        }
        group.flow_predictions(shared, arms, &ticking);
        for (j, arm) in arms.iter_mut().enumerate() {
            if ticking[j] {
                match arm.finish_tick(shared, &mut rewards[j], &mut terminated[j], &mut truncated[j]) {
                    Ok(false) => {}
                    Ok(true) => {
                        (arm.done, ticking[j]) = (true, false);
                    }
                    Err(e) => {
                        (arm.error, ticking[j]) = (Some(e), false);
                    }
                }
            }
        }
        if !ticking.iter().any(|t| *t) {
            break;
        }
    }
    for (j, arm) in arms.iter_mut().enumerate() {
        if stepping[j] && arm.error.is_none() {
            arm.observe(shared, &mut obs[j * d..(j + 1) * d]);
        }
    }
}

/// Randomised delays: `None` without (`max_delay` 0), else the whole ticks drawn from; every
/// error names the field (the estimation's own checks apply as in `Compensator::estimate_delay`).
fn check_delay_range(config: &SimConfig, options: &EnvOptions, inputs: usize) -> Result<Option<(usize, usize)>> {
    let (lo, hi) = (options.min_delay, options.max_delay);
    if lo == 0.0 && hi == 0.0 {
        return Ok(None);
    }
    let estimate = DelayEstimateOptions { min_delay: lo, max_delay: hi, ..DelayEstimateOptions::default() };
    estimate.validate(config, inputs)?;
    let dt = config.dt;
    Ok(Some(((lo / dt).round() as usize, (hi / dt).round() as usize)))
}

/// The bytes one arm holds, estimated from its sizes before any arm is built:
/// its delay line (and the compensator's two), the schedule, the observation
/// and step outputs, the inputs of a step, and three model workspaces (the
/// plant's, the controller's and the compensator's; 2 KiB per joint).
fn arm_bytes(shared: &Shared) -> usize {
    let (n, f) = (shared.model.nv(), std::mem::size_of::<f64>());
    let line = shared.delay_steps * n * f;
    let compensated = shared.options.residual || shared.options.observe_prediction;
    let lines = if compensated { 3 * line } else { line };
    let samples = shared.sampling.max_samples(shared.config.dt, shared.steps);
    let schedule = 2 * samples * std::mem::size_of::<usize>();
    let obs: usize = layout_of(shared).iter().map(|(_, _, len)| len).sum();
    let outputs = 2 * obs * f + 4 * f;
    let vectors = (shared.options.action_repeat + 24) * 2 * n * f;
    let workspaces = 3 * 2048 * n.max(1);
    std::mem::size_of::<Arm>() + lines + schedule + outputs + vectors + workspaces
}

/// The observation's parts for `shared`: (name, start, length).
fn layout_of(shared: &Shared) -> Vec<(&'static str, usize, usize)> {
    let n = shared.model.nv();
    let mut parts = vec![("measurement", 2 * n), ("age", 1), ("desired", 3 * n)];
    if shared.options.observe_inputs {
        parts.push(("inputs", shared.delay_steps * n));
    }
    if shared.options.observe_prediction {
        parts.push(("prediction", 2 * n));
    }
    let mut start = 0;
    parts
        .into_iter()
        .map(|(name, len)| {
            let part = (name, start, len);
            start += len;
            part
        })
        .collect()
}

impl Arm {
    fn new(shared: &Shared, index: u64) -> Result<Arm> {
        let (config, n) = (&shared.config, shared.model.nv());
        let substeps = config.plant_substeps;
        let h = if substeps == 1 { config.dt } else { config.dt / substeps as f64 };
        let compensator = if shared.options.residual || shared.options.observe_prediction {
            // Predict-only: every measurement arrives on time, so no history is kept.
            let options = CompensatorOptions { max_measurement_age: 0.0, time_calls: false };
            let predictor = NumericalPredictor::from_config(config);
            let mut c = Compensator::shared(shared.model.clone(), config, Some(shared.reference.clone()), predictor, &options)?;
            if shared.delay_draw.is_some() {
                let o = &shared.options;
                c.estimate_delay(&DelayEstimateOptions {
                    min_delay: o.min_delay,
                    max_delay: o.max_delay,
                    ..DelayEstimateOptions::default()
                })?;
            }
            Some(c)
        } else {
            None
        };
        let zeros = vec![0.0; n];
        // The plant's own channel, unless the compensator's line is it (a told delay); its
        // delay is set per episode (whole ticks, up to the longest drawn).
        let channel = if compensator.is_none() || shared.delay_draw.is_some() {
            Some(PlantChannel::with_capacity(&PlantDelay::constant(0.0), shared.delay_steps, n, config.dt, &zeros)?)
        } else {
            None
        };
        let start = EpisodeStart { x: vec![0.0; 2 * n], sigma: shared.sigma.clone(), position_dim: n };
        Ok(Arm {
            index,
            episode: 0,
            io: EpisodeIo::new(start, config, &shared.sampling, channel, n, 0, index)?,
            plant: Dynamics::with_model(ModelRef::Shared(shared.plant.clone()), h),
            compensator,
            controller: ComputedTorque::new(config.kp, config.kd, shared.limits.clone()),
            data: Data::new(&shared.model),
            x0: vec![0.0; 2 * n],
            u: zeros.clone(),
            z: vec![0.0; 2 * n],
            hold: zeros,
            commands: vec![0.0; shared.options.action_repeat * n],
            ticks: 0,
            desired: vec![0.0; 3 * n],
            tracking_error: 0.0,
            divergence: String::with_capacity(REASON_CAPACITY),
            has_divergence: false,
            too_fast: false,
            done: false,
            ended_at_reset: false,
            error: None,
        })
    }

    /// Start episode `self.episode`: nop's initial state, schedule and noise streams; the
    /// line full of the holding torque; the measurement at t = 0.
    fn reset(&mut self, shared: &Shared) -> Result<()> {
        let (config, n) = (&shared.config, shared.model.nv());
        let index = self.index.wrapping_add(self.episode.wrapping_mul(EPISODE_STRIDE));
        let seed = shared.seed;
        initial_state_into(config, &shared.plant, seed, index, &mut self.x0);
        holding_torque(&shared.model, &mut self.data, &self.x0[..n], &shared.limits, &mut self.hold)?;
        let steps = match shared.delay_draw {
            None => config.delay_steps(),
            Some((lo, hi)) => {
                lo + (uniform(&mut stream_rng(seed, index, Stream::Delay), 0.0, 1.0) * (hi - lo + 1) as f64).floor().min((hi - lo) as f64)
                    as usize
            }
        };
        self.io.reset(seed, index, &self.x0, &self.hold, Some(steps))?;
        if let Some(c) = &mut self.compensator {
            c.reset()?;
            c.set_initial_input(&self.hold)?;
        }
        (self.ticks, self.done) = (0, false);
        self.has_divergence = false;
        self.tracking_error = self.error_now(shared);
        self.ended_at_reset = false;
        if self.arrive()? {
            // Ẑ of the first measurement already diverged: the episode is over at once, and the
            // next step says so (a model the predictor cannot follow at its step would otherwise
            // reset on every step, silently).
            self.done = true;
            self.ended_at_reset = true;
            let (t, dt, index) = (self.io.tick() as f64 * shared.config.dt, shared.config.dt, self.index);
            self.set_reason(format_args!(
                "env {}: Ẑ of the episode's first measurement diverged at t = {t} s (beyond max_velocity or not finite): \
                 the predictor cannot follow this model at its step (predictor_step; dt = {dt} s): try a finer predictor_step \
                 or the exact predictor (0)",
                index
            ));
        }
        Ok(())
    }

    /// The plant's input delay this episode, whole ticks.
    fn plant_delay_steps(&self, shared: &Shared) -> usize {
        self.io.channel().and_then(|ch| ch.whole_steps()).unwrap_or(shared.config.delay_steps())
    }

    /// |X(t_k) − X_d(t_k)|.
    fn error_now(&mut self, shared: &Shared) -> f64 {
        let n = shared.model.nv();
        shared.desired(self.io.tick(), false, &mut self.desired);
        let x = self.io.state();
        let mut sum = 0.0;
        for i in 0..2 * n {
            let d = x[i] - self.desired[i];
            sum += d * d;
        }
        sum.sqrt()
    }

    /// Tick k has begun: its measurement if one is scheduled, then Ẑ(t_k).
    /// Returns whether Ẑ diverged (beyond max_velocity or non-finite).
    fn arrive(&mut self) -> Result<bool> {
        self.sense(false)?;
        self.take_prediction()
    }

    /// Tick k's measurement, if one is scheduled, to the compensator; `defer`: its prediction
    /// left for the group's lanes (`Compensator::measure_deferred`).
    #[inline]
    fn sense(&mut self, defer: bool) -> Result<()> {
        let k = self.io.tick();
        let measured = self.io.sense();
        if let (Some(c), Some(meas)) = (&mut self.compensator, measured) {
            if defer {
                c.measure_deferred(k, meas)?;
            } else {
                c.measure_at_step(k, meas)?;
            }
        }
        Ok(())
    }

    /// Ẑ(t_k) into `z` (what the group's lanes left, the compensator computes now). Returns
    /// whether Ẑ diverged (beyond max_velocity or non-finite).
    #[inline]
    fn take_prediction(&mut self) -> Result<bool> {
        let k = self.io.tick();
        let Some(c) = &mut self.compensator else { return Ok(false) };
        match c.predict_at_step(k) {
            Ok(z) => {
                self.z.copy_from_slice(z);
                Ok(false)
            }
            Err(NopError::Divergence { .. }) => {
                for (out, z) in self.z.iter_mut().zip(c.predicted_state().unwrap_or(&[])) {
                    *out = if z.is_finite() { *z } else { 0.0 };
                }
                Ok(true)
            }
            Err(e) => Err(e),
        }
    }

    /// Tick `tick` of the env step, before the plant moves: the command u_k
    /// from the action, into the line; the input leaving it, plus torque noise.
    fn command_tick(&mut self, shared: &Shared, action: &[f64], tick: usize) -> Result<()> {
        let (config, n) = (&shared.config, shared.model.nv());
        let k = self.io.tick();
        if shared.options.residual {
            // The compensator's horizon: the told delay, or the estimate with randomised delays.
            let horizon = match self.compensator.as_ref().and_then(|c| c.delay_estimator()) {
                Some(e) => e.horizon_steps() as f64 * config.dt,
                None => config.delay,
            };
            let target = k as f64 * config.dt + horizon;
            self.controller.command(&shared.model, &mut self.data, &shared.reference, &self.z, target, &mut self.u);
            for j in 0..n {
                self.u[j] = (self.u[j] + action[j]).clamp(-shared.limits[j], shared.limits[j]);
            }
        } else {
            for j in 0..n {
                self.u[j] = action[j].clamp(-shared.limits[j], shared.limits[j]);
            }
        }
        if let Some(c) = &mut self.compensator {
            c.record(k as f64 * config.dt, &self.u)?;
        }
        self.commands[tick * n..(tick + 1) * n].copy_from_slice(&self.u);
        self.ticks += 1;
        // Without a channel of its own the plant receives what leaves the compensator's line.
        let delivered = self.compensator.as_ref().map_or(&[][..], |c| c.applied());
        self.io.deliver(&self.u, delivered);
        Ok(())
    }

    /// Tick k + 1 after the plant moved, up to Ẑ: the check, the reward and the measurement
    /// (its prediction deferred to the group's lanes). Returns whether the episode ended (a
    /// diverged plant); if not, [`finish_tick`](Self::finish_tick) completes the tick.
    fn begin_tick(&mut self, shared: &Shared, reward: &mut f64, terminated: &mut bool) -> Result<bool> {
        let n = shared.model.nv();
        self.io.advance();
        let k = self.io.tick();
        if let Err(e) = self.check_plant(shared) {
            // A plant that diverged ends its own episode (the others step on): terminated, with
            // the termination cost of every tick left, the reason kept for `divergence`, the
            // observation the last finite one.
            self.set_reason(format_args!("{e}"));
            *terminated = true;
            *reward -= shared.options.termination_cost * (shared.steps + 1).saturating_sub(k) as f64;
            return Ok(true);
        }
        self.tracking_error = self.error_now(shared);
        *reward -= self.tracking_error;
        let limit = shared.config.max_velocity;
        self.too_fast = self.io.state()[n..].iter().any(|v| v.abs() > limit);
        self.sense(true)?;
        Ok(false)
    }

    /// The rest of tick k + 1 once the group has flowed Ẑ: Ẑ, termination and truncation.
    /// Returns whether the episode ended.
    fn finish_tick(&mut self, shared: &Shared, reward: &mut f64, terminated: &mut bool, truncated: &mut bool) -> Result<bool> {
        let k = self.io.tick();
        let diverged = self.take_prediction()?;
        if self.too_fast || diverged {
            let (t, limit, index) = (k as f64 * shared.config.dt, shared.config.max_velocity, self.index);
            let n = shared.model.nv();
            let fast = self.io.state()[n..].iter().position(|v| v.abs() > limit).filter(|_| self.too_fast);
            match fast.map(|j| (j, self.io.state()[n + j])) {
                Some((j, v)) => self.set_reason(format_args!(
                    "env {index}: the plant's q̇ of joint '{}' is {v:.3} rad/s at t = {t:.4} s, beyond max_velocity = {limit}",
                    shared.model.joint_names[j]
                )),
                None => {
                    self.set_reason(format_args!("env {index}: Ẑ at t = {t:.4} s is beyond max_velocity = {limit} rad/s or not finite"))
                }
            }
            *terminated = true;
            *reward -= shared.options.termination_cost * shared.steps.saturating_sub(k) as f64;
            return Ok(true);
        }
        if k >= shared.steps {
            *truncated = true;
            return Ok(true);
        }
        Ok(false)
    }

    /// Keep `reason` as why the episode ended (into the capacity reserved once).
    fn set_reason(&mut self, reason: std::fmt::Arguments<'_>) {
        use std::fmt::Write;
        self.divergence.clear();
        let _ = self.divergence.write_fmt(reason);
        self.has_divergence = true;
    }

    /// A non-finite plant state is a divergence naming the arm, the time, the joint and the value
    /// (the loop's own check; a fast plant is a termination here, not an error).
    fn check_plant(&self, shared: &Shared) -> Result<()> {
        check_state(&shared.model, self.io.state(), f64::INFINITY, "the plant's", self.io.tick(), shared.config.dt).map_err(|e| match e {
            NopError::Divergence { time, step, message } => {
                NopError::Divergence { time, step, message: format!("env {}: {message}", self.index) }
            }
            other => other,
        })
    }

    /// The observation at the current tick into `obs` (obs_dim).
    fn observe(&mut self, shared: &Shared, obs: &mut [f64]) {
        let (n, dt) = (shared.model.nv(), shared.config.dt);
        let k = self.io.tick();
        let (meas, rest) = obs.split_at_mut(2 * n);
        meas.copy_from_slice(self.io.measurement());
        rest[0] = (k - self.io.measured_tick()) as f64 * dt;
        let (desired, rest) = rest[1..].split_at_mut(3 * n);
        shared.desired(k, true, desired);
        let rest = if shared.options.observe_inputs {
            let (inputs, rest) = rest.split_at_mut(shared.delay_steps * n);
            let held = self.plant_delay_steps(shared) * n;
            match (self.io.channel(), &self.compensator) {
                (Some(ch), _) => ch.copy_recent(k, &mut inputs[..held]),
                (None, Some(c)) => c.delay_line().copy_oldest_first(&mut inputs[..held]),
                (None, None) => unreachable!("an arm without a compensator has a channel of its own"),
            }
            // A shorter delay than the longest: the rest of the window repeats the newest input.
            if held < inputs.len() {
                let (filled, pad) = inputs.split_at_mut(held);
                let newest = if held == 0 { self.io.applied() } else { &filled[held - n..] };
                for row in pad.chunks_exact_mut(n) {
                    row.copy_from_slice(newest);
                }
            }
            rest
        } else {
            rest
        };
        if shared.options.observe_prediction {
            rest[..2 * n].copy_from_slice(&self.z);
        }
    }
}
