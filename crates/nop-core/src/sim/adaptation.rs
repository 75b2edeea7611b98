//! Online adaptation: recursive least squares on the momentum balance, fed
//! into the model the controller and the predictor use.
//!
//! **Why momentum.** Measurements are sparse (tens of ms apart) and noisy;
//! differentiating them for q̈ would amplify the noise. The generalised
//! momentum p = M(q) q̇ obeys ṗ = τ − τ_f + Ṁq̇ − C q̇ − g, with no q̈. Over
//! the interval [t_a, t_b] between two measurements, the plant received the
//! inputs the compensator sent D earlier, known exactly, so
//!
//! ```text
//! ∫τ dt = [M q̇]_a^b − ∫ W(q, q̇) θ dt + ∫ τ_f dt,   W θ = Ṁq̇ − C q̇ − g,
//! ```
//!
//! linear in the inertial parameters θ (the joint-torque regressor,
//! [`crate::dynamics::regressor`]: M q̇ = Y(q, 0, q̇) − Y(q, 0, 0),
//! C q̇ + g = Y(q, q̇, 0), Ṁq̇ by a central difference of M(q) q̇ along q̇)
//! and in the viscous damping b (∫ b q̇ dt, the same quadrature of the measured q̇). The
//! integral of W is that of the quadratic through W at the interval's ends
//! and the measurement before (the trapezoid when there is none).
//!
//! **Estimator.** The change Δ of the chosen bodies' parameters (and of the
//! damping) from the nominal model is estimated by recursive least squares
//! with forgetting λ, one vector observation (nv rows) per interval, from a
//! Gaussian prior around the nominal model (standard deviations in
//! [`AdaptationOptions`]): directions the motion does not excite stay at the
//! nominal values instead of drifting. Each estimate is written into the
//! model in place after every update, projected onto physical rigid bodies
//! (a positive definite pseudo-inertia: the rotational inertia's poorly
//! excited directions are the noisy ones) and dampings ≥ 0, and counted when
//! projected; one with a body of mass ≤ 0 is not applied, and counted. The
//! filter itself keeps the unprojected estimate.

use crate::declare_params;
use crate::dynamics::cholesky::{cholesky_in_place, cholesky_solve};
use crate::dynamics::gravity::gravity;
use crate::dynamics::regressor::{
    body_inertia_from_parameters, inertial_parameters, is_physical, joint_torque_regressor, project_physical, PARAMETERS_PER_BODY,
};
use crate::error::{NopError, Result};
use crate::robot::data::Data;
use crate::robot::model::Model;

/// The fields of [`AdaptationOptions`], declared once (see [`crate::sim_config_fields`]).
#[macro_export]
macro_rules! adaptation_options_fields {
    ($callback:ident ! { $($extra:tt)* }) => {
        $callback! {
            { $($extra)* }
            /// Estimate an unknown payload on `payload_link`: a point mass (its mass and
            /// centre of mass, four parameters) added to the link. Its inertia about the
            /// link follows from them, so every estimate is a physical body.
            payload: bool = true, "-";
            /// The link carrying the payload, by URDF name; empty: the last body (the
            /// end effector of a serial arm).
            payload_link: String = String::new(), "-";
            /// Prior standard deviation of the payload's mass (prior mean 0).
            prior_payload_mass_std: f64 = 2.0, "kg";
            /// Prior standard deviation of each coordinate of the payload's centre of
            /// mass in the link frame (prior mean the link's origin): its first
            /// moments m c have σ = prior_payload_mass_std × this.
            prior_payload_com_std: f64 = 0.1, "m";
            /// Links whose ten inertial parameters are estimated as they are, by URDF
            /// name; `["*"]`: every body. Empty by default.
            links: Vec<String> = Vec::new(), "-";
            /// Prior standard deviation of those parameters, relative to the link's
            /// nominal scale (its mass, mass × 1 cm or its first moment, its largest
            /// moment of inertia).
            prior_relative_std: f64 = 0.5, "-";
            /// Links whose ten parameters are estimated as a multiple s of their
            /// nominal ones: one parameter per link (a density or CAD error scales
            /// mass, first moments and inertia together); `["*"]`: every body.
            scaled_links: Vec<String> = Vec::new(), "-";
            /// Prior standard deviation of each scale s around 1.
            prior_scale_std: f64 = 0.3, "-";
            /// Estimate each joint's viscous damping too (applied to the model, which
            /// then integrates it with stable sub-steps and compensates it).
            damping: bool = false, "-";
            /// Prior standard deviation of each joint's damping change.
            prior_damping_std: f64 = 1.0, "N·m·s/rad";
            /// σ of the measured q̇ the momentum balance assumes: each joint's row
            /// of [M q̇] errs by M's row times this (at both ends), so that a light
            /// wrist's row weighs as much as a heavy shoulder's. 0: the config's
            /// `noise_std_v`. Floored at 1e-4 rad/s; the config's torque noise adds to it.
            velocity_noise_std: f64 = 0.0, "rad/s";
            /// Forgetting factor λ per measurement interval, in (0, 1] (1: none; the
            /// covariance is kept within the prior's so that λ < 1 cannot wind up).
            forgetting: f64 = 1.0, "-";
            /// Longest interval between two measurements used (a longer one is skipped).
            max_interval: f64 = 0.2, "s";
            /// Shortest span of one momentum balance: the measurements inside it enter
            /// only the integral of W, so the noise of q̇, which enters a balance at its
            /// two ends only, weighs less against a balance that grows with its span
            /// (errors in variables: the estimate's bias toward the nominal model falls).
            /// 0: a balance per interval between two measurements.
            momentum_window: f64 = 0.0, "s";
        }
    };
}

adaptation_options_fields!(declare_params! {
    /// What online adaptation estimates, and how ([`Adaptation`]).
    pub struct AdaptationOptions;
    what = "adaptation options";
});

/// Counts of an [`Adaptation`].
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct AdaptationStats {
    /// Intervals used (filter updates).
    pub updates: u64,
    /// Updates with a body of mass ≤ 0 (not applied).
    pub rejected: u64,
    /// Updates applied projected: a body that was not a physical rigid body
    /// ([`crate::dynamics::regressor::project_physical`]) or a negative damping (applied as 0).
    pub projected: u64,
    /// Intervals longer than `max_interval` (skipped).
    pub skipped: u64,
    /// Updates whose noise was inflated: the innovation was beyond the assumed noise.
    pub inflated: u64,
    /// Σ of the normalised innovation squared νᵀS⁻¹ν of every update, with S
    /// the assumed noise (before any inflation): χ²(`innovation_dims`) when
    /// the noise model holds.
    pub innovation_nis: f64,
    /// Σ of the updates' innovation sizes (nv each).
    pub innovation_dims: u64,
}

/// A momentum balance over several intervals ([`AdaptationOptions::momentum_window`]).
#[derive(Clone, Debug)]
struct Window {
    start: Point,
    open: bool,
    work: Vec<f64>,
    work_nominal: Vec<f64>,
    travel: Vec<f64>,
    coulomb: Vec<f64>,
    position_noise: Vec<f64>,
    torque_noise: Vec<f64>,
    quadrature_noise: Vec<f64>,
    weights_square: f64,
    span: f64,
}

impl Window {
    fn new(nv: usize, pb: usize) -> Self {
        Window {
            start: Point::new(nv, pb),
            open: false,
            work: vec![0.0; nv * pb],
            work_nominal: vec![0.0; nv],
            travel: vec![0.0; nv],
            coulomb: vec![0.0; nv],
            position_noise: vec![0.0; nv],
            torque_noise: vec![0.0; nv],
            quadrature_noise: vec![0.0; nv],
            weights_square: 0.0,
            span: 0.0,
        }
    }

