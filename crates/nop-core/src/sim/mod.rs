//! The delayed closed loop: configuration, delay line, sampling, reference,
//! controller, integrator, predictors and the simulation itself.

pub mod adaptation;
pub mod compensator;
pub mod config;
pub mod controlled;
pub mod controller;
pub mod delay;
pub mod delay_estimate;
pub mod delay_line;
pub mod episode;
pub mod identify;
pub mod integrator;
pub mod plant_delay;
pub mod predictor;
pub mod reference;
pub mod rng;
pub mod sampling;
pub mod simulate;
pub mod team;
pub mod timing;
pub mod vec_env;

pub use adaptation::{Adaptation, AdaptationOptions, AdaptationStats};
pub use compensator::{CallTimes, Compensator, CompensatorOptions, CompensatorStats};
pub use config::SimConfig;
pub use controlled::{Controlled, RobotSide};
pub use delay::{ArrivalSchedule, DelayVariation};
pub use delay_estimate::{identify_delay, DelayEstimateOptions, DelayEstimateStats, DelayEstimator, IdentifiedDelay};
pub use delay_line::DelayLine;
pub use episode::{Episode, EpisodeStart};
pub use identify::{identify_log, Identified};
pub use integrator::{Dynamics, DynamicsLanes};
pub use plant_delay::{PlantChannel, PlantDelay};
pub use predictor::{
    Case1Predictor, Case2Predictor, GuardedPredictor, NoPrediction, NumericalPredictor, PicardPredictor, Predictor, ResidualPredictor,
};
pub use reference::Reference;
pub use sampling::{Sampling, Schedule};
pub use simulate::{simulate, SimResult};
pub use vec_env::{EnvOptions, FlowCounts, VecEnv};
