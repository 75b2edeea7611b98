//! Wall times per call of the dynamics and the predictors, measured in Rust
//! with nothing between the calls (`nop bench`'s timings; criterion's benches
//! in `benches/` measure the same calls statistically).

use std::sync::atomic::{AtomicBool, Ordering};
use std::time::Instant;

use crate::error::{NopError, Result};
use crate::neural::Operator;
use crate::robot::data::Data;
use crate::robot::model::Model;
use crate::sim::config::SimConfig;
use crate::sim::delay_line::DelayLine;
use crate::sim::integrator::Dynamics;
use crate::sim::predictor::Predictor;
use crate::sim::reference::Reference;

/// The dynamics functions [`time_dynamics`] times, by name.
pub const DYNAMICS: &[&str] = &["rnea", "aba", "crba", "nonlinear_effects", "gravity"];

/// Seconds per call of the dynamics function `name` (one of [`DYNAMICS`]) on
/// a fixed state: `samples` timings, each the mean over `inner` calls (≥ 1).
pub fn time_dynamics(model: &Model, name: &str, samples: usize, inner: usize) -> Result<Vec<f64>> {
    let n = model.nv();
    let q: Vec<f64> = (0..n).map(|i| 0.1 * i as f64 - 0.2).collect();
    let v: Vec<f64> = (0..n).map(|i| 0.3 - 0.05 * i as f64).collect();
    let a: Vec<f64> = (0..n).map(|i| 0.5 * i as f64).collect();
    // The inputs have the model's sizes, so the calls cannot fail; a sum keeps them observable.
    fn sum(r: Result<&[f64]>) -> f64 {
        r.map(|x| x.iter().sum()).unwrap_or(f64::NAN)
    }
    type Call = fn(&Model, &mut Data, &[f64], &[f64], &[f64]) -> f64;
    let call: Call = match name {
        "rnea" => |m, d, q, v, a| sum(crate::rnea(m, d, q, v, a)),
        "aba" => |m, d, q, v, a| sum(crate::aba(m, d, q, v, a)),
        "crba" => |m, d, q, _, _| sum(crate::crba(m, d, q)),
        "nonlinear_effects" => |m, d, q, v, _| sum(crate::nonlinear_effects(m, d, q, v)),
        "gravity" => |m, d, q, _, _| sum(crate::gravity(m, d, q)),
        other => {
            let names: Vec<String> = DYNAMICS.iter().map(|n| format!("{n:?}")).collect();
            return Err(NopError::config_debug("name", other, format!("one of {}", names.join(", "))));
        }
    };
    let inner = inner.max(1);
    let mut data = Data::new(model);
    let mut sink = 0.0;
    for _ in 0..inner {
        sink += call(model, &mut data, &q, &v, &a);
    }
    let times = (0..samples)
        .map(|_| {
            let start = Instant::now();
            for _ in 0..inner {
                sink += call(model, &mut data, std::hint::black_box(&q), &v, &a);
            }
            start.elapsed().as_secs_f64() / inner as f64
        })
        .collect();
    std::hint::black_box(sink);
    Ok(times)
}

/// Seconds per evaluation of `predictor` at a realistic operating point (the
/// state and delay line after 1 s of the configured loop,
/// [`crate::sim::simulate::operating_point`]): `samples` timings after one
/// warm-up call.
pub fn time_predictor(model: &Model, config: &SimConfig, predictor: &mut (dyn Predictor + Send), samples: usize) -> Result<Vec<f64>> {
    config.validate(model)?;
    let (x, line) = crate::sim::simulate::operating_point(model, config)?;
    let mut dynamics = Dynamics::new(model, config.dt);
    let mut z = vec![0.0; x.len()];
    predictor.prepare(model, config, Some(&Reference::from_config(config, model)))?;
    predictor.predict(&mut dynamics, &x, &line, 1.0, &mut z)?;
    (0..samples)
        .map(|_| {
            let start = Instant::now();
            predictor.predict(&mut dynamics, std::hint::black_box(&x), &line, 1.0, &mut z)?;
            Ok(start.elapsed().as_secs_f64())
        })
        .collect()
}

