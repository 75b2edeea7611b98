//! The delay's estimation options, the plant's own delay and the estimate's
//! trace across the boundary (the core owns all three and checks them).

use nop_core::params::Params;
use nop_core::sim::simulate::DelayTrace;
use nop_core::sim::{DelayEstimateOptions, PlantDelay};
use numpy::PyArray1;
use pyo3::prelude::*;
use pyo3::types::PyDict;

use crate::arrays::to_numpy;
use crate::convert::dict_to_map;
use crate::errors::{config_error, IntoPyResult};

/// `delay_range=(lo, hi)`, `per_input=` and `delay_options=` (a dict of
/// ``DelayEstimateOptions`` fields) as the core's options; None without a range.
pub fn estimate_options(
    py: Python<'_>,
    delay_range: Option<&Bound<'_, PyAny>>,
    per_input: bool,
    delay_options: Option<&Bound<'_, PyAny>>,
) -> PyResult<Option<DelayEstimateOptions>> {
    let range = match delay_range {
        Some(r) if !r.is_none() => Some(r),
        _ => None,
    };
    let Some(range) = range else {
        if per_input {
            return Err(config_error(
                py,
                "per_input",
                "True",
                "a delay_range=(lo, hi) to estimate the delays in (per_input estimates one per input)",
            ));
        }
        if delay_options.is_some_and(|o| !o.is_none()) {
            return Err(config_error(py, "delay_options", "given", "a delay_range=(lo, hi): the options are the estimation's"));
        }
        return Ok(None);
    };
    let (lo, hi): (f64, f64) = range.extract().map_err(|_| {
        config_error(py, "delay_range", range.repr().map(|r| r.to_string()).unwrap_or_default(), "a pair (lo, hi) of delays in seconds")
    })?;
    let mut options = match delay_options {
        Some(d) if !d.is_none() => {
            let d = d.cast::<PyDict>().map_err(|_| {
                config_error(
                    py,
                    "delay_options",
                    d.repr().map(|r| r.to_string()).unwrap_or_default(),
                    "a dict of nop.describe_delay_options()' fields",
                )
            })?;
            DelayEstimateOptions::from_map(&dict_to_map(py, d, Some("delay_options"))?).py(py)?
        }
        _ => DelayEstimateOptions::default(),
    };
    options.min_delay = lo;
    options.max_delay = hi;
    options.per_input = per_input;
    Ok(Some(options))
}

/// `plant_delay=`: a delay (s), one per input, a trace as an (S, 2) array of
/// (t, D(t)) rows, or a dict {"times": ..., "delays": ...}; None: the told delay.
pub fn plant_delay(py: Python<'_>, obj: Option<&Bound<'_, PyAny>>) -> PyResult<Option<PlantDelay>> {
    let Some(obj) = obj else { return Ok(None) };
    if obj.is_none() {
        return Ok(None);
    }
    let what = match obj.getattr("shape") {
        Ok(shape) => format!("{} of shape {}", obj.get_type().name()?, shape.repr()?),
        Err(_) => obj.repr()?.to_string().chars().take(80).collect(),
    };
    let bad = || {
        config_error(
            py,
            "plant_delay",
            &what,
            "a delay in seconds, one per input, an (S, 2) array of (t, D) rows or {\"times\": [...], \"delays\": [...]}",
        )
    };
    if let Ok(d) = obj.extract::<f64>() {
        return Ok(Some(PlantDelay::constant(d)));
    }
    if let Ok(d) = obj.cast::<PyDict>() {
        let times: Vec<f64> = d.get_item("times")?.ok_or_else(bad)?.extract().map_err(|_| bad())?;
        let delays: Vec<f64> = d.get_item("delays")?.ok_or_else(bad)?.extract().map_err(|_| bad())?;
        return Ok(Some(PlantDelay::Trace { times, delays }));
    }
    // A list (or array) of numbers is one delay per input; of pairs, a trace.
    let list = match obj.call_method0("tolist") {
        Ok(l) => l,
        Err(_) => obj.clone(),
    };
    if let Ok(delays) = list.extract::<Vec<f64>>() {
        return Ok(Some(PlantDelay::Constant { delays }));
    }
    if let Ok(rows) = list.extract::<Vec<Vec<f64>>>() {
        if rows.iter().all(|r| r.len() == 2) {
            let (times, delays) = rows.into_iter().map(|r| (r[0], r[1])).unzip();
            return Ok(Some(PlantDelay::Trace { times, delays }));
        }
    }
    Err(bad())
}

/// The trace as a dict: t (S), estimates and standard_errors (S × G), truth, counts, options.
pub fn trace_dict<'py>(py: Python<'py>, trace: &DelayTrace) -> PyResult<Bound<'py, PyDict>> {
    let d = PyDict::new(py);
    let (s, g) = (trace.t.len(), trace.groups);
    d.set_item("t", PyArray1::from_slice(py, &trace.t))?;
    d.set_item("estimates", to_numpy(py, trace.estimates.clone(), &[s, g])?)?;
    d.set_item("standard_errors", to_numpy(py, trace.standard_errors.clone(), &[s, g])?)?;
    d.set_item("truth", to_numpy(py, trace.truth.clone(), &[s, g])?)?;
    d.set_item("updates", trace.stats.updates)?;
    d.set_item("skipped", trace.stats.skipped)?;
    d.set_item("changes", trace.stats.changes)?;
    d.set_item("restarts", trace.stats.restarts)?;
    d.set_item("options", crate::convert::to_py(py, &trace.options)?)?;
    Ok(d)
}

/// Every option of the delay's estimation with its unit, default and meaning.
#[pyfunction]
pub fn describe_delay_options() -> String {
    DelayEstimateOptions::describe()
}

/// Offline: the input delay of a log (see ``nop.identify.identify_delay``).
#[pyfunction]
#[pyo3(signature = (robot, config, sample_times, measurements, commanded, delay_range, per_input=false, delay_options=None, initial=None))]
#[allow(clippy::too_many_arguments)] // the Python signature
pub fn identify_delay<'py>(
    py: Python<'py>,
    robot: &crate::robot::PyRobot,
    config: &crate::params::PyConfig,
    sample_times: Vec<f64>,
    measurements: &Bound<'py, PyAny>,
    commanded: &Bound<'py, PyAny>,
    delay_range: &Bound<'py, PyAny>,
    per_input: bool,
    delay_options: Option<Bound<'py, PyAny>>,
    initial: Option<Vec<f64>>,
) -> PyResult<Bound<'py, PyDict>> {
    let model = &robot.model;
    let nv = model.nv();
    let options = estimate_options(py, Some(delay_range), per_input, delay_options.as_ref())?.expect("a range was given");
    let dt = config.inner.dt;
    let ticks = crate::adaptation::sample_ticks(py, &sample_times, dt)?;
    let m = crate::arrays::read_rows(py, measurements, "measurements", 2 * nv)?;
    let u = crate::arrays::read_rows(py, commanded, "commanded", nv)?;
    let config = config.inner.clone();
    let found =
        py.detach(|| nop_core::sim::identify_delay(model, &config, &options, &ticks, &m.values, &u.values, initial.as_deref())).py(py)?;
    let d = PyDict::new(py);
    d.set_item("delays", PyArray1::from_vec(py, found.delays))?;
    d.set_item("standard_errors", PyArray1::from_vec(py, found.standard_errors))?;
    d.set_item("intervals", found.intervals)?;
    d.set_item("options", crate::convert::to_py(py, &options)?)?;
    Ok(d)
}
