//! The closed-loop experiment's parameters, defaulting to the paper's.

use crate::error::{NopError, Result};
use crate::limits::{self, whole_steps, whole_steps_at_most};
#[allow(unused_imports)] // for the doc links
use crate::params::Params;
use crate::robot::model::Model;
pub use crate::sim::delay::DelayVariation;

/// The fields of [`SimConfig`], declared once: doc, `name: type = default,
/// "unit";`. The struct, its `Default`, its field table and the Python
/// properties are generated from this list: `sim_config_fields!(callback!{extra})`
/// calls `callback! { {extra} <the list> }`.
#[macro_export]
macro_rules! sim_config_fields {
    ($callback:ident ! { $($extra:tt)* }) => {
        $callback! {
            { $($extra)* }
            /// Integration and control step.
            dt: f64 = 0.001, "s";
            /// Input delay D; a whole multiple of dt. With a varying delay, its base D_0.
            delay: f64 = 0.2, "s";
            /// How the delay varies in time around `delay`: constant (the default),
            /// {kind = "sinusoid", amplitude, frequency} (D_0 + a sin ωt, a·ω < 1) or
            /// {kind = "piecewise", times, delays}; known to the predictor (see `sim::delay`).
            delay_variation: DelayVariation = DelayVariation::Constant {}, "s, rad/s";
            /// Simulated time; a whole multiple of dt.
            duration: f64 = 20.0, "s";
            /// Proportional gain K_p of the computed-torque law.
            kp: f64 = 40.0, "1/s²";
            /// Derivative gain K_d.
            kd: f64 = 14.0, "1/s";
            /// Torque clip ±τ_max on every joint.
            torque_limit: f64 = 60.0, "N·m";
            /// Clip at the URDF effort limits instead of torque_limit.
            use_urdf_effort_limits: bool = false, "-";
            /// Reference amplitude A in q_d = q_0 + A sin(ω t + φ_j).
            reference_amplitude: f64 = 0.2, "rad";
            /// Reference angular frequency ω.
            reference_frequency: f64 = 0.6, "rad/s";
            /// Reference phases φ_j, one per joint; empty means linspace(0, π/2, nv).
            reference_phases: Vec<f64> = Vec::new(), "rad";
            /// Reference offset q_0, one per joint; empty means zeros.
            reference_offset: Vec<f64> = Vec::new(), "rad";
            /// Initial q and q̇ drawn uniformly in ±this around the reference offset and zero.
            initial_state_range: f64 = 0.01, "rad, rad/s";
            /// Measurement noise standard deviation σ on q.
            noise_std_q: f64 = 0.005, "rad";
            /// Measurement noise standard deviation σ on q̇.
            noise_std_v: f64 = 0.005, "rad/s";
            /// Disturbance torque noise σ added to the applied input at every step.
            torque_noise_std: f64 = 0.0, "N·m";
            /// Divergence bound on |q̇_j| of the plant and of the prediction.
            max_velocity: f64 = 100.0, "rad/s";
            /// Step of the classical predictors' grid (numerical RK4 steps, Picard
            /// trapezoid intervals before sub-stepping); a whole multiple of dt, or 0
            /// for dt itself (the exact predictor). Coarser steps trade accuracy for
            /// time; the held inputs enter each coarse step through their moments.
            predictor_step: f64 = 0.0, "s";
            /// RK4 sub-steps of the plant per step dt, inputs held: stiff joint
            /// friction (b·dt/I/substeps above about 2.5) needs several. Changes
            /// neither the controller, the predictors nor dt.
            plant_substeps: usize = 1, "-";
            /// Picard predictor: trapezoid sub-steps M per predictor step.
            picard_substeps: usize = 1, "-";
            /// Picard predictor: stop when the largest update is below this.
            picard_tolerance: f64 = 1e-6, "-";
            /// Picard predictor: iteration cap (an error when reached).
            picard_max_iterations: usize = 200, "-";
            /// Guarded neural predictors ("case1+guard", "case2+guard"): step of
            /// the coarse numerical predictor each neural prediction is checked
            /// against; a whole multiple of dt (50 ms: 4 RK4 steps, 16
            /// forward-dynamics calls at D = 0.2 s; beyond D, one step over D).
            guard_step: f64 = 0.05, "s";
            /// Guarded neural predictors: fall back to the exact numerical
            /// predictor when the neural Ẑ and the coarse one differ by more
            /// than this in any component (max norm over q in rad and q̇ in
            /// rad/s). Measured: at most 0.092 on the paper's experiment with the
            /// shipped operators (seeds 0–5, no fallback); 0.1 keeps them within
            /// 5.1 % of the exact predictor over `nop envelope`'s grid, 0.15 within
            /// 15 % (README, "Outside the training distribution").
            guard_threshold: f64 = 0.1, "rad, rad/s";
        }
    };
}

