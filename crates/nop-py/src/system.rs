//! Bindings of the generic `System` path: the unicycle through the closed
//! loop (`simulate_system`) and dataset generation (`rollouts_system`).

use std::path::PathBuf;
use std::sync::atomic::{AtomicBool, Ordering};

use nop_core::rollouts::Store;
use nop_core::sim::predictor::registry::{self, ModelSource};
use nop_core::sim::{DelayLine, Predictor};
use nop_core::system::{run_system, System, SystemSpec, Unicycle};
use numpy::{Element, PyArray1, PyArrayMethods};
use pyo3::prelude::*;
use pyo3::types::PyDict;

use crate::convert::{from_json, seed as seed_of};
use crate::errors::IntoPyResult;
use crate::params::{PyConfig, PyRolloutOptions, PyUnicycle};
use crate::sim::PySampling;

/// The predictors of `simulate_system`, by name (the core's registry).
pub use nop_core::sim::predictor::registry::SYSTEM_PREDICTORS;

/// The predictor `name` for the unicycle; `model`: the exported operator of a
/// neural one (none is bundled for a system).
fn system_predictor(
    py: Python<'_>,
    name: &str,
    config: &nop_core::sim::SimConfig,
    model: Option<PathBuf>,
    threads: usize,
) -> PyResult<Box<dyn Predictor<Unicycle> + Send>> {
    let source = ModelSource { bundled: None, ..crate::neural::model_source(py, model, threads, None, None)? };
    Ok(py.detach(|| registry::make_predictor::<Unicycle>(name, SYSTEM_PREDICTORS, config, &source)).py(py)?.predictor)
}

/// The unicycle of a `nop.Unicycle`.
fn unicycle(params: &PyUnicycle) -> Unicycle {
    Unicycle::new(params.inner.clone())
}

/// Run one closed loop of a system (see `nop.simulate(system=...)`); returns a dict of arrays.
#[pyfunction]
#[pyo3(signature = (system, config, predictor, sampling=None, seed=None, model=None, threads=1))]
#[allow(clippy::too_many_arguments)] // the Python signature of nop.simulate(system=...)
pub fn simulate_system<'py>(
    py: Python<'py>,
    system: &PyUnicycle,
    config: &PyConfig,
    predictor: &str,
    sampling: Option<PySampling>,
    seed: Option<&Bound<'py, PyAny>>,
    model: Option<PathBuf>,
    threads: usize,
) -> PyResult<Bound<'py, PyDict>> {
    let system = unicycle(system);
    let config = config.inner.clone();
    system.validate(&config).py(py)?;
    let seed = match seed {
        Some(s) => seed_of(py, s)?,
        None => 0,
    };
    let mut p = system_predictor(py, predictor, &config, model, threads)?;
    let sampling = sampling.map(|s| s.inner).unwrap_or_else(nop_core::sim::Sampling::paper);
    let cancel = AtomicBool::new(false);
    let result = crate::interrupt::run(
        py,
        &cancel,
        |_| Ok(()),
        || {
            let mut observe = |k: usize, _: &[f64], _: &DelayLine| {
                if k.is_multiple_of(64) && cancel.load(Ordering::Relaxed) {
                    return Err(nop_core::NopError::Interrupted);
                }
                Ok(())
            };
            let spec = SystemSpec { plant: &system, model: &system, config: &config, sampling: &sampling };
            run_system(&spec, p.as_mut(), seed, 0, true, &mut observe)
        },
    )?;
    let d = crate::sim::result_dict(py, &result, config.dt)?;
    d.set_item("sampling", PySampling { inner: sampling })?;
    d.set_item("seed", seed)?;
    d.set_item("system", from_json(py, &system.describe())?)?;
    Ok(d)
}

fn shaped<'py, T: Element>(py: Python<'py>, v: Vec<T>, shape: &[usize]) -> PyResult<Bound<'py, PyAny>> {
    Ok(PyArray1::from_vec(py, v).reshape(shape.to_vec())?.into_any())
}

#[allow(clippy::too_many_arguments)]
fn generate<'py, T: Store + Element>(
    py: Python<'py>,
    system: &Unicycle,
    config: &nop_core::sim::SimConfig,
    options: &nop_core::rollouts::RolloutOptions,
    seed: u64,
    threads: Option<usize>,
    progress: Option<Bound<'py, PyAny>>,
    range: Option<std::ops::Range<usize>>,
) -> PyResult<Bound<'py, PyDict>> {
    system.validate(config).py(py)?;
    let (n, m) = (system.state_dim(), system.input_dim());
    nop_core::system::rollouts::validate(options, config, n, m).py(py)?;
    let range = range.unwrap_or(0..options.rollouts(config));
    let total = options.range_pairs(config, &range).py(py)?;
    let arrays = crate::interrupt::run_parallel(py, threads, total, progress, |cancel, done| {
        nop_core::system::rollouts::generate_range::<_, T>(system, config, options, seed, range, cancel, done)
    })?;
    let (delay, points) = (config.delay_steps(), options.horizon_steps(config) + 1);
    let d = PyDict::new(py);
    d.set_item("measurement", shaped(py, arrays.measurement, &[total, n])?)?;
    d.set_item("input_history", shaped(py, arrays.input_history, &[total, delay, m])?)?;
    d.set_item("prediction", shaped(py, arrays.prediction, &[total, n])?)?;
    d.set_item("horizon", shaped(py, arrays.horizon, &[total, points, n])?)?;
    d.set_item("reference", shaped(py, arrays.reference, &[total, points, n])?)?;
    d.set_item("time", PyArray1::from_vec(py, arrays.time))?;
    d.set_item("rollout", PyArray1::from_vec(py, arrays.rollout))?;
    d.set_item("system", from_json(py, &system.describe())?)?;
    Ok(d)
}

/// The system as datasets and model cards record it (kind, name, state and input names, parameters).
#[pyfunction]
pub fn describe_system<'py>(py: Python<'py>, system: &PyUnicycle) -> PyResult<Bound<'py, PyAny>> {
    from_json(py, &unicycle(system).describe())
}

/// Training pairs of a system (see `nop.rollouts(system=...)`): progress and Ctrl-C as `rollouts`,
/// and `rollout_range=(start, end)` as there (consecutive ranges concatenate to the whole run).
#[pyfunction]
#[pyo3(signature = (system, config, options, seed, threads=None, float32=false, progress=None, rollout_range=None))]
#[allow(clippy::too_many_arguments)]
pub fn rollouts_system<'py>(
    py: Python<'py>,
    system: &PyUnicycle,
    config: &PyConfig,
    options: &PyRolloutOptions,
    seed: &Bound<'py, PyAny>,
    threads: Option<usize>,
    float32: bool,
    progress: Option<Bound<'py, PyAny>>,
    rollout_range: Option<(usize, usize)>,
) -> PyResult<Bound<'py, PyDict>> {
    let seed = seed_of(py, seed)?;
    let system = unicycle(system);
    let range = rollout_range.map(|(start, end)| start..end);
    if float32 {
        generate::<f32>(py, &system, &config.inner, &options.inner, seed, threads, progress, range)
    } else {
        generate::<f64>(py, &system, &config.inner, &options.inner, seed, threads, progress, range)
    }
}
