//! What a [`Compensator`](crate::sim::Compensator) closes its loop around:
//! the robot ([`Model`], its computed-torque controller and joint reference)
//! or any [`System`] (its own controller κ through its [`Flow`]).
//!
//! The compensator is one generic type, `Compensator<'m, P, S>`: the
//! delay line, the measurement replay, the lazy flow of Ẑ and the statistics
//! are written once; what differs per plant (the flow the predictor steps, the
//! controller, the input that holds the initial state, the check of Ẑ,
//! online adaptation) is the few functions of [`Controlled`]. Each plant's
//! compensator is monomorphised on its own side (no trait object in the
//! ticks), so the robot's is the code it was before it became generic.

use crate::error::{NopError, Result};
use crate::robot::model::Model;
use crate::sim::adaptation::Adaptation;
use crate::sim::config::SimConfig;
use crate::sim::controller::{holding_torque, ComputedTorque};
use crate::sim::integrator::Dynamics;
use crate::sim::predictor::Plant;
use crate::sim::reference::Reference;
use crate::system::{Flow, System};

/// `Err(Divergence)` naming the joint when a state [q, q̇] (`what`: "the plant's", "the prediction's")
/// is non-finite or its q̇ is beyond `limit` at step k.
pub fn check_state(model: &Model, x: &[f64], limit: f64, what: &str, k: usize, dt: f64) -> Result<()> {
    let n = model.nv();
    // Every tick of every arm passes here: the common case in one cheap pass, the names only on failure.
    if x.iter().all(|v| v.is_finite()) && x[n..].iter().all(|v| v.abs() <= limit) {
        return Ok(());
    }
    for (i, value) in x.iter().enumerate() {
        let joint = &model.joint_names[i % n];
        let name = if i < n { "q" } else { "q̇" };
        if !value.is_finite() {
            return Err(NopError::Divergence {
                time: k as f64 * dt,
                step: k,
                message: format!("{what} {name} of joint '{joint}' is {value}"),
            });
        }
        if i >= n && value.abs() > limit {
            return Err(NopError::Divergence {
                time: k as f64 * dt,
                step: k,
                message: format!("{what} q̇ of joint '{joint}' is {value:.3} rad/s, beyond max_velocity = {limit}"),
            });
        }
    }
    Ok(())
}

/// A plant a compensator controls: its side of the compensator (the flow of
/// Ẑ and the controller) and what the ticks ask of it.
pub trait Controlled: Plant + Sized {
    /// The compensator's own part of the plant: the model's flow (the
    /// predictor's integrator) and the controller's state.
    type Side<'m>: Send
    where
        Self: 'm;

    /// The flow the predictor steps.
    fn flow<'a, 'm>(side: &'a mut Self::Side<'m>) -> &'a mut Self::Flow<'m>
    where
        Self: 'm;

    /// The model the controller and predictor believe in.
    fn model<'a>(side: &'a Self::Side<'_>) -> &'a Self;

    /// The joint reference the predictor may read (the robot's, when given).
    fn reference<'a>(side: &'a Self::Side<'_>) -> Option<&'a Reference>;

