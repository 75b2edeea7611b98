//! Systems beyond rigid arms: ẋ = f(x, u(t − D)) with its own state and
//! input sizes, controller and reference, behind one trait.
//!
//! The closed loop ([`simulate::run_system`]: the one
//! [`crate::sim::Compensator`], generic over the plant through
//! [`crate::sim::Controlled`], in the one loop driver of
//! [`crate::sim::simulate::run_loop`], with the system as its plant), every
//! predictor of the one [`crate::sim::Predictor`] trait (generic over the
//! plant through [`crate::sim::predictor::Plant`]; Case 1 needs a robot) and
//! dataset generation ([`rollouts::generate`]: the robot's generator of
//! [`crate::rollouts`], with the system's pair labels) are generic over
//! [`System`]; samples, prediction, flow, delay line and the time-varying
//! delay of [`crate::sim::delay`] are the robot's code, and so is the RK4
//! arithmetic. Two systems are built
//! in: [`RigidBody`] (the robot of `Model` + computed torque + sinusoid,
//! bit-identical to the robot loop, `tests/system.rs`) and [`Unicycle`]
//! (Kanayama's tracking controller). Online adaptation and `command_to` stay
//! the robot's.
//!
//! **Adding a system** is one small file: a struct with its parameters and an
//! `impl System` of the eleven methods below (see `unicycle.rs`, about 150
//! lines with its reference and controller); then `run_system`, the
//! predictors and `rollouts::generate` work with it unchanged.

pub mod flow;
pub mod predictor;
pub mod rigid_body;
pub mod rollouts;
pub mod simulate;
pub mod unicycle;

pub use flow::Flow;
pub use predictor::{SystemCase2, SystemNumerical, SystemPredictor, SystemUncompensated};
pub use rigid_body::RigidBody;
pub use simulate::{run_system, SystemResult, SystemSpec};
pub use unicycle::{Unicycle, UnicycleParams};

use rand_chacha::ChaCha8Rng;

use crate::error::Result;
use crate::sim::SimConfig;

/// A controlled system with input delay: the plant ẋ = f(x, u), the nominal
/// controller u = κ(x, t) against its reference, and what the loop needs to
/// start and watch it. States have [`state_dim`](System::state_dim)
/// components, inputs [`input_dim`](System::input_dim).
pub trait System: Sync {
    /// Per-thread scratch for [`rhs`](System::rhs) and [`control`](System::control),
    /// allocated once by [`workspace`](System::workspace) (hot paths allocate nothing).
    type Work: Send;

    /// Name recorded in results, datasets and model cards ("unicycle", a robot's name).
    fn name(&self) -> &str;

    /// Names of the state components, in order (for errors, results, cards).
    fn state_names(&self) -> Vec<String>;

    /// Names of the input components, in order.
    fn input_names(&self) -> Vec<String>;

    /// State size n.
    fn state_dim(&self) -> usize;

    /// Input size m.
    fn input_dim(&self) -> usize;

    /// The leading state components that are positions (the paper's
    /// position prediction error is over these): nv for a robot, 2 (x, y) for
    /// the unicycle.
    fn position_dim(&self) -> usize;

    /// Scratch for one thread.
    fn workspace(&self) -> Self::Work;

    /// f(x, u) into `dx`.
    fn rhs(&self, work: &mut Self::Work, x: &[f64], u: &[f64], dx: &mut [f64]);

    /// κ(x, t): the input that makes the system track its reference at time
    /// `t` from state `x` (the loop passes the predicted state and t + D).
    fn control(&self, work: &mut Self::Work, x: &[f64], t: f64, u: &mut [f64]);

    /// The desired state X_d(t) (the tracking error is |X − X_d|).
    fn desired(&self, work: &mut Self::Work, t: f64, x: &mut [f64]);

    /// The initial state, drawn from `rng` (the (seed, index) initial-state
    /// stream) within `config.initial_state_range` of the reference's start.
    fn initial_state(&self, config: &SimConfig, rng: &mut ChaCha8Rng) -> Vec<f64>;

    /// The input held before t = 0 (the delay line's initial contents) for
    /// the initial state `x0`.
    fn hold_input(&self, work: &mut Self::Work, x0: &[f64], u: &mut [f64]) -> Result<()>;

    /// Measurement noise σ per state component under `config`.
    fn noise_sigma(&self, config: &SimConfig) -> Vec<f64>;

    /// `Err(message)` when a state has diverged (non-finite, or beyond the
    /// system's bounds); the loop turns it into [`crate::NopError::Divergence`].
    fn check(&self, x: &[f64], config: &SimConfig) -> std::result::Result<(), String>;

    /// Check the configuration and the system's own parameters together.
    fn validate(&self, config: &SimConfig) -> Result<()>;

    /// The robot and its joint reference when the system is one (`RigidBody`):
    /// predictors that read joints or the joint reference (Case 1, model
    /// cards of robots) use them; `None` (the default) for other systems.
    fn robot(&self) -> Option<(&crate::robot::model::Model, &crate::sim::Reference)> {
        None
    }

    /// What the system is, as recorded in results, datasets and model cards:
    /// name, state and input names, parameters.
    fn describe(&self) -> serde_json::Value;
}
