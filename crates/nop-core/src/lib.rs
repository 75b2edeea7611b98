//! nop-core: delay-compensating predictor feedback for robots.
//!
//! The dynamics follow Pinocchio's Model/Data split: an immutable [`Model`]
//! built from URDF, a [`Data`] workspace per thread, and one free function per
//! algorithm ([`rnea`], [`aba`], [`crba`], [`nonlinear_effects`], [`gravity`]).

// The numeric kernels index several arrays of one length in lockstep.
#![allow(clippy::needless_range_loop)]

pub mod data;
pub mod dynamics;
pub mod error;
pub mod io;
pub mod lanes;
pub mod model;
pub mod neural;
pub mod params;
pub mod plant;
pub mod robots;
pub mod rollouts;
pub mod sim;
pub mod spatial;
pub mod system;
pub mod team;
pub mod trig;
pub mod urdf_guard;
pub mod wire;

pub use data::Data;
pub use dynamics::aba::{aba, aba_lanes};
pub use dynamics::crba::crba;
pub use dynamics::energy::{kinetic_energy, potential_energy};
pub use dynamics::gravity::gravity;
pub use dynamics::nonlinear_effects::nonlinear_effects;
pub use dynamics::regressor::{inertial_parameters, joint_torque_regressor};
pub use dynamics::rnea::rnea;
pub use error::{NopError, Result};
pub use model::{JointKind, Model};
pub use params::{Field, Params};

/// The version of nop-core, recorded in every artefact.
pub const VERSION: &str = env!("CARGO_PKG_VERSION");
