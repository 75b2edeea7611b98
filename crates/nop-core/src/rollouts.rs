//! Training data for the neural predictors: many noisy closed-loop rollouts
//! in parallel, each sampled every `stride` steps into (input, label) pairs.
//!
//! Pair j of rollout r at step k (time T = k·dt) holds the noisy measured
//! state X(T) + noise, the delay line at T (N inputs, oldest first), the
//! Case 2 label P(0) (the numerical predictor from that measurement and line),
//! the Case 1 label Z over [T, T + h] (the flow from P(0) under
//! `u = κ(Z, t + D)`, H + 1 points) and the reference the flow tracked
//! (`[q_d, q̇_d, q̈_d]` at T + D + s·dt, s = 0..H). Rollout r draws everything
//! from streams seeded by (seed, r), so the data never depends on threads.
//!
//! **A time-varying delay** (`SimConfig::delay_variation`, see
//! [`crate::sim::delay`]): the line at step k holds the L_k = σ_k − k inputs
//! the plant receives before the newest command arrives; the pair stores it
//! padded to N_max = `max_delay_steps` rows ([`pad_history`]), the horizon
//! L_k·dt in `delay`, and the label P(0) ≈ X(t_{σ_k}) (the exact predictor
//! over the L_k inputs). The reference rows start at t_{σ_k}, the time the
//! loop's controller tracks; the Case 1 label is the flow from P(0) one step
//! per row, which under a varying delay is not the loop's trajectory (its
//! flow repeats inputs): only Case 2 trains on such data. With a constant
//! delay `delay` is N·dt for every pair and every other array is unchanged.
//!
//! **One generator.** The skeleton (the arrays, one chunk per rollout in
//! parallel, a pair every `stride` steps, cancel and count, each rollout run
//! only as long as its pairs need) is written once, over a pair source: the
//! robot here, any [`crate::system::System`] in [`crate::system::rollouts`]
//! (reference rows of n, not 3nv, components there).

use std::sync::atomic::{AtomicBool, AtomicUsize, Ordering};

use rand_chacha::ChaCha8Rng;
use rayon::prelude::*;

use crate::declare_params;
use crate::error::{check_len, NopError, Result};
use crate::limits::{self, whole_steps_at_most};
use crate::robot::model::Model;
use crate::sim::controller::ComputedTorque;
use crate::sim::delay::pad_history;
use crate::sim::rng::{normal, stream_rng, uniform, Stream};
use crate::sim::simulate::{run_loop, LoopSpec, Observer};
use crate::sim::{DelayLine, Dynamics, NumericalPredictor, Reference, Sampling, SimConfig};

/// The fields of [`RolloutOptions`], declared once (see [`crate::sim_config_fields`]).
#[macro_export]
macro_rules! rollout_options_fields {
    ($callback:ident ! { $($extra:tt)* }) => {
        $callback! {
            { $($extra)* }
            /// Training pairs to produce.
            n_pairs: usize = 20_000, "-";
            /// Steps between two pairs of one rollout.
            stride: usize = 20, "-";
            /// Case 1 horizon h (H = h/dt steps, H + 1 points).
            horizon: f64 = 0.05, "s";
            /// Measurement schedule of the data rollouts (the resets).
            sampling: Sampling = Sampling::Uniform { h: 0.05 }, "s";
            /// Reference amplitude drawn uniformly per rollout in [min, max].
            amplitude_range: [f64; 2] = [0.2, 0.2], "rad";
            /// Reference frequency drawn uniformly per rollout in [min, max].
            frequency_range: [f64; 2] = [0.6, 0.6], "rad/s";
            /// Draw each joint's reference phase uniformly in [0, 2π) per rollout.
            random_phases: bool = false, "-";
        }
    };
}

rollout_options_fields!(declare_params! {
    /// How the dataset is drawn (the closed loop itself is a [`SimConfig`]).
    pub struct RolloutOptions;
    what = "rollout options";
});

