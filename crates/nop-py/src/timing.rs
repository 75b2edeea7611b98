//! Bindings of the core's timings behind `nop bench` (`nop_core::sim::timing`):
//! per-call wall times measured in Rust, without Python in the loop.

use std::path::PathBuf;
use std::sync::atomic::AtomicBool;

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
    let times = py.detach(|| nop_core::sim::timing::time_dynamics(&model, name, samples, inner)).py(py)?;
    Ok(PyArray1::from_vec(py, times))
}

/// Seconds per predictor evaluation at a realistic operating point (the state
/// and delay line after 1 s of the configured loop), `samples` timings.
/// Neural predictors take `model` (.onnx), `threads` and `inference` as in `simulate`.
#[pyfunction]
#[pyo3(signature = (robot, config, predictor, samples, model=None, threads=1, inference=None))]
#[allow(clippy::too_many_arguments)] // the Python signature
pub fn time_predictor<'py>(
    py: Python<'py>,
    robot: &PyRobot,
    config: &PyConfig,
    predictor: &str,
    samples: usize,
    model: Option<PathBuf>,
    threads: usize,
    inference: Option<&str>,
) -> PyResult<Bound<'py, PyArray1<f64>>> {
    let config = config.inner.clone();
    let (mut p, _) = make_predictor(py, predictor, &config, model, threads, inference)?;
    let model = robot.model.clone();
    let times = py.detach(|| nop_core::sim::timing::time_predictor(&model, &config, p.as_mut(), samples)).py(py)?;
    Ok(PyArray1::from_vec(py, times))
}

/// `time_predictor` for several predictors in one run, interleaved in `rounds`
/// rounds (each round times every predictor in turn, so that the machine's
/// load falls on all alike): `predictors` is a list of (name, model or None,
/// inference or None); returns each one's `samples` seconds, in order. One
/// ONNX Runtime thread per neural predictor.
#[pyfunction]
#[pyo3(signature = (robot, config, predictors, samples, rounds=10))]
pub fn time_predictors<'py>(
    py: Python<'py>,
    robot: &PyRobot,
    config: &PyConfig,
    predictors: Vec<(String, Option<PathBuf>, Option<String>)>,
    samples: usize,
    rounds: usize,
) -> PyResult<Vec<Bound<'py, PyArray1<f64>>>> {
    let config = config.inner.clone();
    let mut made = Vec::with_capacity(predictors.len());
    for (name, model, inference) in predictors {
        made.push(make_predictor(py, &name, &config, model, 1, inference.as_deref())?.0);
    }
    let model = robot.model.clone();
    let times = py.detach(|| nop_core::sim::timing::time_predictors(&model, &config, &mut made, samples, rounds)).py(py)?;
    Ok(times.into_iter().map(|t| PyArray1::from_vec(py, t)).collect())
}

/// Run a predictor on many (measurement, input history) pairs, one at a time
/// on this thread as the loop would: returns {"prediction" (B', 2nv),
/// "seconds" (B',) wall time of each evaluation, "dynamics_calls" (B',)
/// forward-dynamics calls of each}. `input_history` is (B·N, nv), pair b's N
/// rows oldest first. Stops early (B' < B) once `max_seconds` of evaluation
/// have been spent. Case 1 needs its reference: use `Operator` instead.
#[pyfunction]
#[pyo3(signature = (robot, config, predictor, measurement, input_history, model=None, threads=1, max_seconds=None, inference=None))]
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
    inference: Option<&str>,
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
    let (mut p, _) = make_predictor(py, predictor, &config, onnx, threads, inference)?;
    let budget = max_seconds.unwrap_or(f64::INFINITY);
    let cancel = AtomicBool::new(false);
    let out = crate::interrupt::run(
        py,
        &cancel,
        |_| Ok(()),
        || nop_core::sim::timing::predict_pairs(&model, &config, p.as_mut(), &m.values, &h.values, budget, &cancel),
    )?;
    let d = pyo3::types::PyDict::new(py);
    let done = out.seconds.len();
    d.set_item("prediction", crate::arrays::to_numpy(py, out.prediction, &[done, w])?)?;
    d.set_item("seconds", PyArray1::from_vec(py, out.seconds))?;
    d.set_item("dynamics_calls", PyArray1::from_vec(py, out.dynamics_calls))?;
    Ok(d)
}