    /// A new balance from `start`, with empty sums.
    fn open_at(&mut self, start: &Point) {
        self.start.copy_from(start);
        self.open = true;
        for buf in [
            &mut self.work,
            &mut self.work_nominal,
            &mut self.travel,
            &mut self.coulomb,
            &mut self.position_noise,
            &mut self.torque_noise,
            &mut self.quadrature_noise,
        ] {
            buf.fill(0.0);
        }
        self.weights_square = 0.0;
        self.span = 0.0;
    }
}

/// The regressor rows of one measurement: M q̇ and W, the estimated columns
/// and the nominal model's values, plus ∫τ dt up to it.
#[derive(Clone, Debug)]
struct Point {
    tick: usize,
    q: Vec<f64>,
    v: Vec<f64>,
    /// nv × pb: columns of M q̇.
    momentum: Vec<f64>,
    /// nv × pb: columns of W.
    work: Vec<f64>,
    momentum_nominal: Vec<f64>,
    work_nominal: Vec<f64>,
    /// The nominal Coulomb friction torque at q̇.
    coulomb: Vec<f64>,
    /// Σ_k M_jk² of the mass matrix at q, per row j.
    mass_rows: Vec<f64>,
    /// Σ_k (∂g_j/∂q_k)² of the gravity torque at q, per row j.
    gravity_rows: Vec<f64>,
    /// ∂(M q̇)/∂q̇_k per θ column of the bodies: nv (k) × nv (rows) × 10·bodies.
    slopes: Vec<f64>,
    /// ∂g/∂q_k per θ column of the bodies (the gravity torque's regressor), same layout.
    gravity_slopes: Vec<f64>,
    applied_sum: Vec<f64>,
}

impl Point {
    /// Copy `other` into self, allocating nothing (the sizes are the same).
    fn copy_from(&mut self, other: &Point) {
        self.tick = other.tick;
        for (to, from) in [
            (&mut self.q, &other.q),
            (&mut self.v, &other.v),
            (&mut self.momentum, &other.momentum),
            (&mut self.work, &other.work),
            (&mut self.momentum_nominal, &other.momentum_nominal),
            (&mut self.work_nominal, &other.work_nominal),
            (&mut self.coulomb, &other.coulomb),
            (&mut self.mass_rows, &other.mass_rows),
            (&mut self.gravity_rows, &other.gravity_rows),
            (&mut self.slopes, &other.slopes),
            (&mut self.gravity_slopes, &other.gravity_slopes),
            (&mut self.applied_sum, &other.applied_sum),
        ] {
            to.copy_from_slice(from);
        }
    }

    fn new(nv: usize, pb: usize) -> Self {
        Point {
            tick: 0,
            q: vec![0.0; nv],
            v: vec![0.0; nv],
            momentum: vec![0.0; nv * pb],
            work: vec![0.0; nv * pb],
            momentum_nominal: vec![0.0; nv],
            work_nominal: vec![0.0; nv],
            coulomb: vec![0.0; nv],
            mass_rows: vec![0.0; nv],
            gravity_rows: vec![0.0; nv],
            slopes: vec![0.0; nv * nv * pb],
            gravity_slopes: vec![0.0; nv * nv * pb],
            applied_sum: vec![0.0; nv],
        }
    }
}

/// Online estimation of a model's inertial parameters (and damping) from the
/// measurements and the inputs a [`Compensator`](crate::sim::Compensator)
/// sent (see the [module doc](self)). Sized once: an update allocates nothing.
///
/// The estimated vector φ has blocks: ten parameters per link of
/// `options.links` (a change of θ), a scale s − 1 per link of
/// `options.scaled_links` (θ = s θ_nominal), then the payload (mass and first moments m c:
/// its θ is nonlinear in them, linearised at the current estimate, an
/// extended Kalman step), then one damping per joint.
#[derive(Clone, Debug)]
pub struct Adaptation {
    options: AdaptationOptions,
    /// Bodies whose θ changes (the rigid links, then the payload's link when it is not one of them).
    bodies: Vec<usize>,
    /// Per rigid link: its slot in `bodies`.
    rigid: Vec<usize>,
    /// Per scaled link: its slot in `bodies` and its offset in φ.
    scaled: Vec<(usize, usize)>,
    /// The payload's slot in `bodies` and its offset in φ.
    payload: Option<(usize, usize)>,
    /// The dampings' offset in φ.
    damping_at: Option<usize>,
    pub(super) names: Vec<String>,
    nv: usize,
    pub(super) p: usize,
    theta_nominal: Vec<f64>,
    /// Whether each body of `bodies` is physical in the nominal model.
    nominal_physical: Vec<bool>,
    /// The damping and Coulomb friction the nominal model applies (zeros when it
    /// applies none, whatever its description declares).
    damping_nominal: Vec<f64>,
    coulomb_nominal: Vec<f64>,
    /// The model's own damping, friction and flag, restored by a reset.
    damping_model: Vec<f64>,
    friction_model: Vec<f64>,
    applied_friction_before: bool,
    pub(super) estimate: Vec<f64>,
    pub(super) prior: Vec<f64>,
    pub(super) cov: Vec<f64>,
    prior_trace: f64,
    /// The latest three measurements' rows.
    newest: Point,
    previous: Point,
    older: Point,
    /// How many of them are set (0 ..= 3).
    points: usize,
    /// The open balance's first measurement (`momentum_window`), and the sums over
    /// its intervals before the latest: ∫W (nv × pb), ∫W of the nominal model,
    /// ∫q̇, ∫ Coulomb, and the noise variances of the position, torque and quadrature
    /// terms, per row; the squared quadrature weights; its span so far, s.
    window: Window,
    /// ∫τ dt of the inputs the plant received, from t = 0.
    applied_sum: Vec<f64>,
    /// ∫τ dt up to the measurement being observed.
    sum_at: Vec<f64>,
    /// (M⁻¹)_jj at q = 0 of the nominal model, for the sub-steps damping needs.
    inverse_inertia: Vec<f64>,
    substeps: usize,
    dt: f64,
    /// The interval's rows over the bodies' columns (nv × 10·bodies).
    rows: Vec<f64>,
    /// Δθ of the bodies at the estimate (10·bodies), and ∂Δθ/∂(payload) (10 × 4).
    dtheta: Vec<f64>,
    jacobian: [f64; PARAMETERS_PER_BODY * PAYLOAD],
    /// The last [`delta_theta`](Self::delta_theta) with `shrink` held the payload's first moments within its reach.
    payload_clamped: bool,
    /// The linearised observation matrix H (nv × p).
    h: Vec<f64>,
    y: Vec<f64>,
    /// The observation's noise variance per row.
    r: Vec<f64>,
    y0: Vec<f64>,
    /// ∫q̇ dt over the interval, per joint, and the sum of the quadrature's squared weights.
    travel: Vec<f64>,
    weights_square: f64,
    estimate_before: Vec<f64>,
    velocity_variance: f64,
    position_variance: f64,
    torque_variance: f64,
    e: Vec<f64>,
    ph: Vec<f64>,
    hph: Vec<f64>,
    s: Vec<f64>,
    q_shift: Vec<f64>,
    g_plus: Vec<f64>,
    unit: Vec<f64>,
    /// Y(q, 0, 0)'s body columns (nv × 10·bodies).
    gravity_columns: Vec<f64>,
    zeros: Vec<f64>,
    pub(super) stats: AdaptationStats,
}

/// Payload parameters: mass, first moments.
const PAYLOAD: usize = 4;