impl RolloutOptions {
    /// Check against the closed-loop configuration and the robot (`nv`).
    pub fn validate(&self, config: &SimConfig, nv: usize) -> Result<()> {
        if self.n_pairs == 0 {
            return Err(NopError::config_debug("n_pairs", 0, "at least one pair"));
        }
        if config.delay_steps() == 0 {
            return Err(NopError::config_debug("delay", config.delay, "a delay of at least one step: the operators map the input history"));
        }
        if self.stride == 0 {
            return Err(NopError::config_debug("stride", 0, "at least one step"));
        }
        let horizon = whole_steps_at_most("horizon", self.horizon, config.dt, limits::MAX_HORIZON_STEPS)?;
        if horizon == 0 {
            return Err(NopError::config_debug("horizon", self.horizon, "at least one step dt"));
        }
        // The arrays' size, before anything is allocated (f64: the larger store).
        let nv = nv as u128;
        let per_pair = 2 * nv + config.max_delay_steps() as u128 * nv + 2 * nv + (horizon as u128 + 1) * 5 * nv + 3;
        let bytes = self.n_pairs as u128 * per_pair * 8;
        if bytes > limits::MAX_DATASET_BYTES {
            return Err(NopError::config_debug(
                "n_pairs",
                self.n_pairs,
                format!(
                    "a dataset of at most {} GiB ({} pairs at this delay and horizon)",
                    limits::MAX_DATASET_BYTES >> 30,
                    limits::MAX_DATASET_BYTES / (per_pair * 8)
                ),
            ));
        }
        self.sampling.validate(config.dt)?;
        for (field, [lo, hi]) in [("amplitude_range", self.amplitude_range), ("frequency_range", self.frequency_range)] {
            if !(lo.is_finite() && hi.is_finite() && lo <= hi) {
                return Err(NopError::config_debug(field, [lo, hi], "finite [min, max] with min ≤ max"));
            }
        }
        if self.amplitude_range[0] < 0.0 {
            return Err(NopError::config_debug("amplitude_range", self.amplitude_range, "amplitudes ≥ 0"));
        }
        if self.pairs_per_rollout(config) == 0 {
            return Err(NopError::config_debug("stride", self.stride, "a stride shorter than the rollout duration"));
        }
        Ok(())
    }

    /// Pairs one rollout yields: K / stride, rounded up.
    pub fn pairs_per_rollout(&self, config: &SimConfig) -> usize {
        config.steps().div_ceil(self.stride)
    }

    /// Rollouts needed for `n_pairs`.
    pub fn rollouts(&self, config: &SimConfig) -> usize {
        self.n_pairs.div_ceil(self.pairs_per_rollout(config))
    }

    /// Pairs that rollouts `range` hold in the run of `n_pairs`: all of each,
    /// the run's last one cut at `n_pairs`. `ConfigError` (field `rollouts`)
    /// for an empty range or one past the run's rollouts.
    pub fn range_pairs(&self, config: &SimConfig, range: &std::ops::Range<usize>) -> Result<usize> {
        let all = self.rollouts(config);
        if range.start >= range.end || range.end > all {
            return Err(NopError::config_debug(
                "rollouts",
                [range.start, range.end],
                format!("a non-empty range [start, end) within the run's {all} rollouts"),
            ));
        }
        let per = self.pairs_per_rollout(config);
        Ok((range.end * per).min(self.n_pairs) - range.start * per)
    }

    /// H = horizon / dt.
    pub fn horizon_steps(&self, config: &SimConfig) -> usize {
        (self.horizon / config.dt).round() as usize
    }
}

/// Element type of the stored arrays.
pub trait Store: Copy + Send + Sync + Default + 'static {
    /// Convert from the computation's f64.
    fn from_f64(x: f64) -> Self;
}

impl Store for f64 {
    #[inline(always)]
    fn from_f64(x: f64) -> Self {
        x
    }
}

impl Store for f32 {
    #[inline(always)]
    fn from_f64(x: f64) -> Self {
        x as f32
    }
}

