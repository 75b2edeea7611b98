//! Thin PyO3 bindings of nop-core: convert NumPy arrays, release the GIL
//! around the work, check for Ctrl-C, map errors onto `nop.errors`.

mod adaptation;
mod args;
mod arrays;
mod compensator;
mod convert;
mod delays;
mod errors;
mod interrupt;
mod neural;
mod params;
mod robot;
mod rollouts;
mod sim;
mod system;
mod timing;
mod vec_env;

use pyo3::prelude::*;

#[pymodule]
fn _core(m: &Bound<'_, PyModule>) -> PyResult<()> {
    m.add("__version__", nop_core::VERSION)?;
    m.add("BUILD_PROFILE", nop_core::BUILD_PROFILE)?;
    errors::register(m)?;
    m.add("PREDICTORS", sim::PREDICTORS.to_vec())?;
    m.add("MAX_THREADS", nop_core::limits::MAX_THREADS)?;
    m.add_class::<robot::PyRobot>()?;
    m.add_class::<sim::PySampling>()?;
    m.add_class::<sim::PyCommandRing>()?;
    m.add_class::<compensator::PyCompensator>()?;
    m.add_class::<vec_env::PyVecEnv>()?;
    m.add_class::<params::PyConfig>()?;
    m.add_class::<params::PyRolloutOptions>()?;
    m.add_class::<params::PyUnicycle>()?;
    m.add("SYSTEM_PREDICTORS", system::SYSTEM_PREDICTORS.to_vec())?;
    m.add_class::<neural::PyModelCard>()?;
    m.add_class::<neural::PyOperator>()?;
    m.add_function(wrap_pyfunction!(neural::runtime_info, m)?)?;
    m.add_function(wrap_pyfunction!(adaptation::describe_adaptation_options, m)?)?;
    m.add_function(wrap_pyfunction!(delays::describe_delay_options, m)?)?;
    m.add_function(wrap_pyfunction!(delays::identify_delay, m)?)?;
    m.add_function(wrap_pyfunction!(adaptation::identify_log, m)?)?;
    m.add_function(wrap_pyfunction!(neural::py_library_path, m)?)?;
    m.add_function(wrap_pyfunction!(neural::bundled_model, m)?)?;
    m.add_function(wrap_pyfunction!(neural::_set_models_dir, m)?)?;
    m.add_function(wrap_pyfunction!(write_atomic, m)?)?;
    m.add_function(wrap_pyfunction!(config_error, m)?)?;
    m.add_function(wrap_pyfunction!(io_error, m)?)?;
    m.add_function(wrap_pyfunction!(shape_error, m)?)?;
    m.add_function(wrap_pyfunction!(sim::simulate, m)?)?;
    m.add_function(wrap_pyfunction!(sim::initial_state, m)?)?;
    m.add_function(wrap_pyfunction!(sim::desired_states, m)?)?;
    m.add_function(wrap_pyfunction!(rollouts::rollouts, m)?)?;
    m.add_function(wrap_pyfunction!(rollouts::label_pair, m)?)?;
    m.add_function(wrap_pyfunction!(system::simulate_system, m)?)?;
    m.add_function(wrap_pyfunction!(system::rollouts_system, m)?)?;
    m.add_function(wrap_pyfunction!(system::describe_system, m)?)?;
    m.add_function(wrap_pyfunction!(timing::time_dynamics, m)?)?;
    m.add_function(wrap_pyfunction!(timing::time_predictor, m)?)?;
    m.add_function(wrap_pyfunction!(timing::time_predictors, m)?)?;
    m.add_function(wrap_pyfunction!(timing::predict_pairs, m)?)?;
    m.add_function(wrap_pyfunction!(interrupt::_panic_in_worker, m)?)?;
    // The padding of a varying delay's input history (datasets and delay-input cards state it).
    m.add("DELAY_PADDING", nop_core::neural::card::DELAY_PADDING)?;
    Ok(())
}

/// Write `data` to `path` atomically (nop-core's writer: a temporary file in
/// the same folder, flushed, then renamed); ``NopIOError`` naming the path.
#[pyfunction]
fn write_atomic(py: Python<'_>, path: std::path::PathBuf, data: &[u8]) -> PyResult<()> {
    use errors::IntoPyResult;
    py.detach(|| nop_core::io::write_atomic(&path, data)).py(py)
}

/// A ``ConfigError`` (not raised) naming `field`, its `value` and what was `expected`,
/// worded as every other one.
#[pyfunction]
fn config_error(py: Python<'_>, field: &str, value: &Bound<'_, PyAny>, expected: &str) -> PyResult<Py<PyAny>> {
    let value = value.repr()?.to_string();
    Ok(errors::config_error(py, field, value, expected).into_value(py).into_any())
}

/// A ``NopIOError`` (not raised) on `path`, worded as every other one.
#[pyfunction]
fn io_error(py: Python<'_>, path: &Bound<'_, PyAny>, detail: &str) -> PyResult<Py<PyAny>> {
    let path = path.str()?.to_string();
    Ok(errors::to_py(py, nop_core::NopError::io(path, detail)).into_value(py).into_any())
}

/// A ``ShapeError`` (not raised) on argument `what`, worded as every other one.
#[pyfunction]
fn shape_error(py: Python<'_>, what: &str, expected: &str, got: &str) -> Py<PyAny> {
    errors::shape_error(py, what, expected.to_string(), got.to_string()).into_value(py).into_any()
}
