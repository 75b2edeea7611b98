//! Thin PyO3 bindings of nop-core: convert NumPy arrays, release the GIL
//! around the work, check for Ctrl-C, map errors onto `nop.errors`.

mod arrays;
mod errors;
mod robot;

use pyo3::prelude::*;

#[pymodule]
fn _core(m: &Bound<'_, PyModule>) -> PyResult<()> {
    m.add("__version__", nop_core::VERSION)?;
    m.add_class::<robot::PyRobot>()?;
    Ok(())
}