/// The dataset's arrays, row-major, pair-major, allocated once for all pairs.
pub struct DatasetArrays<T: Store> {
    /// (n, 2nv) noisy measurement.
    pub measurement: Vec<T>,
    /// (n, N, nv) delay line, oldest first (N_max rows, padded, under a varying delay).
    pub input_history: Vec<T>,
    /// (n, 2nv) Case 2 label P(0).
    pub prediction: Vec<T>,
    /// (n, H+1, 2nv) Case 1 label.
    pub horizon: Vec<T>,
    /// (n, H+1, 3nv) reference [q_d, q̇_d, q̈_d] over the horizon, at t + D.
    pub reference: Vec<T>,
    /// (n,) pair time within its rollout, s.
    pub time: Vec<f64>,
    /// (n,) the prediction horizon L_k·dt of each pair, s (D for a constant delay).
    pub delay: Vec<f64>,
    /// (n,) rollout index.
    pub rollout: Vec<u32>,
}

/// The per-rollout closed-loop configuration: the base config with the
/// rollout's randomised reference.
pub fn rollout_config(config: &SimConfig, options: &RolloutOptions, model: &Model, seed: u64, rollout: u64) -> SimConfig {
    let mut rng = stream_rng(seed, rollout, Stream::Scenario);
    let mut c = config.clone();
    c.reference_amplitude = uniform(&mut rng, options.amplitude_range[0], options.amplitude_range[1]);
    c.reference_frequency = uniform(&mut rng, options.frequency_range[0], options.frequency_range[1]);
    if options.random_phases {
        c.reference_phases = (0..model.nv()).map(|_| uniform(&mut rng, 0.0, std::f64::consts::TAU)).collect();
    }
    c
}

/// Case 1 label: the flow `Z_{s+1} = RK4(Z_s, κ(Z_s, desired_s))` from `p0`
/// over H steps, against `desired` ((H+1) × 3nv rows); writes (H+1) × 2nv.
/// The flow integrates `dynamics` (`substeps` RK4 steps per control step, of
/// the dynamics' own dt); κ uses `control`'s model (the nominal one when the
/// flow is a plant's), or the flow's own when `None`.
#[allow(clippy::too_many_arguments)]
pub fn horizon_label(
    dynamics: &mut Dynamics,
    mut control: Option<&mut Dynamics>,
    substeps: usize,
    controller: &mut ComputedTorque,
    p0: &[f64],
    desired: &[f64],
    z: &mut [f64],
    u: &mut [f64],
    out: &mut [f64],
) {
    let w = p0.len();
    let n = w / 2;
    let points = out.len() / w;
    z.copy_from_slice(p0);
    for s in 0..points {
        out[s * w..(s + 1) * w].copy_from_slice(z);
        if s + 1 < points {
            let row = &desired[s * 3 * n..(s + 1) * 3 * n];
            match control.as_deref_mut() {
                Some(c) => controller.command_to(&c.model, &mut c.data, row, z, u),
                None => controller.command_to(&dynamics.model, &mut dynamics.data, row, z, u),
            }
            for _ in 0..substeps {
                dynamics.rk4_step(z, u);
            }
        }
    }
}

/// Both labels for one (measurement, delay line, reference rows) input, as
/// the generator computes them; for independent re-checks of stored pairs.
pub fn label_pair(
    model: &Model,
    config: &SimConfig,
    measurement: &[f64],
    history: &[f64],
    desired: &[f64],
) -> Result<(Vec<f64>, Vec<f64>)> {
    config.validate(model)?;
    let (n, w) = (model.nv(), 2 * model.nv());
    check_len("measurement", measurement.len(), w)?;
    // A varying delay's pair holds L_k ≤ N_max real inputs (the caller drops the padding).
    let delay = if config.delay_variation.is_constant() || history.len() > config.max_delay_steps() * n {
        config.delay_steps()
    } else {
        history.len() / n
    };
    check_len("input_history", history.len(), delay * n)?;
    if desired.is_empty() || !desired.len().is_multiple_of(3 * n) {
        return Err(NopError::Shape { what: "reference rows".into(), expected: 3 * n, got: desired.len() });
    }
    let mut line = DelayLine::new(delay, &vec![0.0; n]);
    let mut sink = vec![0.0; n];
    for i in 0..delay {
        line.push(&history[i * n..(i + 1) * n], &mut sink);
    }
    let mut dynamics = Dynamics::new(model, config.dt);
    let mut controller = ComputedTorque::new(config.kp, config.kd, config.torque_limits(model));
    let mut p0 = vec![0.0; w];
    NumericalPredictor::exact().predict(&mut dynamics, measurement, &line, 0.0, &mut p0)?;
    let points = desired.len() / (3 * n);
    let mut horizon = vec![0.0; points * w];
    let (mut z, mut u) = (vec![0.0; w], vec![0.0; n]);
    horizon_label(&mut dynamics, None, 1, &mut controller, &p0, desired, &mut z, &mut u, &mut horizon);
    Ok((p0, horizon))
}

