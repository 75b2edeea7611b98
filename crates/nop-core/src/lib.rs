//! nop-core: delay-compensating predictor feedback for robots.
//!
//! The dynamics follow Pinocchio's Model/Data split: an immutable [`Model`]
//! built from URDF, a [`Data`] workspace per thread, and one free function per
//! algorithm ([`rnea`], [`aba`], [`crba`], [`nonlinear_effects`], [`gravity`]).

// The numeric kernels index several arrays of one length in lockstep.
#![allow(clippy::needless_range_loop)]

pub mod dynamics;
pub mod error;
pub mod io;
pub mod limits;
pub mod math;
pub mod neural;
pub mod params;
pub mod robot;
pub mod rollouts;
pub mod sim;
pub mod system;

pub use dynamics::aba::{aba, aba_lanes};
pub use dynamics::crba::crba;
pub use dynamics::energy::{kinetic_energy, potential_energy};
pub use dynamics::gravity::gravity;
pub use dynamics::nonlinear_effects::nonlinear_effects;
pub use dynamics::regressor::{inertial_parameters, joint_torque_regressor};
pub use dynamics::rnea::rnea;
pub use error::{NopError, Result};
pub use params::{Field, Params};
pub use robot::data::Data;
pub use robot::model::{JointKind, Model};

/// The version of nop-core, recorded in every artefact.
pub const VERSION: &str = env!("CARGO_PKG_VERSION");

/// The Cargo profile this build was made with: "release" (`make build`, `cargo bench`), "ci"
/// (`make test`'s: no LTO, parallel codegen), "debug", ...; recorded beside every timing.
pub const BUILD_PROFILE: &str = env!("NOP_BUILD_PROFILE");
