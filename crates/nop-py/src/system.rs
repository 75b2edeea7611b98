//! Bindings of the generic `System` path: the unicycle through the closed
//! loop (`simulate_system`) and dataset generation (`rollouts_system`).

use std::path::PathBuf;
use std::sync::atomic::{AtomicBool, AtomicUsize, Ordering};
use std::time::Duration;

use nop_core::rollouts::Store;
use nop_core::sim::{
    Case1Predictor, Case2Predictor, DelayLine, GuardedPredictor, NoPrediction, NumericalPredictor, PicardPredictor, Predictor,
    ResidualPredictor,
};
use nop_core::system::{run_system, System, SystemSpec, Unicycle};
use numpy::{Element, PyArray1, PyArrayMethods};
use pyo3::prelude::*;
use pyo3::types::PyDict;

use crate::convert::{from_json, seed as seed_of};
use crate::errors::{config_error, to_py, IntoPyResult};
use crate::neural::load_operator;
use crate::params::{PyConfig, PyRolloutOptions, PyUnicycle};
use crate::sim::PySampling;

/// The predictors of `simulate_system`, by name: the one predictor trait's,
/// but Case 1 (its operator reads a robot's joint reference; asked for, it is a
/// `ConfigError` saying so).
pub const SYSTEM_PREDICTORS: &[&str] = &["none", "numerical", "picard", "case2", "case2+guard", "residual"];

/// The predictor `name` for the unicycle; `model`: the exported operator of a neural one.
fn system_predictor(
    py: Python<'_>,
    name: &str,
    config: &nop_core::sim::SimConfig,
    model: Option<PathBuf>,
    threads: usize,
) -> PyResult<Box<dyn Predictor<Unicycle> + Send>> {
    if let Some(base) = name.strip_suffix("+guard").filter(|b| *b == "case2") {
        let inner = system_predictor(py, base, config, model, threads)?;
        return Ok(Box::new(GuardedPredictor::new(inner, config, None)));
    }
    let neural = |what: &str| match &model {
        Some(path) => load_operator(py, Some(path.clone()), None, threads, None),
        None => Err(config_error(
            py,
            "model",
            "None",
            &format!("an exported {what} model of the unicycle (.onnx with its card): none is bundled"),
        )),
    };
    Ok(match name {
        "numerical" => Box::new(NumericalPredictor::from_config(config)),
        "none" => Box::new(NoPrediction),
        "picard" => Box::new(PicardPredictor::from_config(config)),
        "case2" => Box::new(Case2Predictor::new(neural("case-2")?)),
        "residual" => Box::new(ResidualPredictor::new(neural("residual")?).py(py)?),
        // Refused by the core with the reason (a Config error naming `predictor`).
        "case1" if model.is_some() => Box::new(Case1Predictor::new(neural("case-1")?)),
        other => {
            let names: Vec<String> = SYSTEM_PREDICTORS.iter().map(|p| format!("{p:?}")).collect();
            return Err(config_error(py, "predictor", format!("{other:?}"), &format!("one of {} for a system", names.join(", "))));
        }
    })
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
    if let Some(t) = threads {
        nop_core::sim::config::check_threads("threads", t).py(py)?;
    }
    let pool = rayon::ThreadPoolBuilder::new()
        .num_threads(threads.unwrap_or(0))
        .build()
        .map_err(|e| to_py(py, nop_core::NopError::Internal { message: format!("cannot start the thread pool: {e}") }))?;
    let (cancel, done) = (AtomicBool::new(false), AtomicUsize::new(0));
    let progress = progress.map(|p| p.unbind());
    let mut last = std::time::Instant::now();
    let tick = |py: Python<'_>| -> PyResult<()> {
        if last.elapsed() < Duration::from_millis(50) {
            return Ok(());
        }
        last = std::time::Instant::now();
        match &progress {
            Some(cb) => cb.call1(py, (done.load(Ordering::Relaxed), total)).map(|_| ()),
            None => Ok(()),
        }
    };
    let arrays = crate::interrupt::run(py, &cancel, tick, || {
        pool.install(|| nop_core::system::rollouts::generate_range::<_, T>(system, config, options, seed, range, &cancel, &done))
    })?;
    if let Some(cb) = &progress {
        cb.call1(py, (total, total))?;
    }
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