impl Adaptation {
    /// An estimator for `model` (the nominal robot; its parameters are the
    /// prior mean) in a loop of `config`'s step, whose measurements of q and q̇
    /// have its noise σ (`noise_std_q`, `noise_std_v`) and whose inputs its
    /// torque noise. An unknown link, nothing to estimate or an option out of
    /// range is a [`NopError::Config`] naming the field.
    pub fn new(model: &Model, options: &AdaptationOptions, config: &crate::sim::SimConfig) -> Result<Self> {
        let (dt, noise_std_q, noise_std_v, torque_noise_std) = (config.dt, config.noise_std_q, config.noise_std_v, config.torque_noise_std);
        options.validate()?;
        if let Some(m) = model.mimic_joints.first() {
            return Err(NopError::config(
                "links",
                format!("{:?}", options.links),
                format!(
                    "a robot without mimic joints: online adaptation estimates per-coordinate bodies, and joint '{}' of '{}' mimics '{}' (lock the mimic joints to adapt it)",
                    m.name, model.name, m.joint
                ),
            ));
        }
        let nv = model.nv();
        if nv == 0 {
            return Err(NopError::config("links", format!("{:?}", options.links), "a robot with at least one joint"));
        }
        let find = |field: &str, link: &str| {
            model.link_names.iter().position(|l| l == link).ok_or_else(|| {
                NopError::config(field, link, format!("a link of '{}' with a joint: one of {:?}", model.name, model.link_names))
            })
        };
        let mut bodies: Vec<usize> = if options.links.iter().any(|l| l == "*") {
            (0..nv).collect()
        } else {
            let mut b = Vec::with_capacity(options.links.len());
            for link in &options.links {
                let i = find("links", link)?;
                if !b.contains(&i) {
                    b.push(i);
                }
            }
            b.sort_unstable();
            b
        };
        let rigid: Vec<usize> = (0..bodies.len()).collect();
        let scaled_bodies: Vec<usize> = if options.scaled_links.iter().any(|l| l == "*") {
            (0..nv).collect()
        } else {
            let mut b = Vec::with_capacity(options.scaled_links.len());
            for link in &options.scaled_links {
                let i = find("scaled_links", link)?;
                if !b.contains(&i) {
                    b.push(i);
                }
            }
            b.sort_unstable();
            b
        };
        let payload_body = match (options.payload, options.payload_link.as_str()) {
            (false, _) => None,
            (true, "") => Some(nv - 1),
            (true, link) => Some(find("payload_link", link)?),
        };
        if payload_body.is_none() && bodies.is_empty() && scaled_bodies.is_empty() && !options.damping {
            return Err(NopError::config("payload", false, "something to estimate: a payload, links, scaled links or damping"));
        }
        let mut names = Vec::new();
        let mut prior = Vec::new();
        const SUFFIX: [&str; PARAMETERS_PER_BODY] = ["m", "mcx", "mcy", "mcz", "Ixx", "Ixy", "Iyy", "Ixz", "Iyz", "Izz"];
        let theta_nominal = inertial_parameters(model);
        let r = options.prior_relative_std;
        for &b in &bodies {
            let t = &theta_nominal[PARAMETERS_PER_BODY * b..PARAMETERS_PER_BODY * (b + 1)];
            let first = (t[1] * t[1] + t[2] * t[2] + t[3] * t[3]).sqrt().max(0.01 * t[0]);
            let moment = t[4].abs().max(t[6].abs()).max(t[9].abs());
            for (k, suffix) in SUFFIX.iter().enumerate() {
                names.push(format!("{}.{suffix}", model.link_names[b]));
                let std = r * match k {
                    0 => t[0],
                    1..=3 => first,
                    _ => moment,
                };
                prior.push(std * std);
            }
        }
        let slot_of = |bodies: &mut Vec<usize>, b: usize| {
            bodies.iter().position(|&x| x == b).unwrap_or_else(|| {
                bodies.push(b);
                bodies.len() - 1
            })
        };
        let mut scaled = Vec::with_capacity(scaled_bodies.len());
        for &b in &scaled_bodies {
            scaled.push((slot_of(&mut bodies, b), prior.len()));
            names.push(format!("{}.scale", model.link_names[b]));
            prior.push(options.prior_scale_std * options.prior_scale_std);
        }
        let payload = payload_body.map(|b| {
            let slot = slot_of(&mut bodies, b);
            let at = prior.len();
            let h = options.prior_payload_mass_std * options.prior_payload_com_std;
            for (suffix, std) in [("m", options.prior_payload_mass_std), ("mcx", h), ("mcy", h), ("mcz", h)] {
                names.push(format!("{}.payload.{suffix}", model.link_names[b]));
                prior.push(std * std);
            }
            (slot, at)
        });
        let damping_at = options.damping.then(|| {
            let at = prior.len();
            for j in 0..nv {
                names.push(format!("{}.damping", model.joint_names[j]));
                prior.push(options.prior_damping_std * options.prior_damping_std);
            }
            at
        });
        let p = prior.len();
        let pb = PARAMETERS_PER_BODY * bodies.len();
        let mut data = Data::new(model);
        let m = crate::crba(model, &mut data, &vec![0.0; nv])?;
        let inverse_inertia = match nalgebra::DMatrix::from_row_slice(nv, nv, m).try_inverse() {
            Some(inv) => (0..nv).map(|j| inv[(j, j)]).collect(),
            None => return Err(NopError::config("model", &model.name, "a positive definite mass matrix at q = 0")),
        };
        let mut adaptation = Adaptation {
            options: options.clone(),
            rigid,
            scaled,
            payload,
            damping_at,
            names,
            nv,
            p,
            nominal_physical: bodies
                .iter()
                .map(|&b| is_physical(&theta_nominal[PARAMETERS_PER_BODY * b..PARAMETERS_PER_BODY * (b + 1)]).0)
                .collect(),
            theta_nominal,
            damping_nominal: if model.apply_joint_friction { model.damping.clone() } else { vec![0.0; nv] },
            coulomb_nominal: if model.apply_joint_friction { model.friction.clone() } else { vec![0.0; nv] },
            damping_model: model.damping.clone(),
            friction_model: model.friction.clone(),
            applied_friction_before: model.apply_joint_friction,
            estimate: vec![0.0; p],
            cov: vec![0.0; p * p],
            prior_trace: prior.iter().sum(),
            prior,
            newest: Point::new(nv, pb),
            previous: Point::new(nv, pb),
            older: Point::new(nv, pb),
            window: Window::new(nv, pb),
            points: 0,
            applied_sum: vec![0.0; nv],
            sum_at: vec![0.0; nv],
            inverse_inertia,
            substeps: 1,
            dt,
            rows: vec![0.0; nv * pb],
            dtheta: vec![0.0; pb],
            jacobian: [0.0; PARAMETERS_PER_BODY * PAYLOAD],
            payload_clamped: false,
            h: vec![0.0; nv * p],
            y: vec![0.0; nv],
            r: vec![0.0; nv],
            y0: vec![0.0; nv],
            travel: vec![0.0; nv],
            weights_square: 0.0,
            estimate_before: vec![0.0; p],
            velocity_variance: {
                let sigma = if options.velocity_noise_std > 0.0 { options.velocity_noise_std } else { noise_std_v };
                sigma.max(1e-4).powi(2)
            },
            position_variance: noise_std_q * noise_std_q,
            torque_variance: torque_noise_std * torque_noise_std,
            e: vec![0.0; nv],
            ph: vec![0.0; p * nv],
            hph: vec![0.0; nv * nv],
            s: vec![0.0; nv * nv],
            q_shift: vec![0.0; nv],
            g_plus: vec![0.0; nv],
            unit: vec![0.0; nv],
            gravity_columns: vec![0.0; nv * pb],
            zeros: vec![0.0; nv],
            stats: AdaptationStats::default(),
            bodies,
        };
        adaptation.reset_prior();
        adaptation.substeps = adaptation.substeps_for(model);
        Ok(adaptation)
    }