/// Wall times of `samples` single evaluations of `operator` (seconds each)
/// after `warmup` untimed ones, on a fixed input (the cost does not depend on
/// the values).
pub fn time_operator(operator: &mut Operator, samples: usize, warmup: usize) -> Result<Vec<f64>> {
    let c = &operator.card;
    let (n, w) = (c.input_dim, c.state_dim);
    let m = vec![0.01; w];
    let h = vec![0.0; c.delay_steps * n];
    let r = vec![0.0; c.extra_len()];
    let mut out = vec![0.0; if c.case == 1 { c.horizon_points * w } else { w }];
    for _ in 0..warmup {
        operator.evaluate(&m, &h, &r, &mut out)?;
    }
    (0..samples)
        .map(|_| {
            let start = Instant::now();
            operator.evaluate(std::hint::black_box(&m), &h, &r, &mut out)?;
            Ok(start.elapsed().as_secs_f64())
        })
        .collect()
}

/// [`time_predictor`] for several predictors in one run, interleaved: `rounds`
/// rounds, each timing every predictor in turn for its share of `samples`
/// (so that the machine's load, which changes within seconds, falls on all
/// alike); each predictor is prepared and warmed up once first. Returns each
/// predictor's `samples` seconds, in the order given.
pub fn time_predictors(
    model: &Model,
    config: &SimConfig,
    predictors: &mut [Box<dyn Predictor + Send>],
    samples: usize,
    rounds: usize,
) -> Result<Vec<Vec<f64>>> {
    config.validate(model)?;
    let (x, line) = crate::sim::simulate::operating_point(model, config)?;
    let mut dynamics = Dynamics::new(model, config.dt);
    let mut z = vec![0.0; x.len()];
    let reference = Reference::from_config(config, model);
    for p in predictors.iter_mut() {
        p.prepare(model, config, Some(&reference))?;
        p.predict(&mut dynamics, &x, &line, 1.0, &mut z)?;
    }
    let rounds = rounds.clamp(1, samples.max(1));
    let mut out: Vec<Vec<f64>> = predictors.iter().map(|_| Vec::with_capacity(samples)).collect();
    for round in 0..rounds {
        let n = samples / rounds + usize::from(round < samples % rounds);
        for (p, times) in predictors.iter_mut().zip(out.iter_mut()) {
            for _ in 0..n {
                let start = Instant::now();
                p.predict(&mut dynamics, std::hint::black_box(&x), &line, 1.0, &mut z)?;
                times.push(start.elapsed().as_secs_f64());
            }
        }
    }
    Ok(out)
}

/// [`time_operator`] for several operators in one run, interleaved in
/// `rounds` rounds as [`time_predictors`]: each operator's `samples` seconds
/// per single evaluation (batch 1), after `warmup` untimed ones each.
pub fn time_operators(operators: &mut [Operator], samples: usize, warmup: usize, rounds: usize) -> Result<Vec<Vec<f64>>> {
    let rounds = rounds.clamp(1, samples.max(1));
    let mut out: Vec<Vec<f64>> = operators.iter().map(|_| Vec::with_capacity(samples)).collect();
    for round in 0..rounds {
        let n = samples / rounds + usize::from(round < samples % rounds);
        for (op, times) in operators.iter_mut().zip(out.iter_mut()) {
            times.extend(time_operator(op, n, if round == 0 { warmup } else { 0 })?);
        }
    }
    Ok(out)
}

/// Wall times of `samples` calls of [`Operator::evaluate_rows`] on `rows` rows at once (a
/// fleet's batched call; seconds per call, divide by `rows` for the cost per row), after
/// `warmup` untimed ones, on a fixed input.
pub fn time_operator_rows(operator: &mut Operator, rows: usize, samples: usize, warmup: usize) -> Result<Vec<f64>> {
    let c = &operator.card;
    let (n, w) = (c.input_dim, c.state_dim);
    let m = vec![0.01; rows * w];
    let h = vec![0.0; rows * c.delay_steps * n];
    let r = vec![0.0; rows * c.extra_len()];
    let mut out = vec![0.0; rows * if c.case == 1 { c.horizon_points * w } else { w }];
    for _ in 0..warmup.max(1) {
        operator.evaluate_rows(rows, &m, &h, &r, &mut out)?;
    }
    (0..samples)
        .map(|_| {
            let start = Instant::now();
            operator.evaluate_rows(rows, std::hint::black_box(&m), &h, &r, &mut out)?;
            Ok(start.elapsed().as_secs_f64())
        })
        .collect()
}

