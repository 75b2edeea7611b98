//! Bindings of dataset generation: parallel, with progress and Ctrl-C.

use nop_core::rollouts::{self as core_rollouts, RolloutOptions, Store};
use nop_core::sim::SimConfig;
use numpy::{Element, PyArray1};
use pyo3::prelude::*;
use pyo3::types::PyDict;

use crate::args::{Arg, Threads};
use crate::arrays::read_rows;
use crate::errors::IntoPyResult;
use crate::params::{PyConfig, PyRolloutOptions};
use crate::robot::PyRobot;

fn shaped<'py, T: Element>(py: Python<'py>, v: Vec<T>, shape: &[usize]) -> PyResult<Bound<'py, PyAny>> {
    use numpy::PyArrayMethods;
    Ok(PyArray1::from_vec(py, v).reshape(shape.to_vec())?.into_any())
}

/// What one `rollouts` call runs: the model, the optional plant, the parameters.
struct Job<'a> {
    model: &'a std::sync::Arc<nop_core::Model>,
    plant: Option<std::sync::Arc<nop_core::Model>>,
    config: &'a SimConfig,
    options: &'a RolloutOptions,
    seed: u64,
    threads: Option<usize>,
    /// Rollouts `start..end` of the run; `None`: all of them.
    range: Option<std::ops::Range<usize>>,
}

fn run<'py, T: Store + Element>(py: Python<'py>, job: Job<'_>, progress: Option<Bound<'py, PyAny>>) -> PyResult<Bound<'py, PyDict>> {
    let Job { model, plant, config, options, seed, threads, range } = job;
    // Checked here too: the rollout range is sized from them before any work.
    config.validate(model).py(py)?;
    options.validate(config, model.nv()).py(py)?;
    let range = range.unwrap_or(0..options.rollouts(config));
    let total = options.range_pairs(config, &range).py(py)?;
    let arrays = crate::interrupt::run_parallel(py, threads, total, progress, |cancel, done| {
        core_rollouts::generate_range::<T>(model, plant.as_deref(), config, options, seed, range, cancel, done)
    })?;
    let (n, w, delay, points) = (model.nv(), 2 * model.nv(), config.max_delay_steps(), options.horizon_steps(config) + 1);
    let d = PyDict::new(py);
    d.set_item("measurement", shaped(py, arrays.measurement, &[total, w])?)?;
    d.set_item("input_history", shaped(py, arrays.input_history, &[total, delay, n])?)?;
    d.set_item("prediction", shaped(py, arrays.prediction, &[total, w])?)?;
    d.set_item("horizon", shaped(py, arrays.horizon, &[total, points, w])?)?;
    d.set_item("reference", shaped(py, arrays.reference, &[total, points, 3 * n])?)?;
    d.set_item("time", PyArray1::from_vec(py, arrays.time))?;
    // The horizon of each pair: only a varying delay's pairs carry it (a constant delay's files stay as they were).
    if !config.delay_variation.is_constant() {
        d.set_item("delay", PyArray1::from_vec(py, arrays.delay))?;
    }
    d.set_item("rollout", PyArray1::from_vec(py, arrays.rollout))?;
    Ok(d)
}

/// Generate training pairs (see `nop.rollouts`). `progress(done, total)` is
/// called about every 50 ms; Ctrl-C stops the workers within one pair.
/// `rollout_range=(start, end)` generates rollouts `start..end` of the run
/// only: consecutive ranges concatenate to the whole run bit for bit.
#[pyfunction]
#[pyo3(signature = (robot, config, options, seed, threads=None, float32=false, progress=None, plant=None, rollout_range=None))]
#[allow(clippy::too_many_arguments)] // the Python signature of nop.rollouts' core
pub fn rollouts<'py>(
    py: Python<'py>,
    robot: Arg<'py, PyRobot>,
    config: Arg<'py, PyConfig>,
    options: &PyRolloutOptions,
    seed: &Bound<'py, PyAny>,
    threads: Option<Threads>,
    float32: bool,
    progress: Option<Bound<'py, PyAny>>,
    plant: Option<PyRef<'py, PyRobot>>,
    rollout_range: Option<(usize, usize)>,
) -> PyResult<Bound<'py, PyDict>> {
    // `robot` is the model; with `plant`, the loop runs on the plant and the labels are its true futures.
    let seed = crate::convert::seed(py, seed)?;
    let job = Job {
        model: &robot.model,
        plant: plant.map(|p| p.model.clone()),
        config: &config.inner,
        options: &options.inner,
        seed,
        threads: threads.map(|t| t.0),
        range: rollout_range.map(|(start, end)| start..end),
    };
    if float32 {
        run::<f32>(py, job, progress)
    } else {
        run::<f64>(py, job, progress)
    }
}

/// Recompute both labels of one pair: returns (prediction (2nv,), horizon (H+1, 2nv)).
#[pyfunction]
pub fn label_pair<'py>(
    py: Python<'py>,
    robot: &PyRobot,
    config: &PyConfig,
    measurement: &Bound<'py, PyAny>,
    input_history: &Bound<'py, PyAny>,
    reference: &Bound<'py, PyAny>,
) -> PyResult<(Bound<'py, PyAny>, Bound<'py, PyAny>)> {
    let model = robot.model.clone();
    let n = model.nv();
    let config = config.inner.clone();
    config.validate(&model).py(py)?;
    let m = read_rows(py, measurement, "measurement", 2 * n)?;
    let h = read_rows(py, input_history, "input_history", n)?;
    let r = read_rows(py, reference, "reference", 3 * n)?;
    let (p0, horizon) = py.detach(|| core_rollouts::label_pair(&model, &config, &m.values, &h.values, &r.values)).py(py)?;
    let points = horizon.len() / (2 * n);
    Ok((shaped(py, p0, &[2 * n])?, shaped(py, horizon, &[points, 2 * n])?))
}