    /// Whether [`command`](Controlled::command) can run (the robot needs a reference).
    fn check_command(side: &Self::Side<'_>) -> Result<()>;

    /// κ(Ẑ, t) into `u`.
    fn command(side: &mut Self::Side<'_>, z: &[f64], t: f64, u: &mut [f64]);

    /// The input that holds the plant at the state `x` (the delay line's
    /// contents before t = 0): the robot's gravity compensation at q, clipped.
    fn hold(side: &mut Self::Side<'_>, x: &[f64], u: &mut [f64]) -> Result<()>;

    /// Ẑ must be finite and within the plant's bounds before a command is computed from it.
    fn check_prediction(side: &Self::Side<'_>, z: &[f64], config: &SimConfig, k: usize) -> Result<()>;

    /// One online-adaptation update of the model from the measurement `x` at tick k.
    fn observe(side: &mut Self::Side<'_>, adaptation: &mut Adaptation, k: usize, x: &[f64]) -> Result<()>;

    /// The adapted model back to its nominal parameters.
    fn reset_adaptation(side: &mut Self::Side<'_>, adaptation: &mut Adaptation);
}

/// The robot's side of a compensator: its dynamics (the predictor's flow),
/// the computed-torque controller and the reference of `command`.
#[derive(Debug)]
pub struct RobotSide<'m> {
    /// The model's dynamics (adapted online when adaptation is on).
    pub dynamics: Dynamics<'m>,
    /// The computed-torque controller (gains and limits of the config).
    pub controller: ComputedTorque,
    /// The desired trajectory of `command`; `None` with setpoints per call.
    pub reference: Option<Reference>,
}

impl Controlled for Model {
    type Side<'m> = RobotSide<'m>;

    #[inline(always)]
    fn flow<'a, 'm>(side: &'a mut RobotSide<'m>) -> &'a mut Dynamics<'m>
    where
        Model: 'm,
    {
        &mut side.dynamics
    }

    #[inline(always)]
    fn model<'a>(side: &'a RobotSide<'_>) -> &'a Model {
        &side.dynamics.model
    }

    fn reference<'a>(side: &'a RobotSide<'_>) -> Option<&'a Reference> {
        side.reference.as_ref()
    }

    #[inline]
    fn check_command(side: &RobotSide<'_>) -> Result<()> {
        if side.reference.is_none() {
            return Err(NopError::config(
                "reference",
                "None",
                "a Reference for command(); with setpoints per call use command_to(), with your own controller predict() and record()",
            ));
        }
        Ok(())
    }

    #[inline]
    fn command(side: &mut RobotSide<'_>, z: &[f64], t: f64, u: &mut [f64]) {
        let RobotSide { dynamics, controller, reference } = side;
        let reference = reference.as_ref().expect("check_command before command");
        controller.command(&dynamics.model, &mut dynamics.data, reference, z, t, u);
    }

    fn hold(side: &mut RobotSide<'_>, x: &[f64], u: &mut [f64]) -> Result<()> {
        let model = &*side.dynamics.model;
        holding_torque(model, &mut side.dynamics.data, &x[..model.nv()], &side.controller.limits, u)
    }

    #[inline]
    fn check_prediction(side: &RobotSide<'_>, z: &[f64], config: &SimConfig, k: usize) -> Result<()> {
        check_state(&side.dynamics.model, z, config.max_velocity, "the prediction's", k, config.dt)
    }

    fn observe(side: &mut RobotSide<'_>, adaptation: &mut Adaptation, k: usize, x: &[f64]) -> Result<()> {
        let dynamics = &mut side.dynamics;
        if adaptation.observe(dynamics.model.to_mut(), &mut dynamics.data, k, x)? {
            dynamics.substeps = adaptation.substeps();
        }
        Ok(())
    }

    fn reset_adaptation(side: &mut RobotSide<'_>, adaptation: &mut Adaptation) {
        adaptation.reset(side.dynamics.model.to_mut());
        side.dynamics.substeps = adaptation.substeps();
    }
}

impl<S: System> Controlled for S {
    type Side<'m>
        = Flow<'m, S>
    where
        S: 'm;

    #[inline(always)]
    fn flow<'a, 'm>(side: &'a mut Flow<'m, S>) -> &'a mut Flow<'m, S>
    where
        S: 'm,
    {
        side
    }

    #[inline(always)]
    fn model<'a>(side: &'a Flow<'_, S>) -> &'a S {
        side.system
    }

    fn reference<'a>(side: &'a Flow<'_, S>) -> Option<&'a Reference> {
        side.system.robot().map(|(_, reference)| reference)
    }

    #[inline(always)]
    fn check_command(_: &Flow<'_, S>) -> Result<()> {
        Ok(())
    }

    #[inline]
    fn command(side: &mut Flow<'_, S>, z: &[f64], t: f64, u: &mut [f64]) {
        side.control(z, t, u);
    }

    fn hold(side: &mut Flow<'_, S>, x: &[f64], u: &mut [f64]) -> Result<()> {
        side.system.hold_input(&mut side.work, x, u)
    }

    #[inline]
    fn check_prediction(side: &Flow<'_, S>, z: &[f64], config: &SimConfig, k: usize) -> Result<()> {
        side.system.check(z, config).map_err(|message| NopError::Divergence {
            time: k as f64 * config.dt,
            step: k,
            message: format!("the prediction's {message}"),
        })
    }

    fn observe(side: &mut Flow<'_, S>, _: &mut Adaptation, _: usize, _: &[f64]) -> Result<()> {
        Err(adaptation_is_robot_only(side.system.name()))
    }

    fn reset_adaptation(_: &mut Flow<'_, S>, _: &mut Adaptation) {}
}

/// Online adaptation estimates a robot's inertial parameters: refused for another system.
pub(crate) fn adaptation_is_robot_only(system: &str) -> NopError {
    NopError::config(
        "adaptation",
        system,
        "a robot (online adaptation estimates the inertial parameters of a robot's links); the system has none",
    )
}