/// Generate the dataset with rayon (inside the caller's pool). `done` counts
/// finished pairs; setting `cancel` stops every worker within one pair.
pub fn generate<T: Store>(
    model: &Model,
    plant: Option<&Model>,
    config: &SimConfig,
    options: &RolloutOptions,
    seed: u64,
    cancel: &AtomicBool,
    done: &AtomicUsize,
) -> Result<DatasetArrays<T>> {
    let all = options.rollouts(config);
    generate_range(model, plant, config, options, seed, 0..all, cancel, done)
}

/// The pairs of rollouts `range` (`start..end`, of the [`RolloutOptions::rollouts`]
/// rollouts of the run `(seed, options.n_pairs)`), as [`generate`] would store
/// them: concatenating the results of consecutive ranges gives [`generate`]'s
/// arrays bit for bit, the last rollout of the run cut at `n_pairs` as there.
#[allow(clippy::too_many_arguments)]
pub fn generate_range<T: Store>(
    model: &Model,
    plant: Option<&Model>,
    config: &SimConfig,
    options: &RolloutOptions,
    seed: u64,
    range: std::ops::Range<usize>,
    cancel: &AtomicBool,
    done: &AtomicUsize,
) -> Result<DatasetArrays<T>> {
    config.validate(model)?;
    options.validate(config, model.nv())?;
    if let Some(p) = plant {
        if !p.same_joints(model) {
            return Err(NopError::config_debug("robot", &p.joint_names, format!("the model's joints {:?}", model.joint_names)));
        }
    }
    generate_pairs(&RobotPairs { model, plant, config, options, seed }, config, options, range, cancel, done)
}

/// The widths of one pair's rows in the arrays of [`DatasetArrays`], in elements.
#[derive(Clone, Copy, Debug)]
pub(crate) struct PairWidths {
    pub(crate) measurement: usize,
    pub(crate) input_history: usize,
    pub(crate) prediction: usize,
    pub(crate) horizon: usize,
    pub(crate) reference: usize,
}

/// One labelled pair as its labeller holds it (f64), to be stored.
pub(crate) struct PairRows<'a> {
    pub(crate) measurement: &'a [f64],
    pub(crate) input_history: &'a [f64],
    pub(crate) prediction: &'a [f64],
    pub(crate) horizon: &'a [f64],
    pub(crate) reference: &'a [f64],
    /// The pair's prediction horizon, s.
    pub(crate) delay: f64,
}

/// What `generate_pairs` draws pairs from: the robot (this module) or any
/// system ([`crate::system::rollouts`]). The skeleton (the arrays, one chunk
/// per rollout in parallel, a pair every `stride` steps, cancel and count,
/// the rollout run only as long as its pairs need) is written once; a source
/// says how wide the rows are, how a rollout is set up and run, and how a pair is labelled.
pub(crate) trait PairSource: Sync {
    /// What a rollout's loop and its labels share (the robot's randomised
    /// configuration and reference).
    type Scenario;
    /// A rollout's label workspaces, allocated once per rollout.
    type Labeller<'s>: PairLabeller
    where
        Self: 's;

    /// The widths of a pair's rows.
    fn widths(&self) -> PairWidths;