/// Declare a parameter struct, its `Default` and its [`Params`] field table
/// from a `…_fields!` list.
#[macro_export]
#[doc(hidden)]
macro_rules! declare_params {
    ({ $(#[$meta:meta])* $vis:vis struct $name:ident; what = $what:literal; }
     $( $(#[doc = $doc:literal])* $field:ident : $ty:ty = $default:expr, $unit:literal; )*) => {
        $(#[$meta])*
        #[derive(Clone, Debug, PartialEq, serde::Serialize, serde::Deserialize)]
        #[serde(default, deny_unknown_fields)]
        $vis struct $name {
            $(
                $(#[doc = $doc])*
                #[doc = ""]
                #[doc = concat!("Unit: ", $unit, ". Default: `", stringify!($default), "`.")]
                pub $field: $ty,
            )*
        }

        impl Default for $name {
            fn default() -> Self {
                $name { $( $field: $default, )* }
            }
        }

        impl $crate::params::Params for $name {
            const FIELDS: &'static [$crate::params::Field] = &[
                $( $crate::params::Field { name: stringify!($field), unit: $unit, doc: concat!($($doc),*), kind: stringify!($ty) }, )*
            ];
            const WHAT: &'static str = $what;
        }
    };
}

sim_config_fields!(declare_params! {
    /// Parameters of one closed-loop simulation. Every field has a unit and a
    /// default (the paper's xArm6 experiment); [`SimConfig::validate`] checks
    /// them, [`Params`] reads and writes them (JSON, TOML, YAML).
    pub struct SimConfig;
    what = "config";
});

impl SimConfig {
    /// The paper's data rollouts: its experiment with measurement noise σ = 0.01
    /// on q and q̇ (the training data of the shipped operators).
    pub fn paper_data() -> SimConfig {
        SimConfig { noise_std_q: 0.01, noise_std_v: 0.01, ..SimConfig::default() }
    }

    /// This configuration for a robot of its own description: the torque clip
    /// at the URDF effort limits when every movable joint has a finite, positive
    /// one (`use_urdf_effort_limits`), else `torque_limit` as it is. The gains,
    /// the reference (phases linspace(0, π/2, nv) when empty) and every other
    /// field apply to any nv unchanged. The bundled xArm6 keeps the paper's
    /// ±`torque_limit`.
    pub fn for_robot(&self, model: &Model) -> SimConfig {
        if model.source == crate::robot::bundled::XARM6_SOURCE {
            return self.clone();
        }
        let present = model.nv() > 0 && model.effort_limits.iter().all(|e| e.is_finite() && *e > 0.0);
        SimConfig { use_urdf_effort_limits: present, ..self.clone() }
    }

    /// Check every field; `model` checks the per-joint lists.
    pub fn validate(&self, model: &Model) -> Result<()> {
        if model.nv() == 0 {
            return Err(NopError::config("robot", &model.name, "a robot with at least one movable joint"));
        }
        self.validate_loop()?;
        for (field, list) in [("reference_phases", &self.reference_phases), ("reference_offset", &self.reference_offset)] {
            if !list.is_empty() && list.len() != model.nv() {
                return Err(NopError::config(field, format!("{list:?}"), format!("empty or {} values (one per joint)", model.nv())));
            }
            if let Some(x) = list.iter().find(|x| !x.is_finite()) {
                return Err(NopError::config(field, x, "finite numbers"));
            }
        }
        if self.use_urdf_effort_limits {
            if let Some(j) = (0..model.nv()).find(|&j| model.effort_limits[j].is_nan() || model.effort_limits[j] <= 0.0) {
                return Err(NopError::config(
                    "use_urdf_effort_limits",
                    true,
                    format!("effort limits > 0, but joint '{}' has {}", model.joint_names[j], model.effort_limits[j]),
                ));
            }
        }
        Ok(())
    }

    /// Check every field that does not depend on a robot (the loop's own:
    /// steps, delay, noise, predictors); the systems of [`crate::system`] use it.
    pub fn validate_loop(&self) -> Result<()> {
        let positive = |field: &str, x: f64| {
            if x.is_finite() && x > 0.0 {
                Ok(())
            } else {
                Err(NopError::config(field, x, "a finite number > 0"))
            }
        };
        let non_negative = |field: &str, x: f64| {
            if x.is_finite() && x >= 0.0 {
                Ok(())
            } else {
                Err(NopError::config(field, x, "a finite number ≥ 0"))
            }
        };
        positive("dt", self.dt)?;
        if !(limits::MIN_DT..=limits::MAX_DT).contains(&self.dt) {
            return Err(NopError::config("dt", self.dt, format!("a step in [{}, {}] s", limits::MIN_DT, limits::MAX_DT)));
        }
        let delay_steps = whole_steps_at_most("delay", self.delay, self.dt, limits::MAX_DELAY_STEPS)?;
        self.delay_variation.validate(self.delay, self.dt)?;
        if whole_steps_at_most("duration", self.duration, self.dt, limits::MAX_STEPS)? == 0 {
            return Err(NopError::config("duration", self.duration, "at least one step dt"));
        }
        non_negative("kp", self.kp)?;
        non_negative("kd", self.kd)?;
        positive("torque_limit", self.torque_limit)?;
        non_negative("reference_amplitude", self.reference_amplitude)?;
        if !self.reference_frequency.is_finite() {
            return Err(NopError::config("reference_frequency", self.reference_frequency, "a finite number"));
        }
        non_negative("initial_state_range", self.initial_state_range)?;
        non_negative("noise_std_q", self.noise_std_q)?;
        non_negative("noise_std_v", self.noise_std_v)?;
        non_negative("torque_noise_std", self.torque_noise_std)?;
        positive("max_velocity", self.max_velocity)?;
        if whole_steps("predictor_step", self.predictor_step, self.dt)? > self.delay_steps().max(1) {
            return Err(NopError::config(
                "predictor_step",
                self.predictor_step,
                format!("at most the delay D = {} s (or 0 for dt)", self.delay),
            ));
        }
        if self.plant_substeps == 0 || self.plant_substeps > limits::MAX_PLANT_SUBSTEPS {
            return Err(NopError::config(
                "plant_substeps",
                self.plant_substeps,
                format!("an integer in 1..={}", limits::MAX_PLANT_SUBSTEPS),
            ));
        }
        if self.picard_substeps == 0 || self.picard_substeps > limits::MAX_PICARD_SUBSTEPS {
            return Err(NopError::config(
                "picard_substeps",
                self.picard_substeps,
                format!("an integer in 1..={}", limits::MAX_PICARD_SUBSTEPS),
            ));
        }
        let nodes = delay_steps.div_ceil(self.predictor_step_steps()) as u128 * self.picard_substeps as u128 + 1;
        if nodes > limits::MAX_PICARD_NODES as u128 {
            return Err(NopError::config(
                "picard_substeps",
                self.picard_substeps,
                format!("at most {} Picard grid nodes (delay steps / predictor step × substeps), got {nodes}", limits::MAX_PICARD_NODES),
            ));
        }
        positive("picard_tolerance", self.picard_tolerance)?;
        if self.picard_max_iterations == 0 || self.picard_max_iterations > limits::MAX_PICARD_ITERATIONS {
            return Err(NopError::config(
                "picard_max_iterations",
                self.picard_max_iterations,
                format!("an integer in 1..={}", limits::MAX_PICARD_ITERATIONS),
            ));
        }
        // Any delay is valid without a guard: a step beyond D is one step over the delay line.
        if whole_steps_at_most("guard_step", self.guard_step, self.dt, limits::MAX_STEPS)? == 0 {
            return Err(NopError::config("guard_step", self.guard_step, format!("a whole multiple of dt = {} s, at least dt", self.dt)));
        }
        positive("guard_threshold", self.guard_threshold)?;
        Ok(())
    }

    /// Number of delay steps N = D / dt.
    pub fn delay_steps(&self) -> usize {
        (self.delay / self.dt).round() as usize
    }

    /// The most delay steps max_t D(t)/dt (N for a constant delay).
    pub fn max_delay_steps(&self) -> usize {
        (self.delay_variation.max_delay(self.delay) / self.dt).round() as usize
    }

    /// Plant steps per predictor step, k = predictor_step / dt (1 for 0).
    pub fn predictor_step_steps(&self) -> usize {
        ((self.predictor_step / self.dt).round() as usize).max(1)
    }

    /// Plant steps per step of the guard's coarse check, guard_step / dt (at least 1).
    pub fn guard_step_steps(&self) -> usize {
        ((self.guard_step / self.dt).round() as usize).max(1)
    }

    /// Number of simulated steps K = duration / dt.
    pub fn steps(&self) -> usize {
        (self.duration / self.dt).round() as usize
    }

    /// Torque clip per joint.
    pub fn torque_limits(&self, model: &Model) -> Vec<f64> {
        if self.use_urdf_effort_limits {
            model.effort_limits.clone()
        } else {
            vec![self.torque_limit; model.nv()]
        }
    }
}
