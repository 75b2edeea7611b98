//! Timing helpers behind `nop bench`: per-call wall times measured in Rust,
//! without Python in the loop.

use std::time::Instant;

use std::path::PathBuf;

use nop_core::sim::{Dynamics, Reference};
use nop_core::Data;
use numpy::PyArray1;
use pyo3::prelude::*;

use crate::errors::{config_error, shape_error, IntoPyResult};
use crate::params::PyConfig;
use crate::robot::PyRobot;
use crate::sim::make_predictor;

/// Seconds per call of a dynamics function on a fixed state: `samples` timings,
/// each the mean over `inner` calls.
#[pyfunction]
pub fn time_dynamics<'py>(
    py: Python<'py>,
    robot: &PyRobot,
    name: &str,
    samples: usize,
    inner: usize,
) -> PyResult<Bound<'py, PyArray1<f64>>> {
    let model = robot.model.clone();
    let n = model.nv();
    let q: Vec<f64> = (0..n).map(|i| 0.1 * i as f64 - 0.2).collect();
    let v: Vec<f64> = (0..n).map(|i| 0.3 - 0.05 * i as f64).collect();
    let a: Vec<f64> = (0..n).map(|i| 0.5 * i as f64).collect();
    // The inputs have the model's sizes, so the calls cannot fail; a sum keeps them observable.
    fn sum(r: nop_core::Result<&[f64]>) -> f64 {
        r.map(|x| x.iter().sum()).unwrap_or(f64::NAN)
    }
    type Call = fn(&nop_core::Model, &mut Data, &[f64], &[f64], &[f64]) -> f64;
    let call: Call = match name {
        "rnea" => |m, d, q, v, a| sum(nop_core::rnea(m, d, q, v, a)),
        "aba" => |m, d, q, v, a| sum(nop_core::aba(m, d, q, v, a)),
        "crba" => |m, d, q, _, _| sum(nop_core::crba(m, d, q)),
        "nonlinear_effects" => |m, d, q, v, _| sum(nop_core::nonlinear_effects(m, d, q, v)),
        "gravity" => |m, d, q, _, _| sum(nop_core::gravity(m, d, q)),
        other => {
            return Err(config_error(
                py,
                "name",
                format!("{other:?}"),
                "one of \"rnea\", \"aba\", \"crba\", \"nonlinear_effects\", \"gravity\"",
            ))
        }
    };
    let inner = inner.max(1);
    let times = py.detach(|| {
        let mut data = Data::new(&model);
        let mut sink = 0.0;
        for _ in 0..inner {
            sink += call(&model, &mut data, &q, &v, &a);
        }
        let out: Vec<f64> = (0..samples)
            .map(|_| {
                let start = Instant::now();
                for _ in 0..inner {
                    sink += call(&model, &mut data, std::hint::black_box(&q), &v, &a);
                }
                start.elapsed().as_secs_f64() / inner as f64
            })
            .collect();
        std::hint::black_box(sink);
        out
    });
    Ok(PyArray1::from_vec(py, times))
}

/// Seconds per predictor evaluation at a realistic operating point (the state
/// and delay line after 1 s of the configured loop), `samples` timings.
/// Neural predictors take `model` (.onnx), `threads` and `library` as in `simulate`.
#[pyfunction]
#[pyo3(signature = (robot, config, predictor, samples, model=None, threads=1))]
pub fn time_predictor<'py>(
    py: Python<'py>,
    robot: &PyRobot,
    config: &PyConfig,
    predictor: &str,
    samples: usize,
    model: Option<PathBuf>,
    threads: usize,
) -> PyResult<Bound<'py, PyArray1<f64>>> {
    let config = config.inner.clone();
    let (mut p, _) = make_predictor(py, predictor, &config, model, threads)?;
    let model = robot.model.clone();
    config.validate(&model).py(py)?;
    let times = py
        .detach(|| -> nop_core::Result<Vec<f64>> {
            let (x, line) = nop_core::sim::simulate::operating_point(&model, &config)?;
            let mut dynamics = Dynamics::new(&model, config.dt);
            let mut z = vec![0.0; x.len()];
            p.prepare(&model, &config, Some(&Reference::from_config(&config, &model)))?;
            p.predict(&mut dynamics, &x, &line, 1.0, &mut z)?;
            (0..samples)
                .map(|_| {
                    let start = Instant::now();
                    p.predict(&mut dynamics, std::hint::black_box(&x), &line, 1.0, &mut z)?;
                    Ok(start.elapsed().as_secs_f64())
                })
                .collect()
        })
        .py(py)?;
    Ok(PyArray1::from_vec(py, times))
}

