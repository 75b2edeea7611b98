//! A unicycle (wheeled mobile robot) tracking a figure eight: the second
//! built-in [`System`], and the template for adding one.
//!
//! State x = (p_x, p_y, θ) (m, m, rad), input u = (v, ω) (m/s, rad/s):
//! ṗ_x = v cos θ, ṗ_y = v sin θ, θ̇ = ω.
//!
//! Controller: Kanayama, Kimura, Miyazaki and Noguchi, "A stable tracking
//! control method for an autonomous mobile robot", IEEE ICRA 1990. With the
//! reference posture (x_r, y_r, θ_r) and velocities (v_r, ω_r), the error in
//! the robot's frame e_x = cos θ Δx + sin θ Δy, e_y = −sin θ Δx + cos θ Δy,
//! e_θ = θ_r − θ (Δ = reference − robot) gives
//! v = v_r cos e_θ + K_x e_x, ω = ω_r + v_r (K_y e_y + K_θ sin e_θ),
//! clipped to ±v_max, ±ω_max. It reads e_θ only through sin and cos, so θ
//! needs no wrapping. (The L4DC 2025 predictor-feedback repository of Bhan,
//! Krstic et al. also uses a unicycle, stabilised to the origin by a
//! time-varying feedback; tracking a moving reference exercises the delay
//! compensation harder.)
//!
//! Reference: the figure eight x_r = A sin Ωt, y_r = (A/2) sin 2Ωt, with
//! θ_r = atan2(ẏ_r, ẋ_r) on its continuous branch (within (−3π/2, π/2]),
//! v_r = |ṗ_r| > 0 and ω_r = (ẋ_r ÿ_r − ẏ_r ẍ_r) / v_r².

use rand_chacha::ChaCha8Rng;

use crate::declare_params;
use crate::error::{NopError, Result};
use crate::sim::rng::uniform;
use crate::sim::SimConfig;
use crate::system::System;

/// The fields of [`UnicycleParams`], declared once (see [`crate::sim_config_fields`]).
#[macro_export]
macro_rules! unicycle_fields {
    ($callback:ident ! { $($extra:tt)* }) => {
        $callback! {
            { $($extra)* }
            /// Figure-eight amplitude A: x_r = A sin Ωt, y_r = (A/2) sin 2Ωt.
            amplitude: f64 = 1.0, "m";
            /// Figure-eight angular frequency Ω.
            frequency: f64 = 0.5, "rad/s";
            /// Kanayama gain K_x on the along-track error.
            k_x: f64 = 1.0, "1/s";
            /// Kanayama gain K_y on the cross-track error.
            k_y: f64 = 4.0, "1/m²";
            /// Kanayama gain K_θ on the heading error.
            k_theta: f64 = 2.0, "1/m";
            /// Speed clip ±v_max.
            max_speed: f64 = 2.0, "m/s";
            /// Turn-rate clip ±ω_max.
            max_turn_rate: f64 = 3.0, "rad/s";
            /// Divergence bound on |p_x| and |p_y|.
            max_distance: f64 = 100.0, "m";
        }
    };
}

unicycle_fields!(declare_params! {
    /// The unicycle's reference, controller gains and limits (the loop's dt,
    /// delay, noise and schedule are the [`SimConfig`]'s; its noise_std_q is
    /// σ on p_x, p_y and θ, its initial_state_range the initial offset from
    /// the reference's start, in m and rad).
    pub struct UnicycleParams;
    what = "unicycle";
});

/// The unicycle of [`UnicycleParams`].
#[derive(Clone, Debug, Default, PartialEq)]
pub struct Unicycle {
    /// Its parameters.
    pub params: UnicycleParams,
}

impl Unicycle {
    /// A unicycle with these parameters.
    pub fn new(params: UnicycleParams) -> Self {
        Unicycle { params }
    }

    /// The reference posture and velocities at t: (x_r, y_r, θ_r, v_r, ω_r).
    pub fn reference(&self, t: f64) -> [f64; 5] {
        let (a, w) = (self.params.amplitude, self.params.frequency);
        let ((s1, c1), (s2, c2)) = ((w * t).sin_cos(), (2.0 * w * t).sin_cos());
        let (dx, dy) = (a * w * c1, a * w * c2);
        let (ddx, ddy) = (-a * w * w * s1, -2.0 * a * w * w * s2);
        let speed2 = dx * dx + dy * dy;
        let mut heading = dy.atan2(dx);
        // The continuous branch of the eight's heading lies within (−3π/2, π/2].
        if heading > std::f64::consts::FRAC_PI_2 {
            heading -= std::f64::consts::TAU;
        }
        [a * s1, 0.5 * a * s2, heading, speed2.sqrt(), (dx * ddy - dy * ddx) / speed2]
    }
}

