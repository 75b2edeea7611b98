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
    d.set_item("inflated", trace.stats.inflated)?;
    d.set_item("innovation_nis", trace.stats.innovation_nis)?;
    d.set_item("innovation_dims", trace.stats.innovation_dims)?;
    d.set_item("options", crate::convert::to_py(py, &trace.options)?)?;
    Ok(d)
}

/// Every adaptation option with its unit, default and meaning.
#[pyfunction]
pub fn describe_adaptation_options() -> String {
    AdaptationOptions::describe()
}

/// Offline identification from a log (see ``nop.identify.identify_log``): measurements
/// (S, 2nv) taken at `sample_times` (S, s), the inputs the plant received at every tick
/// (K, nv); `adapt`: what to estimate (the options of online adaptation).
#[pyfunction]
#[pyo3(signature = (robot, config, sample_times, measurements, applied, adapt=None, max_prior_fraction=None, momentum_window=None))]
#[allow(clippy::too_many_arguments)] // the Python signature
pub fn identify_log<'py>(
    py: Python<'py>,
    robot: &crate::robot::PyRobot,
    config: &crate::params::PyConfig,
    sample_times: Vec<f64>,
    measurements: &Bound<'py, PyAny>,
    applied: &Bound<'py, PyAny>,
    adapt: Option<Bound<'py, PyAny>>,
    max_prior_fraction: Option<f64>,
    momentum_window: Option<f64>,
) -> PyResult<Bound<'py, PyDict>> {
    let model = &robot.model;
    let nv = model.nv();
    if let Some(dict) = adapt.as_ref().and_then(|a| a.cast::<PyDict>().ok()) {
        if dict.contains("momentum_window")? {
            return Err(config_error(
                py,
                "adapt.momentum_window",
                dict.get_item("momentum_window")?.map_or("None".to_string(), |v| v.to_string()),
                "no momentum_window in adapt for identification: pass identify_log(..., momentum_window=...)",
            ));
        }
    }
    let window = momentum_window.unwrap_or(nop_core::sim::identify::DEFAULT_IDENTIFY_MOMENTUM_WINDOW);
    let options = match &adapt {
        None => AdaptationOptions::default(),
        Some(_) => options_from(py, adapt.as_ref())?.unwrap_or_default(),
    };
    let dt = config.inner.dt;
    let ticks = sample_ticks(py, &sample_times, dt)?;
    let m = crate::arrays::read_rows(py, measurements, "measurements", 2 * nv)?;
    let u = crate::arrays::read_rows(py, applied, "applied", nv)?;
    let fraction = max_prior_fraction.unwrap_or(nop_core::sim::identify::DEFAULT_MAX_PRIOR_FRACTION);
    let config = config.inner.clone();
    let found =
        py.detach(|| nop_core::sim::identify_log(model, &config, &options, &ticks, &m.values, &u.values, fraction, window)).py(py)?;
    let d = PyDict::new(py);
    d.set_item("robot", crate::robot::PyRobot { model: std::sync::Arc::new(found.model) })?;
    d.set_item("names", found.names)?;
    d.set_item("nominal", PyArray1::from_vec(py, found.nominal))?;
    d.set_item("estimate", PyArray1::from_vec(py, found.estimate))?;
    d.set_item("standard_errors", PyArray1::from_vec(py, found.standard_errors))?;
    d.set_item("prior_fraction", PyArray1::from_vec(py, found.prior_fraction))?;
    d.set_item("condition", found.condition)?;
    d.set_item("updates", found.stats.updates)?;
    d.set_item("skipped", found.stats.skipped)?;
    d.set_item("inflated", found.stats.inflated)?;
    d.set_item("variance_factor", found.variance_factor)?;
    d.set_item("options", crate::convert::to_py(py, &options)?)?;
    Ok(d)
}

/// A log's sample times (s) as ticks of `dt`; a time that is not finite and ≥ 0 is a
/// `ConfigError` naming `sample_times[i]` (identification's and the delay's logs alike).
pub fn sample_ticks(py: Python<'_>, sample_times: &[f64], dt: f64) -> PyResult<Vec<usize>> {
    sample_times
        .iter()
        .enumerate()
        .map(|(i, &t)| {
            if t.is_finite() && t >= 0.0 {
                Ok((t / dt).round() as usize)
            } else {
                Err(config_error(py, &format!("sample_times[{i}]"), t, "a finite time ≥ 0 s"))
            }
        })
        .collect()
}