/// Run a predictor on many (measurement, input history) pairs, one at a time
/// on this thread as the loop would: returns {"prediction" (B', 2nv),
/// "seconds" (B',) wall time of each evaluation, "dynamics_calls" (B',)
/// forward-dynamics calls of each}. `input_history` is (B·N, nv), pair b's N
/// rows oldest first. Stops early (B' < B) once `max_seconds` of evaluation
/// have been spent. Case 1 needs its reference: use `Operator` instead.
#[pyfunction]
#[pyo3(signature = (robot, config, predictor, measurement, input_history, model=None, threads=1, max_seconds=None))]
#[allow(clippy::too_many_arguments)] // mirrors time_predictor's arguments plus the pairs
pub fn predict_pairs<'py>(
    py: Python<'py>,
    robot: &PyRobot,
    config: &PyConfig,
    predictor: &str,
    measurement: &Bound<'py, PyAny>,
    input_history: &Bound<'py, PyAny>,
    model: Option<PathBuf>,
    threads: usize,
    max_seconds: Option<f64>,
) -> PyResult<Bound<'py, pyo3::types::PyDict>> {
    let config = config.inner.clone();
    if predictor == "case1" {
        return Err(config_error(
            py,
            "predictor",
            "\"case1\"",
            "a predictor of P(0): case 1 needs the reference of each pair, use nop.Operator",
        ));
    }
    let onnx = model;
    let model = robot.model.clone();
    config.validate(&model).py(py)?;
    let (n, w, delay) = (model.nv(), 2 * model.nv(), config.delay_steps());
    let m = crate::arrays::read_rows(py, measurement, "measurement", w)?;
    let h = crate::arrays::read_rows(py, input_history, "input_history", n)?;
    if h.rows != m.rows * delay {
        return Err(shape_error(
            py,
            "input_history",
            format!("{} rows: {} pairs × N = {delay}", m.rows * delay, m.rows),
            format!("{} rows", h.rows),
        ));
    }
    let (mut p, _) = make_predictor(py, predictor, &config, onnx, threads)?;
    p.prepare(&model, &config, Some(&Reference::from_config(&config, &model))).py(py)?;
    let budget = max_seconds.unwrap_or(f64::INFINITY);
    let (mut prediction, mut seconds, mut calls) = (Vec::with_capacity(m.rows * w), Vec::with_capacity(m.rows), Vec::with_capacity(m.rows));
    let mut dynamics = Dynamics::new(&model, config.dt);
    let mut line = nop_core::sim::DelayLine::new(delay, &vec![0.0; n]);
    let (mut z, mut sink) = (vec![0.0; w], vec![0.0; n]);
    let mut spent = 0.0;
    let mut b = 0;
    // Chunks between Ctrl-C checks.
    while b < m.rows && spent < budget {
        let end = (b + 64).min(m.rows);
        py.detach(|| -> nop_core::Result<()> {
            for pair in b..end {
                if spent >= budget {
                    break;
                }
                for row in 0..delay {
                    let at = (pair * delay + row) * n;
                    line.push(&h.values[at..at + n], &mut sink);
                }
                let before = dynamics.dynamics_calls;
                let start = Instant::now();
                let at_pair =
                    |message: String| nop_core::NopError::Divergence { time: 0.0, step: 0, message: format!("pair {pair}: {message}") };
                p.predict(&mut dynamics, &m.values[pair * w..(pair + 1) * w], &line, 0.0, &mut z).map_err(|e| match e {
                    nop_core::NopError::Divergence { message, .. } => at_pair(message),
                    other => other,
                })?;
                let took = start.elapsed().as_secs_f64();
                if let Some(i) = z.iter().position(|v| !v.is_finite()) {
                    return Err(at_pair(format!("the prediction's component {i} is {}", z[i])));
                }
                spent += took;
                seconds.push(took);
                calls.push((dynamics.dynamics_calls - before) as f64);
                prediction.extend_from_slice(&z);
            }
            Ok(())
        })
        .py(py)?;
        py.check_signals()?;
        b = end;
    }
    let d = pyo3::types::PyDict::new(py);
    let done = seconds.len();
    d.set_item("prediction", crate::arrays::to_numpy(py, prediction, &[done, w])?)?;
    d.set_item("seconds", PyArray1::from_vec(py, seconds))?;
    d.set_item("dynamics_calls", PyArray1::from_vec(py, calls))?;
    Ok(d)
}
