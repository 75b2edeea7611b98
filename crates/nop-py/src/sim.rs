//! Bindings of the closed loop: `Sampling`, config validation, `simulate`.

use nop_core::neural::OnnxOperator;
use nop_core::sim::{self, Case1Predictor, Case2Predictor, NoPrediction, NumericalPredictor, PicardPredictor, Predictor, Reference, SimConfig};
use numpy::PyArray1;
use pyo3::prelude::*;
use pyo3::types::PyDict;

use crate::arrays::{read_rows, to_numpy};
use crate::errors::{raise, IntoPyResult};
use crate::neural::NeuralSpec;
use crate::robot::PyRobot;

/// When measurements arrive (the first one always at t = 0).
#[pyclass(name = "Sampling", module = "nop._core", frozen)]
#[derive(Clone)]
pub struct PySampling {
    pub inner: sim::Sampling,
}

fn check(py: Python<'_>, s: sim::Sampling) -> PyResult<PySampling> {
    // Grid checks need dt; check the rest now with a fine grid.
    s.validate(1e-9).py(py)?;
    Ok(PySampling { inner: s })
}

#[pymethods]
impl PySampling {
    /// A measurement every `h` seconds.
    #[staticmethod]
    fn uniform(py: Python<'_>, h: f64) -> PyResult<Self> {
        check(py, sim::Sampling::Uniform { h })
    }

    /// Gaps drawn uniformly among the whole steps in [h_min, h_max] seconds.
    #[staticmethod]
    fn bounded(py: Python<'_>, h_min: f64, h_max: f64) -> PyResult<Self> {
        check(py, sim::Sampling::Bounded { h_min, h_max })
    }

    /// `base`, with each scheduled measurement after t = 0 lost with probability `p`.
    #[staticmethod]
    fn dropout(py: Python<'_>, base: &PySampling, p: f64) -> PyResult<Self> {
        check(py, sim::Sampling::Dropout { base: Box::new(base.inner.clone()), p })
    }

    /// Measurements at explicit times, seconds (t = 0 is always added).
    #[staticmethod]
    fn at(py: Python<'_>, times: Vec<f64>) -> PyResult<Self> {
        check(py, sim::Sampling::At { times })
    }

    /// The schedule as JSON (recorded in results).
    fn to_json(&self) -> String {
        serde_json::to_string(&self.inner).expect("serialisable")
    }

    fn __repr__(&self) -> String {
        match &self.inner {
            sim::Sampling::Uniform { h } => format!("Sampling.uniform({h})"),
            sim::Sampling::Bounded { h_min, h_max } => format!("Sampling.bounded({h_min}, {h_max})"),
            sim::Sampling::Dropout { base, p } => format!("Sampling.dropout({}, {p})", PySampling { inner: (**base).clone() }.__repr__()),
            sim::Sampling::At { times } => format!("Sampling.at({} times)", times.len()),
        }
    }

    fn __eq__(&self, other: &PySampling) -> bool {
        self.inner == other.inner
    }
}

/// The default configuration, as JSON.
#[pyfunction]
pub fn default_config_json() -> String {
    SimConfig::default().to_json()
}

/// Parse and validate a configuration (JSON) for a robot; returns it normalised.
#[pyfunction]
pub fn validate_config(py: Python<'_>, robot: &PyRobot, config_json: &str) -> PyResult<String> {
    let config = SimConfig::from_json(config_json).py(py)?;
    config.validate(&robot.model).py(py)?;
    Ok(config.to_json())
}

pub fn make_predictor(py: Python<'_>, name: &str, config: &SimConfig, neural: &NeuralSpec) -> PyResult<Box<dyn Predictor + Send>> {
    let operator = |py: Python<'_>| -> PyResult<OnnxOperator> {
        let Some(model) = neural.model.clone() else {
            return Err(raise(py, "ConfigError", format!("predictor = {name:?} needs model= (an exported .onnx file)"), &[("field", "model".into_pyobject(py)?.into_any().unbind())]));
        };
        let options = neural.options(model);
        py.detach(|| OnnxOperator::load(&options)).py(py)
    };
    Ok(match name {
        "case1" => Box::new(Case1Predictor::new(operator(py)?)),
        "case2" => Box::new(Case2Predictor::new(operator(py)?)),
        "none" => Box::new(NoPrediction),
        "numerical" => Box::new(NumericalPredictor::from_config(config)),
        "picard" => Box::new(PicardPredictor::from_config(config)),
        other => {
            return Err(raise(
                py,
                "ConfigError",
                format!("predictor = {other:?}: expected one of \"none\", \"numerical\", \"picard\", \"case1\", \"case2\""),
                &[("field", "predictor".into_pyobject(py)?.into_any().unbind())],
            ))
        }
    })
}

