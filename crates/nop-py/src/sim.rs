//! Bindings of the closed loop: `Sampling`, config validation, `simulate`.

use std::path::PathBuf;

use nop_core::neural::ModelCard;
use nop_core::sim::predictor::registry;
use nop_core::sim::{self, Predictor, Reference, SimConfig};
use numpy::PyArray1;
use pyo3::prelude::*;
use pyo3::types::PyDict;

use crate::args::{Arg, Threads, H};
use crate::arrays::{read_rows, to_numpy};
use crate::convert::seed as seed_of;
use crate::errors::{config_error, shape_error, IntoPyResult};
use crate::params::PyConfig;
use crate::robot::PyRobot;

/// Step indices as NumPy int64.
type Steps<'py> = Bound<'py, PyArray1<i64>>;

/// When measurements arrive (the first one always at t = 0).
#[pyclass(name = "Sampling", module = "nop", frozen, from_py_object)]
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
    fn uniform(py: Python<'_>, h: H) -> PyResult<Self> {
        let h = h.0;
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

    /// The paper's schedule: gaps drawn among the whole steps in [0.02, 0.1] s
    /// (the default of ``simulate``).
    #[staticmethod]
    fn paper() -> Self {
        PySampling { inner: sim::Sampling::paper() }
    }

    /// The measurement steps of a run of `steps` steps of `dt` seconds, as
    /// ``nop.simulate`` draws them for `seed` (rollout `index`): (sample
    /// steps, dropped steps), int64 arrays. For plants outside nop that want
    /// nop's schedules (sample k is taken at k·dt).
    #[pyo3(signature = (dt, steps, seed=None, index=0))]
    fn draw<'py>(
        &self,
        py: Python<'py>,
        dt: f64,
        steps: usize,
        seed: Option<&Bound<'py, PyAny>>,
        index: u64,
    ) -> PyResult<(Steps<'py>, Steps<'py>)> {
        let seed = match seed {
            Some(s) => seed_of(py, s)?,
            None => 0,
        };
        let mut rng = nop_core::sim::rng::stream_rng(seed, index, nop_core::sim::rng::Stream::Sampling);
        let schedule = self.inner.draw(dt, steps, &mut rng).py(py)?;
        let ints = |v: &[usize]| PyArray1::from_vec(py, v.iter().map(|&k| k as i64).collect());
        Ok((ints(&schedule.sample_steps), ints(&schedule.dropped_steps)))
    }

    /// The schedule as a dict (recorded in results).
    fn to_dict<'py>(&self, py: Python<'py>) -> PyResult<Bound<'py, PyAny>> {
        let value = serde_json::to_value(&self.inner).map_err(|e| crate::errors::raise(py, "NopError", e.to_string(), &[]))?;
        crate::convert::from_json(py, &value)
    }

    /// The schedule as JSON (recorded in results).
    fn to_json(&self) -> PyResult<String> {
        serde_json::to_string(&self.inner).map_err(|e| pyo3::exceptions::PyValueError::new_err(e.to_string()))
    }

    /// From a dict as ``to_dict`` writes it.
    #[staticmethod]
    fn from_dict(py: Python<'_>, values: &Bound<'_, PyDict>) -> PyResult<Self> {
        let value = serde_json::Value::Object(crate::convert::dict_to_map(py, values, Some("sampling"))?);
        let inner: sim::Sampling =
            serde_json::from_value(value).map_err(|e| config_error(py, "sampling", e, "a schedule as Sampling.to_dict() writes it"))?;
        check(py, inner)
    }

    fn __reduce__<'py>(&self, py: Python<'py>) -> PyResult<(Bound<'py, PyAny>, (Bound<'py, PyAny>,))> {
        Ok((py.get_type::<PySampling>().getattr("from_dict")?, (self.to_dict(py)?,)))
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

/// The predictors `simulate` runs, by name (the core's registry).
pub use nop_core::sim::predictor::registry::PREDICTORS;

/// A predictor by name from the core's registry; `model` (default the bundled
/// one) for "case1", "case2" (and their "+guard" forms) and "residual".
/// Returns it with the neural model's card.
pub fn make_predictor(
    py: Python<'_>,
    name: &str,
    config: &SimConfig,
    model: Option<PathBuf>,
    threads: usize,
    inference: Option<&str>,
) -> PyResult<(Box<dyn Predictor + Send>, Option<ModelCard>)> {
    let source = crate::neural::model_source(py, model, threads, None, inference)?;
    let made = py.detach(|| registry::make_predictor(name, PREDICTORS, config, &source)).py(py)?;
    Ok((made.predictor, made.card))
}

/// The reference table from (q, v, a) arrays: one row per step, enough rows for the loop.
pub fn reference_table(
    py: Python<'_>,
    config: &SimConfig,
    nv: usize,
    lookahead: usize,
    arrays: (Bound<'_, PyAny>, Bound<'_, PyAny>, Bound<'_, PyAny>),
) -> PyResult<Reference> {
    let (q, v, a) = arrays;
    let (q, v, a) = (read_rows(py, &q, "reference q", nv)?, read_rows(py, &v, "reference v", nv)?, read_rows(py, &a, "reference a", nv)?);
    // The controller reads the reference up to t + D (+ h for Case 1's horizon).
    let needed = config.steps() + config.max_delay_steps() + lookahead;
    for (what, rows) in [("reference q", &q), ("reference v", &v), ("reference a", &a)] {
        if !rows.batched || rows.rows < needed {
            let got = if rows.batched { format!("{} rows", rows.rows) } else { "one vector".to_string() };
            return Err(shape_error(py, what, format!("({needed}, {nv}): one row per step dt covering [0, duration + delay) s"), got));
        }
    }
    Reference::table(config.dt, q.values, v.values, a.values, nv).py(py)
}

/// What a neural predictor's run records: its model and the runtime.
fn neural_metadata<'py>(py: Python<'py>, card: &ModelCard, threads: usize) -> PyResult<(Bound<'py, PyDict>, Bound<'py, PyDict>)> {
    let model = PyDict::new(py);
    model.set_item("path", card.path.with_extension("onnx").display().to_string())?;
    model.set_item("name", &card.name)?;
    model.set_item("onnx_sha256", &card.onnx_sha256)?;
    model.set_item("threads", threads)?;
    let info = nop_core::neural::init(None).py(py)?;
    let runtime = PyDict::new(py);
    runtime.set_item("library", info.library.display().to_string())?;
    runtime.set_item("version", info.version)?;
    Ok((model, runtime))
}

/// X(0) = [q, q̇] as ``simulate`` draws it for `seed` (rollout `index`): for
/// plants outside nop that start where nop's plant starts.
#[pyfunction]
#[pyo3(signature = (robot, config, seed=None, index=0))]
pub fn initial_state<'py>(
    py: Python<'py>,
    robot: &PyRobot,
    config: &PyConfig,
    seed: Option<&Bound<'py, PyAny>>,
    index: u64,
) -> PyResult<Bound<'py, PyArray1<f64>>> {
    config.inner.validate(&robot.model).py(py)?;
    let seed = match seed {
        Some(s) => seed_of(py, s)?,
        None => 0,
    };
    Ok(PyArray1::from_vec(py, sim::simulate::initial_state(&config.inner, &robot.model, seed, index)))
}