    /// The estimated parameters' names, in φ's order: `link.m`, `link.mcx`, …,
    /// `link.Izz` per link of `links` (Pinocchio's order,
    /// [`crate::dynamics::regressor`]), `link.scale` per scaled link,
    /// `link.payload.m`, `.mcx`, `.mcy`, `.mcz`
    /// (the payload's mass and first moments m c, kg·m),
    /// then `joint.damping`.
    pub fn parameter_names(&self) -> &[String] {
        &self.names
    }

    /// The current estimate φ: changes of the links' θ from the nominal, the
    /// payload itself, changes of the dampings (see
    /// [`parameter_names`](Self::parameter_names)).
    pub fn estimate(&self) -> &[f64] {
        &self.estimate
    }

    /// The nominal values of φ's parameters: the links' θ, zeros for the
    /// payload, the dampings. `nominal + estimate` is the model's belief.
    pub fn nominal(&self) -> Vec<f64> {
        let mut out = vec![0.0; self.p];
        for (n, &slot) in self.rigid.iter().enumerate() {
            let b = self.bodies[slot];
            out[PARAMETERS_PER_BODY * n..PARAMETERS_PER_BODY * (n + 1)]
                .copy_from_slice(&self.theta_nominal[PARAMETERS_PER_BODY * b..PARAMETERS_PER_BODY * (b + 1)]);
        }
        for &(_, at) in &self.scaled {
            out[at] = 1.0;
        }
        if let Some(at) = self.damping_at {
            out[at..at + self.nv].copy_from_slice(&self.damping_nominal);
        }
        out
    }

    /// Posterior standard deviation of each estimated parameter (same order).
    pub fn standard_errors(&self) -> Vec<f64> {
        (0..self.p).map(|i| self.cov[i * self.p + i].max(0.0).sqrt()).collect()
    }

    /// Counts.
    pub fn stats(&self) -> &AdaptationStats {
        &self.stats
    }

    /// The options.
    pub fn options(&self) -> &AdaptationOptions {
        &self.options
    }

    /// RK4 sub-steps the model's damping needs at the current estimate.
    pub fn substeps(&self) -> usize {
        self.substeps
    }

    /// The plant received `u` for `dt` seconds (called once per tick, in order).
    #[inline]
    pub(crate) fn accumulate(&mut self, u: &[f64]) {
        for (s, v) in self.applied_sum.iter_mut().zip(u) {
            *s += self.dt * v;
        }
    }

    /// The plant received `u` for `count` ticks (a long held gap, in one update).
    #[inline]
    pub(crate) fn accumulate_times(&mut self, u: &[f64], count: usize) {
        for (s, v) in self.applied_sum.iter_mut().zip(u) {
            *s += self.dt * v * count as f64;
        }
    }

    /// ∫τ dt of the inputs received so far, copied into the sum of the
    /// measurement to observe (which the caller may correct).
    pub(crate) fn sum_now(&mut self) -> &mut [f64] {
        self.sum_at.copy_from_slice(&self.applied_sum);
        &mut self.sum_at
    }

    /// A measurement `x` (2nv) taken at tick `k`, with [`sum_now`](Self::sum_now)
    /// set to ∫τ dt up to it: one filter update over the interval from the
    /// previous measurement, and the estimate written into `model`. Returns
    /// whether the model changed.
    pub(crate) fn observe(&mut self, model: &mut Model, data: &mut Data, k: usize, x: &[f64]) -> Result<bool> {
        let nv = self.nv;
        // The new point goes into the oldest buffer, then the three rotate.
        self.point(model, data, k, x)?;
        std::mem::swap(&mut self.older, &mut self.previous);
        std::mem::swap(&mut self.previous, &mut self.newest);
        self.points = (self.points + 1).min(3);
        if self.points < 2 {
            return Ok(false);
        }
        let (b, a, o) = (&self.newest, &self.previous, &self.older);
        let h = (b.tick - a.tick) as f64 * self.dt;
        if h > self.options.max_interval {
            self.stats.skipped += 1;
            // The interval breaks the quadrature's chain too, and the open balance.
            self.points = 1;
            self.window.open = false;
            return Ok(false);
        }
        // With a momentum window, the balance runs from the window's first
        // measurement; its earlier intervals are in the window's sums (zero without).
        let windowed = self.options.momentum_window > 0.0;
        if windowed && !self.window.open {
            self.window.open_at(a);
        }
        let pending = windowed && self.window.span + h < self.options.momentum_window;
        // ∫W dt over [t_a, t_b]: the quadratic through W at t_o, t_a, t_b when
        // the point before is near (error O(h⁴) instead of the trapezoid's O(h³):
        // fast motion is where the balance is informative and the trapezoid errs).
        let back = if self.points == 3 { (a.tick - o.tick) as f64 * self.dt } else { f64::INFINITY };
        let (w_o, w_a, w_b) = if back <= self.options.max_interval {
            let s = back;
            (-h * h * h / (6.0 * s * (s + h)), h * h / (6.0 * s) + 0.5 * h, (h * h / 3.0 + 0.5 * s * h) / (h + s))
        } else {
            (0.0, 0.5 * h, 0.5 * h)
        };
        let pb = PARAMETERS_PER_BODY * self.bodies.len();
        let friction_on = model.apply_joint_friction || self.options.damping;
        let win = &mut self.window;
        let start = if windowed { &win.start } else { a };
        for i in 0..nv {
            for c in 0..pb {
                let at = i * pb + c;
                let work = w_b * b.work[at] + w_a * a.work[at] + w_o * o.work[at];
                if pending {
                    win.work[at] += work;
                } else {
                    self.rows[at] = b.momentum[at] - start.momentum[at] - (win.work[at] + work);
                }
            }
            // ∫q̇ dt by the same quadrature of the measured q̇ (q_b − q_a would be exact
            // but for the noise of q, as large as a slow arm's travel between samples).
            let travel = w_b * b.v[i] + w_a * a.v[i] + w_o * o.v[i];
            let coulomb = w_b * b.coulomb[i] + w_a * a.coulomb[i] + w_o * o.coulomb[i];
            let work = w_b * b.work_nominal[i] + w_a * a.work_nominal[i] + w_o * o.work_nominal[i];
            if pending {
                win.travel[i] += travel;
                win.coulomb[i] += coulomb;
                win.work_nominal[i] += work;
                continue;
            }
            self.travel[i] = win.travel[i] + travel;
            let friction = if friction_on { self.damping_nominal[i] * self.travel[i] + (win.coulomb[i] + coulomb) } else { 0.0 };
            let nominal = b.momentum_nominal[i] - start.momentum_nominal[i] - (win.work_nominal[i] + work) + friction;
            self.y[i] = (b.applied_sum[i] - start.applied_sum[i]) - nominal;
        }
        let weights_square = w_b * w_b + w_a * w_a + w_o * w_o;
        if pending {
            // Not a balance yet: this interval's noise joins the window's, at the current estimate.
            win.weights_square += weights_square;
            win.span += h;
            self.delta_theta(false);
            for i in 0..nv {
                let (position, torque, quadrature) = self.interval_noise(h, i);
                let win = &mut self.window;
                win.position_noise[i] += position;
                win.torque_noise[i] += torque;
                win.quadrature_noise[i] += quadrature;
            }
            return Ok(false);
        }
        // An iterated extended Kalman step: the payload's inertia is quadratic in
        // its first moments, so the step is linearised again at its own result
        // (from no payload, the first interval would see none of its inertia).
        self.y0.copy_from_slice(&self.y);
        self.weights_square = self.window.weights_square + weights_square;
        self.estimate_before.copy_from_slice(&self.estimate);
        let iterations = if self.payload.is_some() { 3 } else { 1 };
        for iteration in 0..iterations {
            self.linearise();
            self.noise(h);
            // Innovation y − ŷ(φ_i) − H (φ⁻ − φ_i): ŷ = rows · Δθ(φ_i) + ∫q̇ ⊙ Δb.
            for i in 0..nv {
                let mut predicted = 0.0;
                for c in 0..pb {
                    predicted += self.rows[i * pb + c] * self.dtheta[c];
                }
                if let Some(at) = self.damping_at {
                    predicted += self.travel[i] * self.estimate[at + i];
                }
                for c in 0..self.p {
                    predicted += self.h[i * self.p + c] * (self.estimate_before[c] - self.estimate[c]);
                }
                self.y[i] = self.y0[i] - predicted;
            }
            self.kalman_update(iteration + 1 == iterations)?;
        }
        if windowed {
            // The next balance starts where this one ends.
            self.window.open_at(&self.newest);
        }
        self.stats.updates += 1;
        self.apply(model)
    }