/// Run one closed loop; returns a dict of arrays (see `nop.simulate`).
#[pyfunction]
#[pyo3(signature = (robot, config_json, predictor, sampling, seed, reference=None, onnx=None, threads=1, library=None, model_robot=None))]
#[allow(clippy::too_many_arguments)]
pub fn simulate<'py>(
    py: Python<'py>,
    robot: &PyRobot,
    config_json: &str,
    predictor: &str,
    sampling: &PySampling,
    seed: u64,
    reference: Option<(Bound<'py, PyAny>, Bound<'py, PyAny>, Bound<'py, PyAny>)>,
    onnx: Option<String>,
    threads: usize,
    library: Option<String>,
    model_robot: Option<PyRef<'py, PyRobot>>,
) -> PyResult<Bound<'py, PyDict>> {
    // `robot` is the plant; the controller and predictors use `model_robot` when given.
    let plant = robot.model.clone();
    let model = model_robot.map(|m| m.model.clone()).unwrap_or_else(|| plant.clone());
    let config = SimConfig::from_json(config_json).py(py)?;
    config.validate(&model).py(py)?;
    nop_core::sim::config::check_threads("threads", threads).py(py)?;
    let n = model.nv();
    let mut p = make_predictor(py, predictor, &config, &NeuralSpec { model: onnx, threads, library })?;
    let reference = match reference {
        None => Reference::from_config(&config, &model),
        Some((q, v, a)) => {
            let (q, v, a) = (read_rows(py, &q, "reference q", n)?, read_rows(py, &v, "reference v", n)?, read_rows(py, &a, "reference a", n)?);
            // The controller reads the reference up to t + D (+ h for Case 1's horizon).
            let needed = config.steps() + config.delay_steps() + p.reference_lookahead_steps();
            for (what, rows) in [("reference q", &q), ("reference v", &v), ("reference a", &a)] {
                if !rows.batched || rows.rows < needed {
                    let got = if rows.batched { format!("{} rows", rows.rows) } else { "one vector".to_string() };
                    return Err(raise(
                        py,
                        "ShapeError",
                        format!("{what} has {got}; expected ({needed}, {n}): one row per step dt covering [0, duration + delay) s"),
                        &[("what", what.into_pyobject(py)?.into_any().unbind())],
                    ));
                }
            }
            Reference::table(config.dt, q.values, v.values, a.values, n).py(py)?
        }
    };
    let sampling = sampling.inner.clone();
    let cancel = std::sync::atomic::AtomicBool::new(false);
    let result = crate::interrupt::run(py, &cancel, |_| Ok(()), || {
        // Ctrl-C: the loop stops at the next check.
        let mut observe = |k: usize, _: &[f64], _: &sim::DelayLine| {
            if k % 64 == 0 && cancel.load(std::sync::atomic::Ordering::Relaxed) {
                return Err(nop_core::NopError::Interrupted);
            }
            Ok(())
        };
        let spec = sim::simulate::LoopSpec { plant: &plant, model: &model, config: &config, sampling: &sampling, reference: &reference };
        sim::simulate::run_loop(&spec, p.as_mut(), seed, 0, true, &mut observe)
    })?;
    result_dict(py, &result, &config)
}

pub fn result_dict<'py>(py: Python<'py>, r: &sim::SimResult, config: &SimConfig) -> PyResult<Bound<'py, PyDict>> {
    let (k, n) = (r.t.len(), r.nv);
    let d = PyDict::new(py);
    d.set_item("t", PyArray1::from_slice(py, &r.t))?;
    d.set_item("x", to_numpy(py, r.x.clone(), &[k, 2 * n])?)?;
    d.set_item("x_meas", to_numpy(py, r.x_meas.clone(), &[k, 2 * n])?)?;
    d.set_item("z", to_numpy(py, r.z.clone(), &[k, 2 * n])?)?;
    d.set_item("x_des", to_numpy(py, r.x_des.clone(), &[k, 2 * n])?)?;
    d.set_item("u_cmd", to_numpy(py, r.u_cmd.clone(), &[k, n])?)?;
    d.set_item("u_applied", to_numpy(py, r.u_applied.clone(), &[k, n])?)?;
    let times = |steps: &[usize]| steps.iter().map(|&s| s as f64 * config.dt).collect::<Vec<f64>>();
    d.set_item("sample_times", PyArray1::from_vec(py, times(&r.schedule.sample_steps)))?;
    d.set_item("dropped_times", PyArray1::from_vec(py, times(&r.schedule.dropped_steps)))?;
    d.set_item("predictor_seconds", PyArray1::from_slice(py, &r.predictor_seconds))?;
    d.set_item("tracking_error", PyArray1::from_vec(py, r.tracking_error()))?;
    d.set_item("position_prediction_error", PyArray1::from_vec(py, r.position_prediction_error()))?;
    d.set_item("state_prediction_error", PyArray1::from_vec(py, r.state_prediction_error()))?;
    d.set_item("predictor", &r.predictor)?;
    d.set_item("notes", r.notes.clone())?;
    d.set_item("delay_steps", r.delay_steps)?;
    Ok(d)
}