    /// Rollout `r`'s scenario.
    fn scenario(&self, r: usize) -> Self::Scenario;

    /// Rollout `r`'s labeller.
    fn labeller<'s>(&'s self, scenario: &'s Self::Scenario, r: usize) -> Result<Self::Labeller<'s>>;

    /// Run rollout `r`'s closed loop for `duration` seconds (exact predictor,
    /// nothing recorded), calling `observer` at every step.
    fn run(&self, scenario: &Self::Scenario, duration: f64, r: usize, observer: &mut Observer<'_>) -> Result<()>;
}

/// Labels one pair at a time from the loop's true state and delay line.
pub(crate) trait PairLabeller {
    /// The pair at time `t` from the true state `x` and the delay line.
    fn label(&mut self, x: &[f64], line: &DelayLine, t: f64) -> Result<()>;

    /// The current pair.
    fn rows(&self) -> PairRows<'_>;
}

/// The pairs of rollouts `range` from `source`, in parallel (inside the
/// caller's rayon pool): rollout r fills its own chunk of every array, so the
/// data never depends on threads. `done` counts finished pairs; setting
/// `cancel` stops every worker within one pair. The options are validated.
pub(crate) fn generate_pairs<Src: PairSource, T: Store>(
    source: &Src,
    config: &SimConfig,
    options: &RolloutOptions,
    range: std::ops::Range<usize>,
    cancel: &AtomicBool,
    done: &AtomicUsize,
) -> Result<DatasetArrays<T>> {
    let pairs = options.range_pairs(config, &range)?;
    let wd = source.widths();
    let per = options.pairs_per_rollout(config);
    let mut out = DatasetArrays::zeroed(pairs, &wd);
    // One chunk of every array per rollout; the run's last rollout may be shorter.
    let chunks = (
        out.measurement.par_chunks_mut(per * wd.measurement),
        out.input_history.par_chunks_mut(per * wd.input_history),
        out.prediction.par_chunks_mut(per * wd.prediction),
        out.horizon.par_chunks_mut(per * wd.horizon),
        out.reference.par_chunks_mut(per * wd.reference),
        out.time.par_chunks_mut(per),
        out.delay.par_chunks_mut(per),
        out.rollout.par_chunks_mut(per),
    );
    chunks.into_par_iter().enumerate().try_for_each(
        |(i, (measurement, input_history, prediction, horizon, reference, time, delay, rollout))| {
            let mut chunk = Chunk { measurement, input_history, prediction, horizon, reference, time, delay, rollout };
            let (r, pairs) = (range.start + i, chunk.time.len());
            let scenario = source.scenario(r);
            let mut labeller = source.labeller(&scenario, r)?;
            let mut j = 0;
            let mut observe = |k: usize, x: &[f64], line: &DelayLine| -> Result<()> {
                if !k.is_multiple_of(options.stride) || j >= pairs {
                    return Ok(());
                }
                if cancel.load(Ordering::Relaxed) {
                    return Err(NopError::Interrupted);
                }
                let t = k as f64 * config.dt;
                labeller.label(x, line, t)?;
                chunk.store(j, t, r, &labeller.rows());
                j += 1;
                done.fetch_add(1, Ordering::Relaxed);
                Ok(())
            };
            // Only as much of the rollout as its pairs need.
            let duration = ((pairs - 1) * options.stride + 1) as f64 * config.dt;
            source.run(&scenario, duration, r, &mut observe)?;
            debug_assert_eq!(j, pairs);
            Ok(())
        },
    )?;
    Ok(out)
}

impl<T: Store> DatasetArrays<T> {
    /// Zeroed arrays for `pairs` pairs of rows `widths` wide.
    fn zeroed(pairs: usize, widths: &PairWidths) -> Self {
        DatasetArrays {
            measurement: vec![T::default(); pairs * widths.measurement],
            input_history: vec![T::default(); pairs * widths.input_history],
            prediction: vec![T::default(); pairs * widths.prediction],
            horizon: vec![T::default(); pairs * widths.horizon],
            reference: vec![T::default(); pairs * widths.reference],
            time: vec![0.0; pairs],
            delay: vec![0.0; pairs],
            rollout: vec![0; pairs],
        }
    }
}

/// One rollout's share of every array of [`DatasetArrays`] (`time.len()` pairs).
struct Chunk<'c, T> {
    measurement: &'c mut [T],
    input_history: &'c mut [T],
    prediction: &'c mut [T],
    horizon: &'c mut [T],
    reference: &'c mut [T],
    time: &'c mut [f64],
    delay: &'c mut [f64],
    rollout: &'c mut [u32],
}

