//! Online adaptation's options and trace across the boundary (the core owns both).

use nop_core::params::Params;
use nop_core::sim::simulate::AdaptationTrace;
use nop_core::sim::AdaptationOptions;
use numpy::PyArray1;
use pyo3::prelude::*;
use pyo3::types::{PyBool, PyDict};

use crate::arrays::to_numpy;
use crate::convert::dict_to_map;
use crate::errors::{config_error, IntoPyResult};

/// `adapt=`: None or False (no adaptation), True (the defaults) or a dict of
/// ``AdaptationOptions`` fields (checked by the core, naming the field).
pub fn options_from(py: Python<'_>, adapt: Option<&Bound<'_, PyAny>>) -> PyResult<Option<AdaptationOptions>> {
    let Some(obj) = adapt else { return Ok(None) };
    if obj.is_none() {
        return Ok(None);
    }
    if let Ok(b) = obj.cast::<PyBool>() {
        return Ok(b.is_true().then(AdaptationOptions::default));
    }
    if let Ok(d) = obj.cast::<PyDict>() {
        let options = AdaptationOptions::from_map(&dict_to_map(py, d, Some("adapt"))?).py(py)?;
        options.validate().py(py)?;
        return Ok(Some(options));
    }
    Err(config_error(py, "adapt", obj.repr()?, "None, True or a dict of adaptation options (nop.describe_adaptation_options())"))
}

/// The trace as a dict: names, nominal, t, estimates (S × P), standard_errors, counts, options.
pub fn trace_dict<'py>(py: Python<'py>, trace: &AdaptationTrace) -> PyResult<Bound<'py, PyDict>> {
    let d = PyDict::new(py);
    let p = trace.names.len();
    d.set_item("names", trace.names.clone())?;
    d.set_item("nominal", PyArray1::from_slice(py, &trace.nominal))?;
    d.set_item("t", PyArray1::from_slice(py, &trace.t))?;
    d.set_item("estimates", to_numpy(py, trace.estimates.clone(), &[trace.t.len(), p])?)?;
    d.set_item("standard_errors", PyArray1::from_slice(py, &trace.standard_errors))?;
    d.set_item("updates", trace.stats.updates)?;
    d.set_item("rejected", trace.stats.rejected)?;
    d.set_item("projected", trace.stats.projected)?;
    d.set_item("skipped", trace.stats.skipped)?;
    let options: serde_json::Value =
        serde_json::from_str(&trace.options).map_err(|e| pyo3::exceptions::PyValueError::new_err(e.to_string()))?;
    d.set_item("options", crate::convert::from_json(py, &options)?)?;
    Ok(d)
}

/// Every adaptation option with its unit, default and meaning.
#[pyfunction]
pub fn describe_adaptation_options() -> String {
    AdaptationOptions::describe()
}