/// X_d(t) = [q_d, q̇_d] of the config's reference (the sinusoid) at each time
/// of `t` (s): (len(t), 2nv), as ``simulate`` records ``x_des``.
#[pyfunction]
pub fn desired_states<'py>(py: Python<'py>, robot: &PyRobot, config: &PyConfig, t: Vec<f64>) -> PyResult<Bound<'py, PyAny>> {
    config.inner.validate(&robot.model).py(py)?;
    let n = robot.model.nv();
    let reference = Reference::from_config(&config.inner, &robot.model);
    let (mut q, mut v, mut a) = (vec![0.0; n], vec![0.0; n], vec![0.0; n]);
    let mut out = Vec::with_capacity(t.len() * 2 * n);
    for &time in &t {
        reference.eval(time, &mut q, &mut v, &mut a);
        out.extend_from_slice(&q);
        out.extend_from_slice(&v);
    }
    to_numpy(py, out, &[t.len(), 2 * n])
}

/// Run one closed loop; returns a dict of arrays and what the run used (see `nop.simulate`).
#[pyfunction]
#[pyo3(signature = (robot, config, predictor, sampling=None, seed=None, reference=None, model=None, threads=Threads(1), model_robot=None, adapt=None, delay_range=None, per_input=false, delay_options=None, plant_delay=None, plant_step=None, x0=None, guard=None, inference=None))]
#[pyo3(
    text_signature = "(robot, config, predictor, sampling=None, seed=None, reference=None, model=None, threads=1, model_robot=None, adapt=None, delay_range=None, per_input=False, delay_options=None, plant_delay=None, plant_step=None, x0=None, guard=None, inference=None)"
)]
#[allow(clippy::too_many_arguments)] // the Python signature of nop.simulate
pub fn simulate<'py>(
    py: Python<'py>,
    robot: Arg<'py, PyRobot>,
    config: Arg<'py, PyConfig>,
    predictor: &str,
    sampling: Option<Arg<'py, PySampling>>,
    seed: Option<&Bound<'py, PyAny>>,
    reference: Option<(Bound<'py, PyAny>, Bound<'py, PyAny>, Bound<'py, PyAny>)>,
    model: Option<PathBuf>,
    threads: Threads,
    model_robot: Option<Arg<'py, PyRobot>>,
    adapt: Option<Bound<'py, PyAny>>,
    delay_range: Option<Bound<'py, PyAny>>,
    per_input: bool,
    delay_options: Option<Bound<'py, PyAny>>,
    plant_delay: Option<Bound<'py, PyAny>>,
    plant_step: Option<Bound<'py, PyAny>>,
    x0: Option<Bound<'py, PyAny>>,
    guard: Option<bool>,
    inference: Option<&str>,
) -> PyResult<Bound<'py, PyDict>> {
    let adaptation = crate::adaptation::options_from(py, adapt.as_ref())?;
    let delay_estimate = crate::delays::estimate_options(py, delay_range.as_ref(), per_input, delay_options.as_ref())?;
    let plant_delay = crate::delays::plant_delay(py, plant_delay.as_ref())?;
    // `robot` is the plant; the controller and predictors use `model_robot` when given.
    let plant = robot.model.clone();
    let nominal = model_robot.map(|m| m.model.clone()).unwrap_or_else(|| plant.clone());
    let config = config.inner.clone();
    config.validate(&nominal).py(py)?;
    let seed = match seed {
        Some(s) => seed_of(py, s)?,
        None => 0,
    };
    // A plant stepped outside runs the predictor a Compensator runs (the neural ones guarded by
    // default); nop's own loop runs it as named unless `guard` is given.
    let predictor = match (&plant_step, guard) {
        (None, None) => predictor.to_string(),
        _ => registry::with_guard_default(predictor, guard).py(py)?,
    };
    let Threads(threads) = threads;
    let (mut p, card) = make_predictor(py, &predictor, &config, model, threads, inference)?;
    let x0 = match &x0 {
        Some(x) => Some(read_rows(py, x, "x0", 2 * nominal.nv()).and_then(|r| {
            if r.batched {
                Err(shape_error(py, "x0", format!("({},)", 2 * nominal.nv()), format!("({}, {})", r.rows, 2 * nominal.nv())))
            } else {
                Ok(r.values)
            }
        })?),
        None => None,
    };
    // Case 1 reads its horizon between samples: by default a sample every h.
    let sampling = match (sampling, &card) {
        (Some(s), _) => s.inner.clone(),
        (None, Some(c)) if c.case == 1 => sim::Sampling::Uniform { h: c.horizon },
        (None, _) => sim::Sampling::paper(),
    };
    let reference = match reference {
        None => Reference::from_config(&config, &nominal),
        Some(arrays) => reference_table(py, &config, nominal.nv(), p.reference_lookahead_steps(), arrays)?,
    };
    let spec = sim::simulate::LoopSpec {
        // A plant stepped in Python has the model's joints; nop's own plant is `robot`.
        plant: if plant_step.is_some() { &nominal } else { &plant },
        model: &nominal,
        config: &config,
        sampling: &sampling,
        reference: &reference,
        adaptation: adaptation.as_ref(),
        delays: sim::simulate::LoopDelays { plant: plant_delay.as_ref(), estimate: delay_estimate.as_ref() },
    };
    if let Some(step) = plant_step {
        // The plant is Python's: the loop holds the GIL and calls it once a tick (Ctrl-C arrives
        // as the KeyboardInterrupt it raises).
        let mut outside = PythonPlant { step, error: None };
        let run = sim::simulate::run_loop_external(&spec, p.as_mut(), seed, 0, x0.as_deref(), &mut outside, &mut |_, _, _| Ok(()));
        if let Some(e) = outside.error.take() {
            return Err(e);
        }
        return finish(py, run.py(py)?, sampling, seed, &config, card.as_ref(), threads);
    }
    if x0.is_some() {
        return Err(config_error(py, "x0", "given", "plant_step too (nop's own plant starts from nop's initial state of the seed)"));
    }
    let cancel = std::sync::atomic::AtomicBool::new(false);
    let result = crate::interrupt::run(
        py,
        &cancel,
        |_| Ok(()),
        || {
            // Ctrl-C: the loop stops at the next check.
            let mut observe = |k: usize, _: &[f64], _: &sim::DelayLine| {
                if k.is_multiple_of(64) && cancel.load(std::sync::atomic::Ordering::Relaxed) {
                    return Err(nop_core::NopError::Interrupted);
                }
                Ok(())
            };
            sim::simulate::run_loop(&spec, p.as_mut(), seed, 0, true, &mut observe)
        },
    )?;
    finish(py, result, sampling, seed, &config, card.as_ref(), threads)
}