/// What [`predict_pairs`] returns for the B' pairs it evaluated.
#[derive(Clone, Debug, Default)]
pub struct PairPredictions {
    /// Ẑ of each pair, (B', 2nv) row-major.
    pub prediction: Vec<f64>,
    /// Wall seconds of each evaluation, (B',).
    pub seconds: Vec<f64>,
    /// Forward-dynamics calls of each evaluation, (B',).
    pub dynamics_calls: Vec<f64>,
}

/// Run `predictor` on many (measurement, input history) pairs, one at a time
/// on this thread as the loop would. `measurement` is (B, 2nv) row-major;
/// `input_history` is (B·N, nv), pair b's N rows oldest first (N the
/// config's delay steps). Stops early (B' < B) once `budget_seconds` of
/// evaluation have been spent, or with `Interrupted` once `cancel` is set
/// (polled every pair). A non-finite Ẑ is a `Divergence` naming its pair.
/// Case 1 needs each pair's reference: the caller refuses it.
pub fn predict_pairs(
    model: &Model,
    config: &SimConfig,
    predictor: &mut (dyn Predictor + Send),
    measurement: &[f64],
    input_history: &[f64],
    budget_seconds: f64,
    cancel: &AtomicBool,
) -> Result<PairPredictions> {
    config.validate(model)?;
    let (n, w, delay) = (model.nv(), 2 * model.nv(), config.delay_steps());
    let pairs = measurement.len() / w;
    if measurement.len() != pairs * w {
        return Err(NopError::Shape { what: "measurement".into(), expected: pairs * w, got: measurement.len() });
    }
    if input_history.len() != pairs * delay * n {
        return Err(NopError::Shape { what: "input_history".into(), expected: pairs * delay * n, got: input_history.len() });
    }
    predictor.prepare(model, config, Some(&Reference::from_config(config, model)))?;
    let mut out = PairPredictions {
        prediction: Vec::with_capacity(pairs * w),
        seconds: Vec::with_capacity(pairs),
        dynamics_calls: Vec::with_capacity(pairs),
    };
    let mut dynamics = Dynamics::new(model, config.dt);
    let mut line = DelayLine::new(delay, &vec![0.0; n]);
    let (mut z, mut sink) = (vec![0.0; w], vec![0.0; n]);
    let mut spent = 0.0;
    for pair in 0..pairs {
        if spent >= budget_seconds {
            break;
        }
        if cancel.load(Ordering::Relaxed) {
            return Err(NopError::Interrupted);
        }
        for row in 0..delay {
            let at = (pair * delay + row) * n;
            line.push(&input_history[at..at + n], &mut sink);
        }
        let before = dynamics.dynamics_calls;
        let start = Instant::now();
        let at_pair = |message: String| NopError::Divergence { time: 0.0, step: 0, message: format!("pair {pair}: {message}") };
        predictor.predict(&mut dynamics, &measurement[pair * w..(pair + 1) * w], &line, 0.0, &mut z).map_err(|e| match e {
            NopError::Divergence { message, .. } => at_pair(message),
            other => other,
        })?;
        let took = start.elapsed().as_secs_f64();
        if let Some(i) = z.iter().position(|v| !v.is_finite()) {
            return Err(at_pair(format!("the prediction's component {i} is {}", z[i])));
        }
        spent += took;
        out.seconds.push(took);
        out.dynamics_calls.push((dynamics.dynamics_calls - before) as f64);
        out.prediction.extend_from_slice(&z);
    }
    Ok(out)
}