    /// The balance's noise variance per row over an interval of `h` s: q̇'s
    /// through M at both ends, q's through the gravity torque's slope in the
    /// quadrature (h/2 at each end) and through the damping (b (q_b − q_a)),
    /// the torque noise, and the quadrature's error,
    /// taken as h |W_b − W_a| / 4 at the current estimate (measured on
    /// noise-free falls of the xArm6 with 3 kg: the trapezoid's error stays
    /// within h |ΔW| / 6 but for one interval in six).
    fn noise(&mut self, h: f64) {
        let windowed = self.options.momentum_window > 0.0;
        for i in 0..self.nv {
            let (position, torque, quadrature) = self.interval_noise(h, i);
            let (damping, variance) = self.damping_of(i);
            let damping_square = damping * damping + variance;
            // q̇'s noise enters at the balance's two ends: the window's first measurement, or the interval's.
            let (b, w) = (&self.newest, &self.window);
            let start = if windowed { &w.start } else { &self.previous };
            let uncertain_mass = self.uncertain_rows(&b.slopes, i, false) + self.uncertain_rows(&start.slopes, i, false);
            self.r[i] = self.velocity_variance
                * (b.mass_rows[i] + start.mass_rows[i] + uncertain_mass + damping_square * self.weights_square)
                + (w.position_noise[i] + position)
                + (w.torque_noise[i] + torque)
                + (w.quadrature_noise[i] + quadrature);
        }
    }

    /// The joint's damping at the estimate and its posterior variance.
    fn damping_of(&self, i: usize) -> (f64, f64) {
        match self.damping_at {
            Some(at) => (self.damping_nominal[i] + self.estimate[at + i], self.cov[(at + i) * self.p + at + i]),
            None => (self.damping_nominal[i], 0.0),
        }
    }

    /// Row i's noise variances from the latest interval [t_a, t_b] of `h` s
    /// (see [`noise`](Self::noise)): q's through the gravity torque's slope,
    /// the torque noise, and the quadrature's error squared.
    fn interval_noise(&self, h: f64, i: usize) -> (f64, f64, f64) {
        let pb = PARAMETERS_PER_BODY * self.bodies.len();
        let (b, a) = (&self.newest, &self.previous);
        let mut dw = b.work_nominal[i] - a.work_nominal[i];
        for c in 0..pb {
            dw += (b.work[i * pb + c] - a.work[i * pb + c]) * self.dtheta[c];
        }
        // The damping's error through q̇'s noise in ∫q̇: E[(b δ)²] over the
        // posterior of b, (b̂² + σ_b²) δ² (errors in variables: without σ_b an
        // arm at rest would fit b to the noise); here its quadrature error.
        let (damping, _) = self.damping_of(i);
        let quadrature = 0.25 * h * (dw.abs() + damping.abs() * (b.v[i] - a.v[i]).abs());
        let uncertain_gravity = self.uncertain_rows(&b.gravity_slopes, i, true) + self.uncertain_rows(&a.gravity_slopes, i, true);
        (
            self.position_variance * 0.25 * h * h * (b.gravity_rows[i] + a.gravity_rows[i] + uncertain_gravity),
            self.torque_variance * h * self.dt,
            quadrature * quadrature,
        )
    }

    /// Σ_k E[(Σ_j d_ijk φ_j)²] over the posterior of φ (its variances, and with
    /// `mean` its estimate too) for `slopes` d (∂(M q̇)/∂q̇_k or ∂g/∂q_k per θ
    /// column, row i): how the parameters' uncertainty makes row i of M (or of the
    /// gravity torque's slope) uncertain, through which the measurement noise
    /// enters the balance (errors in variables: an arm near rest, with a wide
    /// prior, would otherwise fit its parameters to the noise of the light joints).
    fn uncertain_rows(&self, slopes: &[f64], i: usize, mean: bool) -> f64 {
        let (nv, p, pb) = (self.nv, self.p, PARAMETERS_PER_BODY * self.bodies.len());
        let mut total = 0.0;
        for k in 0..nv {
            let row = &slopes[(k * nv + i) * pb..(k * nv + i + 1) * pb];
            if mean {
                let d: f64 = row.iter().zip(&self.dtheta).map(|(a, b)| a * b).sum();
                total += d * d;
            }
            for (n, &slot) in self.rigid.iter().enumerate() {
                for c in 0..PARAMETERS_PER_BODY {
                    let j = PARAMETERS_PER_BODY * n + c;
                    total += self.cov[j * p + j] * row[PARAMETERS_PER_BODY * slot + c].powi(2);
                }
            }
            for &(slot, at) in &self.scaled {
                let b = self.bodies[slot];
                let d: f64 = (0..PARAMETERS_PER_BODY)
                    .map(|c| row[PARAMETERS_PER_BODY * slot + c] * self.theta_nominal[PARAMETERS_PER_BODY * b + c])
                    .sum();
                total += self.cov[at * p + at] * d * d;
            }
            if let Some((slot, at)) = self.payload {
                for c4 in 0..PAYLOAD {
                    let d: f64 =
                        (0..PARAMETERS_PER_BODY).map(|c| row[PARAMETERS_PER_BODY * slot + c] * self.jacobian[c * PAYLOAD + c4]).sum();
                    total += self.cov[(at + c4) * p + at + c4] * d * d;
                }
            }
        }
        total
    }

    /// Δθ(φ̂) of the bodies, the payload's Jacobian, and H = ∂ŷ/∂φ at φ̂.
    fn linearise(&mut self) {
        let (nv, p, pb) = (self.nv, self.p, PARAMETERS_PER_BODY * self.bodies.len());
        self.delta_theta(false);
        self.h.fill(0.0);
        for i in 0..nv {
            for (n, &slot) in self.rigid.iter().enumerate() {
                for k in 0..PARAMETERS_PER_BODY {
                    self.h[i * p + PARAMETERS_PER_BODY * n + k] = self.rows[i * pb + PARAMETERS_PER_BODY * slot + k];
                }
            }
            for &(slot, at) in &self.scaled {
                let b = self.bodies[slot];
                let mut v = 0.0;
                for k in 0..PARAMETERS_PER_BODY {
                    v += self.rows[i * pb + PARAMETERS_PER_BODY * slot + k] * self.theta_nominal[PARAMETERS_PER_BODY * b + k];
                }
                self.h[i * p + at] = v;
            }
            if let Some((slot, at)) = self.payload {
                for c in 0..PAYLOAD {
                    let mut v = 0.0;
                    for k in 0..PARAMETERS_PER_BODY {
                        v += self.rows[i * pb + PARAMETERS_PER_BODY * slot + k] * self.jacobian[k * PAYLOAD + c];
                    }
                    self.h[i * p + at + c] = v;
                }
            }
            if let Some(at) = self.damping_at {
                self.h[i * p + at + i] = self.travel[i];
            }
        }
    }