/// A plant moved by a Python callable: `step(applied, k) -> X(t_{k+1})`, in the model's coordinates.
struct PythonPlant<'py> {
    step: Bound<'py, PyAny>,
    /// The callable's own exception, raised as it is once the loop has stopped.
    error: Option<PyErr>,
}

impl sim::simulate::ExternalPlant for PythonPlant<'_> {
    fn step(&mut self, x: &mut [f64], applied: &[f64], k: usize) -> nop_core::Result<()> {
        let py = self.step.py();
        let got = self.step.call1((PyArray1::from_slice(py, applied), k)).and_then(|r| {
            let np = py.import("numpy")?;
            let arr = np.call_method1("asarray", (r, "float64"))?;
            arr.call_method0("ravel")?.extract::<Vec<f64>>()
        });
        match got {
            Ok(v) if v.len() == x.len() => {
                x.copy_from_slice(&v);
                Ok(())
            }
            Ok(v) => Err(nop_core::NopError::Shape { what: "the plant step's state".into(), expected: x.len(), got: v.len() }),
            Err(e) => {
                self.error = Some(e);
                Err(nop_core::NopError::Interrupted)
            }
        }
    }
}

/// The result dict of one loop with what the run used.
fn finish<'py>(
    py: Python<'py>,
    result: sim::SimResult,
    sampling: sim::Sampling,
    seed: u64,
    config: &SimConfig,
    card: Option<&ModelCard>,
    threads: usize,
) -> PyResult<Bound<'py, PyDict>> {
    let d = result_dict(py, &result, config.dt)?;
    d.set_item("sampling", PySampling { inner: sampling })?;
    d.set_item("seed", seed)?;
    if let Some(trace) = &result.adaptation {
        d.set_item("adaptation", crate::adaptation::trace_dict(py, trace)?)?;
    }
    if let Some(trace) = &result.delay_estimate {
        d.set_item("delay_estimate", crate::delays::trace_dict(py, trace)?)?;
    }
    if let Some(card) = card {
        let (model, runtime) = neural_metadata(py, card, threads)?;
        d.set_item("model", model)?;
        d.set_item("onnxruntime", runtime)?;
    }
    Ok(d)
}

