//! The rigid-body robot as a [`System`]: X = [q, q̇], f = [q̇, ABA(q, q̇, τ)],
//! the computed-torque controller against a joint reference. Through
//! [`crate::system::run_system`] it reproduces the robot loop
//! ([`crate::sim::simulate::run_loop`]) bit for bit.

use rand_chacha::ChaCha8Rng;

use crate::error::{NopError, Result};
use crate::robot::data::Data;
use crate::robot::model::Model;
use crate::sim::controller::{holding_torque, ComputedTorque};
use crate::sim::rng::uniform;
use crate::sim::{Dynamics, Reference, SimConfig};
use crate::system::System;

/// A robot, its controller (gains and torque limits from the config) and its reference.
#[derive(Clone, Debug)]
pub struct RigidBody<'m> {
    /// The robot.
    pub model: &'m Model,
    /// The desired joint trajectory.
    pub reference: Reference,
    /// K_p, 1/s².
    pub kp: f64,
    /// K_d, 1/s.
    pub kd: f64,
    /// τ_max per joint, N·m.
    pub limits: Vec<f64>,
}

impl<'m> RigidBody<'m> {
    /// The robot with the controller and the sinusoid reference of `config`.
    pub fn from_config(model: &'m Model, config: &SimConfig) -> Self {
        RigidBody {
            model,
            reference: Reference::from_config(config, model),
            kp: config.kp,
            kd: config.kd,
            limits: config.torque_limits(model),
        }
    }
}

/// The robot's scratch: its `Data`, the friction buffer and the controller's.
pub struct RigidBodyWork {
    data: Data,
    tau_net: Vec<f64>,
    controller: ComputedTorque,
    acceleration: Vec<f64>,
}

impl System for RigidBody<'_> {
    type Work = RigidBodyWork;

    fn name(&self) -> &str {
        &self.model.name
    }

    fn state_names(&self) -> Vec<String> {
        let q = self.model.joint_names.iter().map(|j| format!("q[{j}]"));
        q.chain(self.model.joint_names.iter().map(|j| format!("q̇[{j}]"))).collect()
    }

    fn input_names(&self) -> Vec<String> {
        self.model.joint_names.iter().map(|j| format!("τ[{j}]")).collect()
    }

    fn state_dim(&self) -> usize {
        2 * self.model.nv()
    }

    fn input_dim(&self) -> usize {
        self.model.nv()
    }

    fn position_dim(&self) -> usize {
        self.model.nv()
    }

    fn workspace(&self) -> RigidBodyWork {
        RigidBodyWork {
            data: Data::new(self.model),
            tau_net: vec![0.0; self.model.nv()],
            controller: ComputedTorque::new(self.kp, self.kd, self.limits.clone()),
            acceleration: vec![0.0; self.model.nv()],
        }
    }

    #[inline]
    fn rhs(&self, work: &mut RigidBodyWork, x: &[f64], u: &[f64], dx: &mut [f64]) {
        Dynamics::rhs(self.model, &mut work.data, &mut work.tau_net, x, u, dx);
    }

    #[inline]
    fn control(&self, work: &mut RigidBodyWork, x: &[f64], t: f64, u: &mut [f64]) {
        work.controller.command(self.model, &mut work.data, &self.reference, x, t, u);
    }

    fn desired(&self, work: &mut RigidBodyWork, t: f64, x: &mut [f64]) {
        let (q, v) = x.split_at_mut(self.model.nv());
        self.reference.eval(t, q, v, &mut work.acceleration);
    }

    fn initial_state(&self, config: &SimConfig, rng: &mut ChaCha8Rng) -> Vec<f64> {
        // As `sim::simulate::initial_state`: q around the reference offset, q̇ around 0.
        let n = self.model.nv();
        let r = config.initial_state_range;
        (0..2 * n)
            .map(|i| {
                let centre = if i < n && !config.reference_offset.is_empty() { config.reference_offset[i] } else { 0.0 };
                centre + uniform(rng, -r, r)
            })
            .collect()
    }

    fn hold_input(&self, work: &mut RigidBodyWork, x0: &[f64], u: &mut [f64]) -> Result<()> {
        holding_torque(self.model, &mut work.data, &x0[..self.model.nv()], &self.limits, u)
    }

    fn noise_sigma(&self, config: &SimConfig) -> Vec<f64> {
        let n = self.model.nv();
        (0..2 * n).map(|i| if i < n { config.noise_std_q } else { config.noise_std_v }).collect()
    }

    fn check(&self, x: &[f64], config: &SimConfig) -> std::result::Result<(), String> {
        let n = self.model.nv();
        for (i, value) in x.iter().enumerate() {
            let joint = &self.model.joint_names[i % n];
            let name = if i < n { "q" } else { "q̇" };
            if !value.is_finite() {
                return Err(format!("{name} of joint '{joint}' is {value}"));
            }
            if i >= n && value.abs() > config.max_velocity {
                return Err(format!("q̇ of joint '{joint}' is {value:.3} rad/s, beyond max_velocity = {}", config.max_velocity));
            }
        }
        Ok(())
    }

    fn validate(&self, config: &SimConfig) -> Result<()> {
        config.validate(self.model)?;
        if self.reference.nv() != self.model.nv() {
            return Err(NopError::Shape { what: "reference joints".into(), expected: self.model.nv(), got: self.reference.nv() });
        }
        Ok(())
    }

    fn robot(&self) -> Option<(&Model, &Reference)> {
        Some((self.model, &self.reference))
    }

    fn describe(&self) -> serde_json::Value {
        serde_json::json!({
            "kind": "robot",
            "name": self.model.name,
            "state_names": self.state_names(),
            "input_names": self.input_names(),
            "dynamics_hash": self.model.dynamics_hash(),
        })
    }
}
