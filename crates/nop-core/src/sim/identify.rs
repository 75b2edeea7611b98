//! Offline identification: online adaptation's estimator (recursive least
//! squares on the momentum balance, [`crate::sim::adaptation`]) run once over
//! a whole log of measurements and the inputs the plant received, with the
//! excitation check and the a-posteriori variance factor of its innovations.

use crate::error::{NopError, Result};
use crate::robot::data::Data;
use crate::robot::model::Model;
use crate::sim::adaptation::{Adaptation, AdaptationOptions, AdaptationStats};

/// What [`identify_log`] found: the estimator of online adaptation run once
/// over a whole log.
#[derive(Clone, Debug)]
pub struct Identified {
    /// The estimated parameters ([`Adaptation::parameter_names`]).
    pub names: Vec<String>,
    /// The model with the estimate written in, as online adaptation writes it
    /// (physical bodies, projected if need be; estimates that do not stand out
    /// of their own noise shrunk toward the nominal; the dampings applied):
    /// the model to run the controller and the predictor on.
    pub model: Model,
    /// Their nominal values.
    pub nominal: Vec<f64>,
    /// The estimates (nominal + change).
    pub estimate: Vec<f64>,
    /// Posterior standard deviations, scaled by √`variance_factor` when that is above 1.
    pub standard_errors: Vec<f64>,
    /// The a-posteriori variance factor Σ νᵀS⁻¹ν / (Σ nv − P) of the log's
    /// innovations under the assumed noise: near 1 when the noise model holds;
    /// above 1 the residuals are larger than assumed (errors in the measured
    /// velocities entering the regressor, unmodelled effects), and the
    /// standard errors are inflated by its square root.
    pub variance_factor: f64,
    /// Posterior over prior standard deviation per parameter (before the
    /// variance factor): near 1, the log
    /// says nothing about it; near 0, it determines it.
    pub prior_fraction: Vec<f64>,
    /// Condition number of the information the log added, in units of the
    /// prior's standard deviations (large: some direction is barely excited).
    pub condition: f64,
    /// Counts.
    pub stats: AdaptationStats,
}

/// The largest posterior-over-prior standard deviation [`identify_log`]
/// accepts for a parameter: above it the log has not excited that parameter
/// enough to say anything about it (the estimate would be the prior's).
pub const DEFAULT_MAX_PRIOR_FRACTION: f64 = 0.5;

/// The span of [`identify_log`]'s momentum balances by default, s
/// ([`AdaptationOptions::momentum_window`] is online adaptation's, 0 there).
/// Measured on 20 s logs of the paper's loop with 1 and 3 kg payloads, seeds
/// 0–3 (σ_v = 0.005 rad/s, gaps of 20–100 ms): per interval the payload mass
/// sat 0.5–1.1 % low, up to 3.7 standard errors below the truth (errors in
/// variables); over 0.2 s, within −0.28 … +0.02 % and 1.3 standard errors.
/// Online, 0.2 s windows tracked worse (one run of six 10× the known model's
/// error, from the first seconds' estimates), so there it stays 0.
pub const DEFAULT_IDENTIFY_MOMENTUM_WINDOW: f64 = 0.2;