    /// Δθ of every body at the estimate, into `dtheta`, and the payload's
    /// ∂Δθ/∂(m, c). `shrink`: each estimated parameter x̂ with posterior σ
    /// scaled by max(0, 1 − σ²/x̂²) first (positive-part James–Stein), so
    /// that what the model receives is the part of the estimate that stands
    /// out of its own noise.
    fn delta_theta(&mut self, shrink: bool) {
        let p = self.p;
        let cov = &self.cov;
        let value = |i: usize, x: f64| {
            if !shrink || x == 0.0 {
                return x;
            }
            x * (1.0 - cov[i * p + i] / (x * x)).max(0.0)
        };
        self.dtheta.fill(0.0);
        for (n, &slot) in self.rigid.iter().enumerate() {
            for k in 0..PARAMETERS_PER_BODY {
                let i = PARAMETERS_PER_BODY * n + k;
                self.dtheta[PARAMETERS_PER_BODY * slot + k] += value(i, self.estimate[i]);
            }
        }
        for &(slot, at) in &self.scaled {
            let (b, scale) = (self.bodies[slot], value(at, self.estimate[at]));
            for k in 0..PARAMETERS_PER_BODY {
                self.dtheta[PARAMETERS_PER_BODY * slot + k] += scale * self.theta_nominal[PARAMETERS_PER_BODY * b + k];
            }
        }
        if let Some((slot, at)) = self.payload {
            let mut e: [f64; PAYLOAD] = std::array::from_fn(|c| value(at + c, self.estimate[at + c]));
            if shrink {
                // A payload's centre of mass lies within twice the prior's σ of the link:
                // the first moments applied are at most that far from the mass applied (a
                // near-zero mass with first moments is the noise of q̇, not a payload).
                let reach = e[0].max(0.0) * 2.0 * self.options.prior_payload_com_std;
                let norm = (e[1] * e[1] + e[2] * e[2] + e[3] * e[3]).sqrt();
                if norm > reach {
                    let scale = if norm > 0.0 { reach / norm } else { 0.0 };
                    e[1..].iter_mut().for_each(|h| *h *= scale);
                    self.payload_clamped = true;
                }
            }
            let (theta, jacobian) = point_mass(e[0], [e[1], e[2], e[3]], 0.1 * self.options.prior_payload_mass_std);
            for k in 0..PARAMETERS_PER_BODY {
                self.dtheta[PARAMETERS_PER_BODY * slot + k] += theta[k];
            }
            self.jacobian = jacobian;
        }
    }

    /// The rows of one measurement into `older` (the buffer about to be reused).
    fn point(&mut self, model: &Model, data: &mut Data, k: usize, x: &[f64]) -> Result<()> {
        let nv = self.nv;
        let (q, v) = x.split_at(nv);
        let pt = &mut self.older;
        pt.tick = k;
        pt.q.copy_from_slice(q);
        pt.v.copy_from_slice(v);
        pt.applied_sum.copy_from_slice(&self.sum_at);
        for buf in [&mut pt.momentum, &mut pt.work, &mut pt.momentum_nominal, &mut pt.work_nominal] {
            buf.fill(0.0);
        }
        let (bodies, theta, zeros) = (&self.bodies, &self.theta_nominal, &self.zeros);
        // M q̇ = Y(q, 0, q̇) − Y(q, 0, 0).
        let y = joint_torque_regressor(model, data, q, zeros, v)?;
        fold(y, bodies, theta, nv, 1.0, &mut pt.momentum, &mut pt.momentum_nominal);
        let y = joint_torque_regressor(model, data, q, zeros, zeros)?;
        fold(y, bodies, theta, nv, -1.0, &mut pt.momentum, &mut pt.momentum_nominal);
        // The columns of M itself, ∂(M q̇)/∂q̇_k = Y(q, 0, e_k) − Y(q, 0, 0), for the
        // noise the measured q̇ puts into the momentum columns (errors in variables).
        let pb = PARAMETERS_PER_BODY * bodies.len();
        let y = joint_torque_regressor(model, data, q, zeros, zeros)?;
        gather(y, bodies, nv, &mut self.gravity_columns);
        for k in 0..nv {
            self.unit.fill(0.0);
            self.unit[k] = 1.0;
            let y = joint_torque_regressor(model, data, q, zeros, &self.unit)?;
            let slope = &mut pt.slopes[k * nv * pb..(k + 1) * nv * pb];
            gather(y, bodies, nv, slope);
            for (s, g) in slope.iter_mut().zip(&self.gravity_columns) {
                *s -= g;
            }
        }
        // ∂Y(q, 0, 0)/∂q_k by central differences (1e-6 rad): how q's noise enters the
        // gravity columns of the quadrature.
        for k in 0..nv {
            let slope = &mut pt.gravity_slopes[k * nv * pb..(k + 1) * nv * pb];
            self.q_shift.copy_from_slice(q);
            self.q_shift[k] += 1e-6;
            gather(joint_torque_regressor(model, data, &self.q_shift, zeros, zeros)?, bodies, nv, slope);
            self.q_shift[k] -= 2e-6;
            gather(joint_torque_regressor(model, data, &self.q_shift, zeros, zeros)?, bodies, nv, &mut self.gravity_columns);
            for (s, g) in slope.iter_mut().zip(&self.gravity_columns) {
                *s = (*s - g) / 2e-6;
            }
        }
        // −(C q̇ + g) = −Y(q, q̇, 0).
        let y = joint_torque_regressor(model, data, q, v, zeros)?;
        fold(y, bodies, theta, nv, -1.0, &mut pt.work, &mut pt.work_nominal);
        // Ṁ q̇: M(q ± ε q̇) q̇, a central difference with a step of 1e-6 rad along q̇.
        let speed = v.iter().fold(0.0_f64, |m, x| m.max(x.abs()));
        if speed > 1e-12 {
            let eps = 1e-6 / speed;
            for (sign, scale) in [(1.0, 0.5 / eps), (-1.0, -0.5 / eps)] {
                for j in 0..nv {
                    self.q_shift[j] = q[j] + sign * eps * v[j];
                }
                let y = joint_torque_regressor(model, data, &self.q_shift, zeros, v)?;
                fold(y, bodies, theta, nv, scale, &mut pt.work, &mut pt.work_nominal);
                let y = joint_torque_regressor(model, data, &self.q_shift, zeros, zeros)?;
                fold(y, bodies, theta, nv, -scale, &mut pt.work, &mut pt.work_nominal);
            }
        }
        for j in 0..nv {
            pt.coulomb[j] = self.coulomb_nominal[j] * (v[j] / model.friction_velocity).tanh();
        }
        let m = crate::crba(model, data, q)?;
        for j in 0..nv {
            pt.mass_rows[j] = m[j * nv..(j + 1) * nv].iter().map(|x| x * x).sum();
        }
        // ∂g/∂q by central differences (1e-6 rad), column by column.
        pt.gravity_rows.fill(0.0);
        for k in 0..nv {
            self.q_shift.copy_from_slice(q);
            self.q_shift[k] += 1e-6;
            self.g_plus.copy_from_slice(gravity(model, data, &self.q_shift)?);
            self.q_shift[k] -= 2e-6;
            let g_minus = gravity(model, data, &self.q_shift)?;
            for j in 0..nv {
                let d = (self.g_plus[j] - g_minus[j]) / 2e-6;
                pt.gravity_rows[j] += d * d;
            }
        }
        Ok(())
    }