impl<T: Store> Chunk<'_, T> {
    /// `rows` as pair `j` (at time `t`, of rollout `r`), in the store's type.
    #[inline]
    fn store(&mut self, j: usize, t: f64, r: usize, rows: &PairRows<'_>) {
        put(self.measurement, j, rows.measurement);
        put(self.input_history, j, rows.input_history);
        put(self.prediction, j, rows.prediction);
        put(self.horizon, j, rows.horizon);
        put(self.reference, j, rows.reference);
        self.time[j] = t;
        self.delay[j] = rows.delay;
        self.rollout[j] = r as u32;
    }
}

/// The robot's pairs: what every rollout of one [`generate`] call shares.
struct RobotPairs<'a> {
    model: &'a Model,
    plant: Option<&'a Model>,
    config: &'a SimConfig,
    options: &'a RolloutOptions,
    seed: u64,
}

/// A robot rollout's configuration (the randomised reference's parameters) and its reference.
struct RobotScenario {
    config: SimConfig,
    reference: Reference,
}

impl PairSource for RobotPairs<'_> {
    type Scenario = RobotScenario;
    type Labeller<'s>
        = PairLabels<'s>
    where
        Self: 's;

    fn widths(&self) -> PairWidths {
        let (n, w, delay) = (self.model.nv(), 2 * self.model.nv(), self.config.max_delay_steps());
        let points = self.options.horizon_steps(self.config) + 1;
        PairWidths { measurement: w, input_history: delay * n, prediction: w, horizon: points * w, reference: points * 3 * n }
    }

    fn scenario(&self, r: usize) -> RobotScenario {
        let config = rollout_config(self.config, self.options, self.model, self.seed, r as u64);
        let reference = Reference::from_config(&config, self.model);
        RobotScenario { config, reference }
    }

    fn labeller<'s>(&'s self, scenario: &'s RobotScenario, r: usize) -> Result<PairLabels<'s>> {
        Ok(PairLabels::new(self, &scenario.config, &scenario.reference, r))
    }

    fn run(&self, scenario: &RobotScenario, duration: f64, r: usize, observer: &mut Observer<'_>) -> Result<()> {
        let needed = SimConfig { duration, ..scenario.config.clone() };
        let spec = LoopSpec {
            plant: self.plant.unwrap_or(self.model),
            model: self.model,
            config: &needed,
            sampling: &self.options.sampling,
            reference: &scenario.reference,
            adaptation: None,
            delays: Default::default(),
        };
        run_loop(&spec, &mut NumericalPredictor::exact(), self.seed, r as u64, false, observer)?;
        Ok(())
    }
}

/// One rollout's label workspaces and the current pair, allocated once per rollout.
struct PairLabels<'a> {
    /// Whether the labels are a plant's own future rather than the model's prediction.
    from_plant: bool,
    /// RK4 steps of `labels` per control step.
    substeps: usize,
    /// The dynamics the labels integrate (the plant's, or the model's).
    labels: Dynamics<'a>,
    /// The model's workspace for κ when the labels are a plant's.
    control: Dynamics<'a>,
    controller: ComputedTorque,
    reference: &'a Reference,
    noise: ChaCha8Rng,
    sigma: Vec<f64>,
    delay: f64,
    /// N = D_0/dt (the varying delay's reference times are written around it).
    delay_steps: usize,
    /// Real inputs L_k of the current pair's history.
    len: usize,
    dt: f64,
    meas: Vec<f64>,
    p0: Vec<f64>,
    z: Vec<f64>,
    u: Vec<f64>,
    hist: Vec<f64>,
    desired: Vec<f64>,
    horizon: Vec<f64>,
}