impl System for Unicycle {
    type Work = ();

    fn name(&self) -> &str {
        "unicycle"
    }

    fn state_names(&self) -> Vec<String> {
        ["x", "y", "theta"].map(String::from).to_vec()
    }

    fn input_names(&self) -> Vec<String> {
        ["v", "omega"].map(String::from).to_vec()
    }

    fn state_dim(&self) -> usize {
        3
    }

    fn input_dim(&self) -> usize {
        2
    }

    fn position_dim(&self) -> usize {
        2
    }

    fn workspace(&self) {}

    #[inline]
    fn rhs(&self, _: &mut (), x: &[f64], u: &[f64], dx: &mut [f64]) {
        let (s, c) = x[2].sin_cos();
        dx[0] = u[0] * c;
        dx[1] = u[0] * s;
        dx[2] = u[1];
    }

    #[inline]
    fn control(&self, _: &mut (), x: &[f64], t: f64, u: &mut [f64]) {
        let p = &self.params;
        let [xr, yr, thr, vr, wr] = self.reference(t);
        let (s, c) = x[2].sin_cos();
        let (ddx, ddy) = (xr - x[0], yr - x[1]);
        let (ex, ey, eth) = (c * ddx + s * ddy, -s * ddx + c * ddy, thr - x[2]);
        u[0] = (vr * eth.cos() + p.k_x * ex).clamp(-p.max_speed, p.max_speed);
        u[1] = (wr + vr * (p.k_y * ey + p.k_theta * eth.sin())).clamp(-p.max_turn_rate, p.max_turn_rate);
    }

    fn desired(&self, _: &mut (), t: f64, x: &mut [f64]) {
        x.copy_from_slice(&self.reference(t)[..3]);
    }

    fn initial_state(&self, config: &SimConfig, rng: &mut ChaCha8Rng) -> Vec<f64> {
        let r = config.initial_state_range;
        self.reference(0.0)[..3].iter().map(|c| c + uniform(rng, -r, r)).collect()
    }

    fn hold_input(&self, _: &mut (), _: &[f64], u: &mut [f64]) -> Result<()> {
        // At rest until the first command arrives.
        u.fill(0.0);
        Ok(())
    }

    fn noise_sigma(&self, config: &SimConfig) -> Vec<f64> {
        vec![config.noise_std_q; 3]
    }

    fn check(&self, x: &[f64], _: &SimConfig) -> std::result::Result<(), String> {
        for (i, name) in ["x", "y", "theta"].iter().enumerate() {
            if !x[i].is_finite() {
                return Err(format!("{name} of the unicycle is {}", x[i]));
            }
        }
        let limit = self.params.max_distance;
        if x[0].abs() > limit || x[1].abs() > limit {
            return Err(format!("position ({:.3}, {:.3}) m of the unicycle is beyond max_distance = {limit}", x[0], x[1]));
        }
        Ok(())
    }

    fn validate(&self, config: &SimConfig) -> Result<()> {
        // The loop's fields; the robot's (gains, torque clip, joint reference) do not apply.
        config.validate_loop()?;
        let p = &self.params;
        for (field, x) in [
            ("amplitude", p.amplitude),
            ("frequency", p.frequency),
            ("max_speed", p.max_speed),
            ("max_turn_rate", p.max_turn_rate),
            ("max_distance", p.max_distance),
        ] {
            if !(x.is_finite() && x > 0.0) {
                return Err(NopError::config(format!("unicycle.{field}"), x, "a finite number > 0"));
            }
        }
        for (field, x) in [("k_x", p.k_x), ("k_y", p.k_y), ("k_theta", p.k_theta)] {
            if !(x.is_finite() && x >= 0.0) {
                return Err(NopError::config(format!("unicycle.{field}"), x, "a finite number ≥ 0"));
            }
        }
        Ok(())
    }

    fn describe(&self) -> serde_json::Value {
        serde_json::json!({
            "kind": "unicycle",
            "name": "unicycle",
            "state_names": self.state_names(),
            "input_names": self.input_names(),
            "params": crate::Params::to_map(&self.params),
        })
    }
}