    /// One Kalman (RLS) step from `estimate_before` and the covariance with H
    /// (`h`), the innovation (`y`) and the noise `r`, into `estimate`; the
    /// covariance is updated on the `last` iteration only.
    fn kalman_update(&mut self, last: bool) -> Result<()> {
        let (p, nv) = (self.p, self.nv);
        let lambda = self.options.forgetting;
        // PH = P Hᵀ (p × nv).
        for i in 0..p {
            for j in 0..nv {
                let mut s = 0.0;
                for c in 0..p {
                    s += self.cov[i * p + c] * self.h[j * p + c];
                }
                self.ph[i * nv + j] = s;
            }
        }
        // H P Hᵀ (nv × nv).
        for i in 0..nv {
            for j in 0..nv {
                let mut s = 0.0;
                for c in 0..p {
                    s += self.h[i * p + c] * self.ph[c * nv + j];
                }
                self.hph[i * nv + j] = s;
            }
        }
        // S = H P Hᵀ + β λ R and its Cholesky factor. β > 1 when the innovation is
        // beyond what S explains (its normalised square above the 99 % point of
        // χ²(nv)): an interval whose momentum balance errs by more than the noise
        // assumed (fast motion through the trapezoid, an unmodelled push) counts less.
        let threshold = nv as f64 + 3.0 * (2.0 * nv as f64).sqrt();
        let mut beta = 1.0;
        for _ in 0..60 {
            self.s.copy_from_slice(&self.hph);
            for i in 0..nv {
                self.s[i * nv + i] += beta * lambda * self.r[i];
            }
            cholesky_in_place(&mut self.s, nv).map_err(|_| {
                let (field, value, what) = covariance_field(&self.options);
                NopError::config(
                    field,
                    value,
                    format!("{what} that keeps the momentum balance's covariance positive (finite and well conditioned)"),
                )
            })?;
            self.e.copy_from_slice(&self.y);
            cholesky_solve(&self.s, nv, &mut self.e);
            let nis: f64 = self.e.iter().zip(&self.y).map(|(a, b)| a * b).sum();
            if last && beta == 1.0 {
                self.stats.innovation_nis += nis;
                self.stats.innovation_dims += nv as u64;
            }
            if nis <= threshold {
                break;
            }
            beta *= nis / threshold;
        }
        if beta > 1.0 {
            self.stats.inflated += 1;
        }
        // K = PH S⁻¹, row by row (S is symmetric), into ph.
        for i in 0..p {
            cholesky_solve(&self.s, nv, &mut self.ph[i * nv..(i + 1) * nv]);
        }
        for i in 0..p {
            let mut s = 0.0;
            for j in 0..nv {
                s += self.ph[i * nv + j] * self.y[j];
            }
            self.estimate[i] = self.estimate_before[i] + s;
        }
        if !last {
            return Ok(());
        }
        // P = (P − K H P) / λ, a column at a time: column c of H P reads only
        // column c of P, still the old one when its turn comes.
        for c in 0..p {
            for j in 0..nv {
                let mut s = 0.0;
                for d in 0..p {
                    s += self.h[j * p + d] * self.cov[d * p + c];
                }
                self.y[j] = s;
            }
            for i in 0..p {
                let mut s = 0.0;
                for j in 0..nv {
                    s += self.ph[i * nv + j] * self.y[j];
                }
                self.cov[i * p + c] -= s;
            }
        }
        // Symmetrise, apply λ, keep the covariance within the prior's trace.
        let mut trace = 0.0;
        for i in 0..p {
            for c in 0..i {
                let m = 0.5 * (self.cov[i * p + c] + self.cov[c * p + i]) / lambda;
                self.cov[i * p + c] = m;
                self.cov[c * p + i] = m;
            }
            self.cov[i * p + i] /= lambda;
            trace += self.cov[i * p + i];
        }
        if trace > self.prior_trace {
            let scale = self.prior_trace / trace;
            self.cov.iter_mut().for_each(|x| *x *= scale);
        }
        if let Some(i) = self.estimate.iter().position(|x| !x.is_finite()) {
            return Err(NopError::Divergence {
                time: self.newest.tick as f64 * self.dt,
                step: self.newest.tick,
                message: format!("the adaptation's estimate of {} is {}", self.names[i], self.estimate[i]),
            });
        }
        Ok(())
    }

    /// Write the estimate into `model`, projected onto physical bodies (and
    /// dampings ≥ 0); one with a body of mass ≤ 0 is not applied.
    fn apply(&mut self, model: &mut Model) -> Result<bool> {
        self.payload_clamped = false;
        self.delta_theta(true);
        let mut params = [0.0; PARAMETERS_PER_BODY];
        for (slot, &b) in self.bodies.iter().enumerate() {
            if self.theta_nominal[PARAMETERS_PER_BODY * b] + self.dtheta[PARAMETERS_PER_BODY * slot] <= 0.0 {
                self.stats.rejected += 1;
                return Ok(false);
            }
        }
        let mut projected = self.payload_clamped;
        for (slot, &b) in self.bodies.iter().enumerate() {
            for k in 0..PARAMETERS_PER_BODY {
                params[k] = self.theta_nominal[PARAMETERS_PER_BODY * b + k] + self.dtheta[PARAMETERS_PER_BODY * slot + k];
            }
            // Floor 1e-9 kg·m² on the second moments about the centre of mass: a point-like
            // payload stays near a point. A body the nominal model already has
            // unphysical (the xArm6's link2 and link3) is held to no more than it.
            if self.nominal_physical[slot] {
                projected |= project_physical(&mut params, 1e-9);
            }
            model.inertia[b] = body_inertia_from_parameters(&params, &model.link_rotation[b]);
        }
        if let Some(at) = self.damping_at {
            for j in 0..self.nv {
                let (x, var) = (self.estimate[at + j], self.cov[(at + j) * self.p + at + j]);
                let change = if x == 0.0 { 0.0 } else { x * (1.0 - var / (x * x)).max(0.0) };
                let b = self.damping_nominal[j] + change;
                projected |= b < 0.0;
                model.damping[j] = b.max(0.0);
            }
            // The description's friction stays unapplied when the nominal model ignored it.
            model.friction.copy_from_slice(&self.coulomb_nominal);
            model.apply_joint_friction = true;
            self.substeps = self.substeps_for(model);
        }
        self.stats.projected += projected as u64;
        Ok(true)
    }

    /// [`Model::stable_substeps`] at the nominal model's inertia (no allocation).
    fn substeps_for(&self, model: &Model) -> usize {
        if !model.apply_joint_friction {
            return 1;
        }
        let worst = (0..self.nv)
            .map(|j| (model.damping[j] + model.friction[j] / model.friction_velocity) * self.dt * self.inverse_inertia[j] / 2.0)
            .fold(1.0_f64, f64::max);
        worst.ceil().min(crate::limits::MAX_PLANT_SUBSTEPS as f64) as usize
    }

    fn reset_prior(&mut self) {
        let p = self.p;
        self.estimate.fill(0.0);
        self.cov.fill(0.0);
        for i in 0..p {
            self.cov[i * p + i] = self.prior[i];
        }
    }

    /// Back to the prior (a [`Compensator::reset`](crate::sim::Compensator::reset)); `model` gets the nominal parameters back.
    pub(crate) fn reset(&mut self, model: &mut Model) {
        self.reset_prior();
        self.points = 0;
        self.window.open = false;
        self.applied_sum.fill(0.0);
        self.stats = AdaptationStats::default();
        let mut params = [0.0; PARAMETERS_PER_BODY];
        for &b in &self.bodies {
            params.copy_from_slice(&self.theta_nominal[PARAMETERS_PER_BODY * b..PARAMETERS_PER_BODY * (b + 1)]);
            model.inertia[b] = body_inertia_from_parameters(&params, &model.link_rotation[b]);
        }
        if self.damping_at.is_some() && !self.applied_friction_before {
            model.apply_joint_friction = false;
        }
        if self.damping_at.is_some() {
            model.damping.copy_from_slice(&self.damping_model);
            model.friction.copy_from_slice(&self.friction_model);
        }
        self.substeps = self.substeps_for(model);
    }
}

