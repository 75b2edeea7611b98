//! Bindings of dataset generation: parallel, with progress and Ctrl-C.

use std::sync::atomic::{AtomicBool, AtomicUsize, Ordering};
use std::time::Duration;

use nop_core::rollouts::{self as core_rollouts, RolloutOptions, Store};
use nop_core::sim::SimConfig;
use numpy::{Element, PyArray1};
use pyo3::prelude::*;
use pyo3::types::PyDict;

use crate::arrays::read_rows;
use crate::errors::{raise, IntoPyResult};
use crate::robot::PyRobot;

/// Default rollout options, as JSON.
#[pyfunction]
pub fn default_rollout_options_json() -> String {
    RolloutOptions::default().to_json()
}

fn shaped<'py, T: Element>(py: Python<'py>, v: Vec<T>, shape: &[usize]) -> PyResult<Bound<'py, PyAny>> {
    use numpy::PyArrayMethods;
    Ok(PyArray1::from_vec(py, v).reshape(shape.to_vec())?.into_any())
}

#[allow(clippy::too_many_arguments)]
fn run<'py, T: Store + Element>(
    py: Python<'py>,
    robot: &PyRobot,
    plant: Option<std::sync::Arc<nop_core::Model>>,
    config: SimConfig,
    options: RolloutOptions,
    seed: u64,
    threads: Option<usize>,
    progress: Option<Bound<'py, PyAny>>,
) -> PyResult<Bound<'py, PyDict>> {
    let model = robot.model.clone();
    config.validate(&model).py(py)?;
    options.validate(&config, model.nv()).py(py)?;
    if let Some(t) = threads {
        nop_core::sim::config::check_threads("threads", t).py(py)?;
    }
    let pool = rayon::ThreadPoolBuilder::new()
        .num_threads(threads.unwrap_or(0))
        .build()
        .map_err(|e| raise(py, "NopError", format!("cannot start the thread pool: {e}"), &[]))?;
    let (cancel, done) = (AtomicBool::new(false), AtomicUsize::new(0));
    let progress = progress.map(|p| p.unbind());
    let mut last = std::time::Instant::now();
    let tick = |py: Python<'_>| -> PyResult<()> {
        // Progress about every 50 ms; Ctrl-C every tick.
        if last.elapsed() < Duration::from_millis(50) {
            return Ok(());
        }
        last = std::time::Instant::now();
        match &progress {
            Some(cb) => cb.call1(py, (done.load(Ordering::Relaxed), options.n_pairs)).map(|_| ()),
            None => Ok(()),
        }
    };
    let arrays = crate::interrupt::run(py, &cancel, tick, || pool.install(|| core_rollouts::generate::<T>(&model, plant.as_deref(), &config, &options, seed, &cancel, &done)))?;
    if let Some(cb) = &progress {
        cb.call1(py, (options.n_pairs, options.n_pairs))?;
    }
    let (n, w, delay, points, total) = (model.nv(), 2 * model.nv(), config.delay_steps(), options.horizon_steps(&config) + 1, options.n_pairs);
    let d = PyDict::new(py);
    d.set_item("measurement", shaped(py, arrays.measurement, &[total, w])?)?;
    d.set_item("input_history", shaped(py, arrays.input_history, &[total, delay, n])?)?;
    d.set_item("prediction", shaped(py, arrays.prediction, &[total, w])?)?;
    d.set_item("horizon", shaped(py, arrays.horizon, &[total, points, w])?)?;
    d.set_item("reference", shaped(py, arrays.reference, &[total, points, 3 * n])?)?;
    d.set_item("time", PyArray1::from_vec(py, arrays.time))?;
    d.set_item("rollout", PyArray1::from_vec(py, arrays.rollout))?;
    d.set_item("config_json", config.to_json())?;
    d.set_item("options_json", options.to_json())?;
    Ok(d)
}

/// Generate training pairs (see `nop.rollouts`). `progress(done, total)` is
/// called about every 50 ms; Ctrl-C stops the workers within one pair.
#[pyfunction]
#[pyo3(signature = (robot, config_json, options_json, seed, threads=None, float32=false, progress=None, plant=None))]
pub fn rollouts<'py>(
    py: Python<'py>,
    robot: &PyRobot,
    config_json: &str,
    options_json: &str,
    seed: u64,
    threads: Option<usize>,
    float32: bool,
    progress: Option<Bound<'py, PyAny>>,
    plant: Option<PyRef<'py, PyRobot>>,
) -> PyResult<Bound<'py, PyDict>> {
    // `robot` is the model; with `plant`, the loop runs on the plant and the labels are its true futures.
    let config = SimConfig::from_json(config_json).py(py)?;
    let options = RolloutOptions::from_json(options_json).py(py)?;
    let plant = plant.map(|p| p.model.clone());
    if float32 {
        run::<f32>(py, robot, plant, config, options, seed, threads, progress)
    } else {
        run::<f64>(py, robot, plant, config, options, seed, threads, progress)
    }
}

/// Recompute both labels of one pair: returns (prediction (2nv,), horizon (H+1, 2nv)).
#[pyfunction]
pub fn label_pair<'py>(
    py: Python<'py>,
    robot: &PyRobot,
    config_json: &str,
    measurement: &Bound<'py, PyAny>,
    input_history: &Bound<'py, PyAny>,
    reference: &Bound<'py, PyAny>,
) -> PyResult<(Bound<'py, PyAny>, Bound<'py, PyAny>)> {
    let model = robot.model.clone();
    let n = model.nv();
    let config = SimConfig::from_json(config_json).py(py)?;
    let m = read_rows(py, measurement, "measurement", 2 * n)?;
    let h = read_rows(py, input_history, "input_history", n)?;
    let r = read_rows(py, reference, "reference", 3 * n)?;
    let (p0, horizon) = py.detach(|| core_rollouts::label_pair(&model, &config, &m.values, &h.values, &r.values)).py(py)?;
    let points = horizon.len() / (2 * n);
    Ok((shaped(py, p0, &[2 * n])?, shaped(py, horizon, &[points, 2 * n])?))
}