impl<'a> PairLabels<'a> {
    /// Workspaces for rollout `r` under its configuration `rcfg` and reference.
    fn new(job: &RobotPairs<'a>, rcfg: &SimConfig, reference: &'a Reference, r: usize) -> Self {
        let RobotPairs { model, plant, config, options, seed } = *job;
        let (n, w, points) = (model.nv(), 2 * model.nv(), options.horizon_steps(config) + 1);
        // Labels: the exact predictor on the model from the measurement, or,
        // with a plant, the plant's true future (its own dynamics from the true
        // state under the same inputs: what logs of the real robot record).
        let substeps = if plant.is_some() { config.plant_substeps } else { 1 };
        PairLabels {
            from_plant: plant.is_some(),
            substeps,
            labels: Dynamics::new(plant.unwrap_or(model), config.dt / substeps as f64),
            control: Dynamics::new(model, config.dt),
            controller: ComputedTorque::new(rcfg.kp, rcfg.kd, rcfg.torque_limits(model)),
            reference,
            noise: stream_rng(seed, r as u64, Stream::PairNoise),
            sigma: (0..w).map(|i| if i < n { rcfg.noise_std_q } else { rcfg.noise_std_v }).collect(),
            delay: rcfg.delay,
            delay_steps: rcfg.delay_steps(),
            len: 0,
            dt: config.dt,
            meas: vec![0.0; w],
            p0: vec![0.0; w],
            z: vec![0.0; w],
            u: vec![0.0; n],
            hist: vec![0.0; config.max_delay_steps() * n],
            desired: vec![0.0; points * 3 * n],
            horizon: vec![0.0; points * w],
        }
    }
}

impl PairLabeller for PairLabels<'_> {
    /// The pair at time `t` from the true state `x` and the delay line: the
    /// noisy measurement, P(0), the reference rows, the Case 1 label, the line.
    fn label(&mut self, x: &[f64], line: &DelayLine, t: f64) -> Result<()> {
        for ((m, &x), &sigma) in self.meas.iter_mut().zip(x).zip(&self.sigma) {
            *m = x + sigma * normal(&mut self.noise);
        }
        if self.from_plant {
            // The plant's own future: its sub-steps from the true state under the held inputs.
            self.p0.copy_from_slice(x);
            for i in 0..line.len() {
                for _ in 0..self.substeps {
                    self.labels.rk4_step(&mut self.p0, line.get(i));
                }
            }
        } else {
            NumericalPredictor::exact().predict(&mut self.labels, &self.meas, line, t, &mut self.p0)?;
        }
        // t_{σ_k}, written as the loop writes it (t + D for a constant delay, bit for bit).
        let extra = line.len() as f64 - self.delay_steps as f64;
        self.reference.fill_rows(t + self.delay + extra * self.dt, self.dt, &mut self.desired);
        let control = self.from_plant.then_some(&mut self.control);
        horizon_label(
            &mut self.labels,
            control,
            self.substeps,
            &mut self.controller,
            &self.p0,
            &self.desired,
            &mut self.z,
            &mut self.u,
            &mut self.horizon,
        );
        self.len = pad_history(line, &mut self.hist, |x| x);
        Ok(())
    }

    #[inline]
    fn rows(&self) -> PairRows<'_> {
        PairRows {
            measurement: &self.meas,
            input_history: &self.hist,
            prediction: &self.p0,
            horizon: &self.horizon,
            reference: &self.desired,
            delay: self.len as f64 * self.dt,
        }
    }
}

/// `src` as row `j` of `dst` (rows as long as `src`), converted to the store type.
#[inline]
fn put<T: Store>(dst: &mut [T], j: usize, src: &[f64]) {
    let row = &mut dst[j * src.len()..(j + 1) * src.len()];
    row.iter_mut().zip(src).for_each(|(d, s)| *d = T::from_f64(*s));
}