/// θ (10) of a point mass `m` with first moment `h` = m c (link frame),
/// inertia about the link's origin (|h|² 1 − h hᵀ)/m, and its Jacobian
/// ∂θ/∂(m, h) (10 × 4, row-major). The first moments are linear, so that an
/// estimate starting from no payload (m = 0) sees them at once; the inertia
/// is quadratic, taken at a mass of at least `m_min` (small payloads: small
/// inertia, whatever the noise in m).
fn point_mass(m: f64, h: [f64; 3], m_min: f64) -> ([f64; PARAMETERS_PER_BODY], [f64; PARAMETERS_PER_BODY * PAYLOAD]) {
    let [x, y, z] = h;
    let (mi, clamped) = if m >= m_min { (m, false) } else { (m_min, true) };
    let inv = 1.0 / mi;
    let inertia = [(y * y + z * z) * inv, -x * y * inv, (x * x + z * z) * inv, -x * z * inv, -y * z * inv, (x * x + y * y) * inv];
    let theta = [m, x, y, z, inertia[0], inertia[1], inertia[2], inertia[3], inertia[4], inertia[5]];
    // ∂I/∂m = −I/m (0 where the mass is clamped).
    let dm = |k: usize| if clamped { 0.0 } else { -inertia[k] * inv };
    #[rustfmt::skip]
    let jacobian = [
        1.0,   0.0,              0.0,              0.0,
        0.0,   1.0,              0.0,              0.0,
        0.0,   0.0,              1.0,              0.0,
        0.0,   0.0,              0.0,              1.0,
        dm(0), 0.0,              2.0 * y * inv,    2.0 * z * inv,
        dm(1), -y * inv,         -x * inv,         0.0,
        dm(2), 2.0 * x * inv,    0.0,              2.0 * z * inv,
        dm(3), -z * inv,         0.0,              -x * inv,
        dm(4), 0.0,              -z * inv,         -y * inv,
        dm(5), 2.0 * x * inv,    2.0 * y * inv,    0.0,
    ];
    (theta, jacobian)
}

impl AdaptationOptions {
    /// Check the ranges (the links are checked against a model by [`Adaptation::new`]).
    pub fn validate(&self) -> Result<()> {
        let positive = |field: &str, v: f64| {
            if v.is_finite() && v > 0.0 {
                Ok(())
            } else {
                Err(NopError::config(field, v, "a finite number > 0"))
            }
        };
        if !(self.forgetting.is_finite() && self.forgetting > 0.0 && self.forgetting <= 1.0) {
            return Err(NopError::config("forgetting", self.forgetting, "a factor in (0, 1]"));
        }
        positive("prior_payload_mass_std", self.prior_payload_mass_std)?;
        positive("prior_payload_com_std", self.prior_payload_com_std)?;
        positive("prior_relative_std", self.prior_relative_std)?;
        positive("prior_scale_std", self.prior_scale_std)?;
        positive("prior_damping_std", self.prior_damping_std)?;
        if !(self.velocity_noise_std.is_finite() && self.velocity_noise_std >= 0.0) {
            return Err(NopError::config(
                "velocity_noise_std",
                self.velocity_noise_std,
                "a finite number ≥ 0 (0: the config's noise_std_v)",
            ));
        }
        positive("max_interval", self.max_interval)?;
        if !(self.momentum_window.is_finite() && self.momentum_window >= 0.0) {
            return Err(NopError::config("momentum_window", self.momentum_window, "a finite span ≥ 0 s (0: every interval)"));
        }
        Ok(())
    }
}

/// The option to name when the balance's covariance H P Hᵀ + λR is not positive:
/// the prior set furthest above its default (a huge prior makes H P Hᵀ overflow
/// or swamp the noise), else the measurement noise. Returns (field, value, what it should be).
fn covariance_field(options: &AdaptationOptions) -> (&'static str, f64, &'static str) {
    let d = AdaptationOptions::default();
    let o = options;
    let priors = [
        ("prior_payload_mass_std", o.prior_payload_mass_std, d.prior_payload_mass_std),
        ("prior_payload_com_std", o.prior_payload_com_std, d.prior_payload_com_std),
        ("prior_relative_std", o.prior_relative_std, d.prior_relative_std),
        ("prior_scale_std", o.prior_scale_std, d.prior_scale_std),
        ("prior_damping_std", o.prior_damping_std, d.prior_damping_std),
    ];
    let widest = priors.iter().max_by(|a, b| (a.1 / a.2).total_cmp(&(b.1 / b.2))).expect("five priors");
    if widest.1 > widest.2 {
        (widest.0, widest.1, "a prior standard deviation")
    } else {
        ("velocity_noise_std", o.velocity_noise_std, "a noise level")
    }
}

/// `target += sign · Y[:, columns of bodies]`, `nominal += sign · Y θ` (Y is nv × 10nv).
#[inline]
fn fold(y: &[f64], bodies: &[usize], theta: &[f64], nv: usize, sign: f64, target: &mut [f64], nominal: &mut [f64]) {
    let cols = PARAMETERS_PER_BODY * nv;
    let pb = PARAMETERS_PER_BODY * bodies.len();
    for i in 0..nv {
        let row = &y[i * cols..(i + 1) * cols];
        let mut dot = 0.0;
        for (r, t) in row.iter().zip(theta) {
            dot += r * t;
        }
        nominal[i] += sign * dot;
        for (n, &b) in bodies.iter().enumerate() {
            for k in 0..PARAMETERS_PER_BODY {
                target[i * pb + PARAMETERS_PER_BODY * n + k] += sign * row[PARAMETERS_PER_BODY * b + k];
            }
        }
    }
}

/// `target = Y[:, columns of bodies]` (Y is nv × 10nv, target nv × 10·bodies).
#[inline]
fn gather(y: &[f64], bodies: &[usize], nv: usize, target: &mut [f64]) {
    let cols = PARAMETERS_PER_BODY * nv;
    let pb = PARAMETERS_PER_BODY * bodies.len();
    for i in 0..nv {
        for (n, &b) in bodies.iter().enumerate() {
            target[i * pb + PARAMETERS_PER_BODY * n..i * pb + PARAMETERS_PER_BODY * (n + 1)]
                .copy_from_slice(&y[i * cols + PARAMETERS_PER_BODY * b..i * cols + PARAMETERS_PER_BODY * (b + 1)]);
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_point_mass_jacobian_is_its_derivative() {
        let (m, h) = (1.7, [0.03, -0.02, 0.11]);
        let (_, jacobian) = point_mass(m, h, 0.1);
        let eps = 1e-6;
        for c in 0..PAYLOAD {
            let mut plus = [m, h[0], h[1], h[2]];
            let mut minus = plus;
            plus[c] += eps;
            minus[c] -= eps;
            let (tp, _) = point_mass(plus[0], [plus[1], plus[2], plus[3]], 0.1);
            let (tm, _) = point_mass(minus[0], [minus[1], minus[2], minus[3]], 0.1);
            for k in 0..PARAMETERS_PER_BODY {
                let numeric = (tp[k] - tm[k]) / (2.0 * eps);
                assert!((numeric - jacobian[k * PAYLOAD + c]).abs() < 1e-7, "θ[{k}] by φ[{c}]: {numeric} vs {}", jacobian[k * PAYLOAD + c]);
            }
        }
        // A point mass is a physical body at the limit: its second moment about its centre is 0.
        let (theta, _) = point_mass(m, h, 0.1);
        let (_, min) = crate::dynamics::regressor::is_physical(&theta);
        assert!(min.abs() < 1e-12, "{min}");
    }
}