/// Offline identification from a log of a closed loop (or a robot's): the
/// sparse, noisy measurements `measurements` (S × 2nv, [q, q̇]) taken at the
/// ticks `sample_ticks` (S, increasing, t = tick·dt) and the inputs the plant
/// received at every tick from t = 0, `applied` (K × nv, K > the last sample
/// tick): the momentum balance over each interval, as online (no
/// accelerations), estimated once over the log with the prior of `options`.
/// A parameter the log does not determine (posterior σ above
/// `max_prior_fraction` of the prior's) is a [`NopError::Config`] naming it,
/// with the condition number: never a garbage estimate. Each balance spans
/// at least `momentum_window` s (in place of `options.momentum_window`;
/// [`DEFAULT_IDENTIFY_MOMENTUM_WINDOW`] by default).
#[allow(clippy::too_many_arguments)]
pub fn identify_log(
    model: &Model,
    config: &crate::sim::SimConfig,
    options: &AdaptationOptions,
    sample_ticks: &[usize],
    measurements: &[f64],
    applied: &[f64],
    max_prior_fraction: f64,
    momentum_window: f64,
) -> Result<Identified> {
    let options = &AdaptationOptions { momentum_window, ..options.clone() };
    let nv = model.nv();
    let s = sample_ticks.len();
    if measurements.len() != s * 2 * nv {
        return Err(NopError::Shape {
            what: "measurements (rows of [q, q̇] per sample tick)".into(),
            expected: s * 2 * nv,
            got: measurements.len(),
        });
    }
    if nv == 0 || applied.is_empty() || !applied.len().is_multiple_of(nv) {
        return Err(NopError::config(
            "applied",
            format!("{} values", applied.len()),
            format!("the inputs the plant received at every tick from t = 0, K × {nv} values"),
        ));
    }
    let ticks = applied.len() / nv;
    if s < 3 {
        return Err(NopError::config("sample_ticks", format!("{s} samples"), "at least 3 measurements"));
    }
    if let Some(w) = sample_ticks.windows(2).position(|w| w[1] <= w[0]) {
        return Err(NopError::config(format!("sample_ticks[{}]", w + 1), sample_ticks[w + 1], "increasing ticks"));
    }
    if sample_ticks[s - 1] >= ticks {
        return Err(NopError::config(
            "applied",
            format!("{ticks} ticks"),
            format!("inputs up to the last sample's tick {} (the log lacks the inputs the plant received)", sample_ticks[s - 1]),
        ));
    }
    for (what, values) in [("measurements", measurements), ("applied", applied)] {
        if let Some(i) = values.iter().position(|v| !v.is_finite()) {
            return Err(NopError::config(format!("{what}[{i}]"), values[i], "finite values"));
        }
    }
    if !(max_prior_fraction.is_finite() && max_prior_fraction > 0.0) {
        return Err(NopError::config("max_prior_fraction", max_prior_fraction, "a fraction > 0"));
    }
    let mut estimator = Adaptation::new(model, options, config)?;
    let mut scratch = model.clone();
    let mut data = Data::new(model);
    let mut tick = 0;
    for (n, &sample) in sample_ticks.iter().enumerate() {
        while tick < sample {
            estimator.accumulate(&applied[tick * nv..(tick + 1) * nv]);
            tick += 1;
        }
        estimator.sum_now();
        estimator.observe(&mut scratch, &mut data, sample, &measurements[n * 2 * nv..(n + 1) * 2 * nv])?;
    }
    let p = estimator.p;
    let prior_std: Vec<f64> = estimator.prior.iter().map(|v| v.sqrt()).collect();
    let standard_errors = estimator.standard_errors();
    let prior_fraction: Vec<f64> = standard_errors.iter().zip(&prior_std).map(|(a, b)| a / b).collect();
    // The information added, D (P⁻¹ − P₀⁻¹) D with D the prior's standard deviations.
    let cov = nalgebra::DMatrix::from_row_slice(p, p, &estimator.cov);
    let condition = match cov.try_inverse() {
        Some(inv) => {
            let mut info = inv;
            for i in 0..p {
                info[(i, i)] -= 1.0 / estimator.prior[i];
            }
            let d = nalgebra::DMatrix::from_diagonal(&nalgebra::DVector::from_vec(prior_std.clone()));
            let scaled = &d * info * &d;
            let eigen = scaled.symmetric_eigenvalues();
            let (lo, hi) = eigen.iter().fold((f64::INFINITY, 0.0_f64), |(lo, hi), &e| (lo.min(e), hi.max(e)));
            if lo > 0.0 {
                hi / lo
            } else {
                f64::INFINITY
            }
        }
        None => f64::INFINITY,
    };
    let weak: Vec<String> = estimator
        .names
        .iter()
        .zip(&prior_fraction)
        .filter(|(_, f)| **f > max_prior_fraction)
        .map(|(n, f)| format!("{n} (σ {:.0} % of the prior's)", 100.0 * f))
        .collect();
    if !weak.is_empty() {
        return Err(NopError::config(
            "excitation",
            format!("condition number {condition:.3e}"),
            format!(
                "a log that determines every estimated parameter (posterior σ at most {:.0} % of the prior's); it leaves {}: excite the robot more, log longer, or estimate fewer parameters",
                100.0 * max_prior_fraction,
                weak.join(", ")
            ),
        ));
    }
    let nominal = estimator.nominal();
    let estimate = nominal.iter().zip(&estimator.estimate).map(|(a, b)| a + b).collect();
    let stats = estimator.stats;
    let dof = stats.innovation_dims.saturating_sub(p as u64).max(1) as f64;
    let variance_factor = stats.innovation_nis / dof;
    let inflation = variance_factor.max(1.0).sqrt();
    let standard_errors = standard_errors.iter().map(|e| e * inflation).collect();
    // `scratch` has had every update written in, the last one included.
    Ok(Identified {
        names: estimator.names.clone(),
        model: scratch,
        nominal,
        estimate,
        standard_errors,
        variance_factor,
        prior_fraction,
        condition,
        stats,
    })
}