/// The arrays and records of one loop's [`sim::SimResult`] (a robot's or any system's: states
/// of `state_dim`, inputs of `input_dim` columns), as `nop.SimResult` reads them.
pub fn result_dict<'py>(py: Python<'py>, r: &sim::SimResult, dt: f64) -> PyResult<Bound<'py, PyDict>> {
    let (k, n, m) = (r.t.len(), r.state_dim, r.input_dim);
    let d = PyDict::new(py);
    d.set_item("t", PyArray1::from_slice(py, &r.t))?;
    d.set_item("x", to_numpy(py, r.x.clone(), &[k, n])?)?;
    d.set_item("x_meas", to_numpy(py, r.x_meas.clone(), &[k, n])?)?;
    d.set_item("z", to_numpy(py, r.z.clone(), &[k, n])?)?;
    d.set_item("x_des", to_numpy(py, r.x_des.clone(), &[k, n])?)?;
    d.set_item("u_cmd", to_numpy(py, r.u_cmd.clone(), &[k, m])?)?;
    d.set_item("u_applied", to_numpy(py, r.u_applied.clone(), &[k, m])?)?;
    let times = |steps: &[usize]| steps.iter().map(|&s| s as f64 * dt).collect::<Vec<f64>>();
    d.set_item("sample_times", PyArray1::from_vec(py, times(&r.schedule.sample_steps)))?;
    d.set_item("dropped_times", PyArray1::from_vec(py, times(&r.schedule.dropped_steps)))?;
    d.set_item("predictor_seconds", PyArray1::from_slice(py, &r.predictor_seconds))?;
    d.set_item("tracking_error", PyArray1::from_vec(py, r.tracking_error()))?;
    d.set_item("position_prediction_error", PyArray1::from_vec(py, r.position_prediction_error()))?;
    d.set_item("state_prediction_error", PyArray1::from_vec(py, r.state_prediction_error()))?;
    d.set_item("predictor", &r.predictor)?;
    d.set_item("notes", r.notes.clone())?;
    let stats = PyDict::new(py);
    for (name, value) in &r.stats {
        stats.set_item(name, value)?;
    }
    d.set_item("predictor_stats", stats)?;
    let series = PyDict::new(py);
    for (name, values) in &r.series {
        series.set_item(name, PyArray1::from_slice(py, values))?;
    }
    d.set_item("predictor_series", series)?;
    d.set_item("delay_steps", r.delay_steps)?;
    d.set_item("horizon_steps", PyArray1::from_slice(py, &r.horizon_steps))?;
    Ok(d)
}

