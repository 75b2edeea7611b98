//! Thin PyO3 bindings of nop-core: convert NumPy arrays, release the GIL
//! around the work, check for Ctrl-C, map errors onto `nop.errors`.

mod arrays;
mod errors;
mod interrupt;
mod neural;
mod robot;
mod rollouts;
mod sim;
mod timing;

use pyo3::prelude::*;

#[pymodule]
fn _core(m: &Bound<'_, PyModule>) -> PyResult<()> {
    m.add("__version__", nop_core::VERSION)?;
    m.add_class::<robot::PyRobot>()?;
    m.add_class::<sim::PySampling>()?;
    m.add_class::<neural::PyOperator>()?;
    m.add_function(wrap_pyfunction!(neural::runtime_info, m)?)?;
    m.add_function(wrap_pyfunction!(sim::default_config_json, m)?)?;
    m.add_function(wrap_pyfunction!(sim::validate_config, m)?)?;
    m.add_function(wrap_pyfunction!(sim::simulate, m)?)?;
    m.add_function(wrap_pyfunction!(rollouts::rollouts, m)?)?;
    m.add_function(wrap_pyfunction!(rollouts::label_pair, m)?)?;
    m.add_function(wrap_pyfunction!(rollouts::default_rollout_options_json, m)?)?;
    m.add_function(wrap_pyfunction!(timing::time_dynamics, m)?)?;
    m.add_function(wrap_pyfunction!(timing::time_predictor, m)?)?;
    m.add_function(wrap_pyfunction!(timing::predict_pairs, m)?)?;
    m.add_function(wrap_pyfunction!(interrupt::_panic_in_worker, m)?)?;
    Ok(())
}