/// The input channel of a constant delay of `steps` ticks, on the core's delay line:
/// ``send(u)`` at tick k returns what the plant applies during tick k, the command sent at
/// tick k − steps, or ``hold`` (the input held before t = 0) while k < steps. The one owner
/// of the delay in a loop of your own around a plant outside nop (``simulate_mujoco`` uses it).
#[pyclass(name = "CommandRing", module = "nop")]
pub struct PyCommandRing {
    line: sim::DelayLine,
    hold: Vec<f64>,
    applied: Vec<f64>,
}

#[pymethods]
impl PyCommandRing {
    #[new]
    fn new(py: Python<'_>, steps: usize, hold: Vec<f64>) -> PyResult<Self> {
        if steps > nop_core::limits::MAX_DELAY_STEPS {
            return Err(config_error(py, "steps", steps, &format!("at most {} ticks", nop_core::limits::MAX_DELAY_STEPS)));
        }
        if hold.is_empty() || hold.iter().any(|v| !v.is_finite()) {
            return Err(config_error(py, "hold", format!("{hold:?}"), "a finite input of at least one component"));
        }
        Ok(PyCommandRing { line: sim::DelayLine::new(steps, &hold), applied: vec![0.0; hold.len()], hold })
    }

    /// The delay in ticks.
    #[getter]
    fn steps(&self) -> usize {
        self.line.len()
    }

    /// The input held before t = 0 (a copy).
    #[getter]
    fn hold<'py>(&self, py: Python<'py>) -> Bound<'py, PyArray1<f64>> {
        PyArray1::from_vec(py, self.hold.clone())
    }

    /// Empty the channel: every slot holds ``hold`` again.
    fn reset(&mut self) {
        let steps = self.line.len();
        self.line.refill(steps, &self.hold);
    }

    /// The command sent now in, the one sent ``steps`` ticks ago out (a copy).
    fn send<'py>(&mut self, py: Python<'py>, u: Vec<f64>) -> PyResult<Bound<'py, PyArray1<f64>>> {
        nop_core::error::check_len("u", u.len(), self.hold.len()).py(py)?;
        self.line.push(&u, &mut self.applied);
        Ok(PyArray1::from_vec(py, self.applied.clone()))
    }

    fn __repr__(&self) -> String {
        format!("CommandRing(steps={}, inputs={})", self.line.len(), self.hold.len())
    }
}

impl crate::args::Named for PySampling {
    const ARG: &'static str = "sampling";
    const EXPECTED: &'static str = "a nop.Sampling (nop.Sampling.paper(), nop.Sampling.uniform(h))";
}
