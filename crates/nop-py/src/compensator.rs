//! `nop.Compensator`: nop-core's online predictor-feedback controller for a
//! loop of the user's own (a real robot, MuJoCo, ROS 2, an RL environment).

use std::path::PathBuf;
use std::sync::Mutex;

use nop_core::neural::ModelCard;
use nop_core::params::Params;
use nop_core::sim::predictor::registry::with_guard_default;
use nop_core::sim::{Compensator, CompensatorOptions, Predictor, Reference, SimConfig};
use numpy::{PyArray1, PyReadonlyArray1};
use pyo3::prelude::*;
use pyo3::types::PyDict;

use crate::args::{Arg, Threads, Time};
use crate::arrays::{read_rows, to_numpy};
use crate::errors::IntoPyResult;
use crate::params::PyConfig;
use crate::robot::PyRobot;
use crate::sim::{make_predictor, reference_table};

type Inner = Compensator<'static, Box<dyn Predictor + Send>>;

/// Delay compensation for your own loop: the delay line of the inputs sent,
/// the predictor, the flow of Ẑ between measurements and the computed-torque
/// controller. Call ``measure(t, x)`` when a measurement taken at t arrives
/// and ``command(t)`` once per control tick; see the guide "Delay
/// compensation in your own loop" for the contract.
#[pyclass(name = "Compensator", module = "nop", frozen)]
pub struct PyCompensator {
    // One call at a time; any thread may hold it (the GIL is released inside).
    inner: Mutex<Inner>,
    predictor: String,
    card: Option<ModelCard>,
    joint_names: Vec<String>,
    nv: usize,
    config: SimConfig,
    options: CompensatorOptions,
}

/// A float64 vector argument: a contiguous float64 array is read in place, anything else converted.
fn with_vector<T>(py: Python<'_>, obj: &Bound<'_, PyAny>, what: &str, width: usize, f: impl FnOnce(&[f64]) -> T) -> PyResult<T> {
    if let Ok(a) = obj.extract::<PyReadonlyArray1<'_, f64>>() {
        if let Ok(s) = a.as_slice() {
            return Ok(f(s));
        }
    }
    let rows = read_rows(py, obj, what, width)?;
    if rows.batched {
        return Err(crate::errors::shape_error(py, what, format!("({width},)"), format!("({}, {width})", rows.rows)));
    }
    Ok(f(&rows.values))
}

impl PyCompensator {
    /// Run `f` on the compensator with the GIL released: the lock is only
    /// ever taken without the GIL, so a thread waiting for it never holds
    /// the GIL that the holder needs back.
    fn with<T: Send>(&self, py: Python<'_>, f: impl FnOnce(&mut Inner) -> T + Send) -> T {
        py.detach(|| {
            // A panic inside a call cannot leave the state torn: every call checks before it mutates.
            let mut guard = self.inner.lock().unwrap_or_else(|e| e.into_inner());
            f(&mut guard)
        })
    }
}

#[pymethods]
impl PyCompensator {
    /// Most ticks with no command over which Ẑ is still flowed open loop
    /// (nop-core's `nop_core::limits::MAX_FLOWED_GAP_STEPS`); over a longer gap the
    /// last input is held and Ẑ dropped (the next command needs a measurement).
    #[classattr]
    #[allow(non_snake_case)]
    fn MAX_FLOWED_GAP_STEPS() -> usize {
        nop_core::limits::MAX_FLOWED_GAP_STEPS
    }

    /// Build a compensator for `robot` (the model the controller and the
    /// predictor believe in; default the bundled xArm6) under `config`
    /// (default the paper's). `predictor`: one of ``nop.PREDICTORS`` (None: "numerical"); the
    /// neural ones ("case1", "case2", "residual") are guarded by default
    /// (``guard=False`` opts out). `model`: the operator file for a neural
    /// predictor (default the bundled one). `reference`: the desired
    /// trajectory of ``command`` as arrays (q_d, q̇_d, q̈_d) on the step grid;
    /// default the config's sinusoid. `max_measurement_age` (s) and
    /// `time_calls`: ``nop.CompensatorOptions``' defaults when None. `adapt`:
    /// online adaptation of the model (True: the defaults; a dict of
    /// ``nop.describe_adaptation_options()``'s fields; None: none).
    #[new]
    #[pyo3(signature = (robot=None, config=None, predictor=None, model=None, threads=Threads(1), reference=None, guard=None, max_measurement_age=None, time_calls=None, initial_input=None, adapt=None, delay_range=None, per_input=false, delay_options=None, inference=None))]
    #[pyo3(
        text_signature = "(robot=None, config=None, predictor=None, model=None, threads=1, reference=None, guard=None, max_measurement_age=None, time_calls=None, initial_input=None, adapt=None, delay_range=None, per_input=False, delay_options=None, inference=None)"
    )]
    #[allow(clippy::too_many_arguments)] // the Python signature
    fn new(
        py: Python<'_>,
        robot: Option<Arg<'_, PyRobot>>,
        config: Option<Arg<'_, PyConfig>>,
        predictor: Option<&Bound<'_, PyAny>>,
        model: Option<PathBuf>,
        threads: Threads,
        reference: Option<(Bound<'_, PyAny>, Bound<'_, PyAny>, Bound<'_, PyAny>)>,
        guard: Option<bool>,
        max_measurement_age: Option<f64>,
        time_calls: Option<bool>,
        initial_input: Option<Bound<'_, PyAny>>,
        adapt: Option<Bound<'_, PyAny>>,
        delay_range: Option<Bound<'_, PyAny>>,
        per_input: bool,
        delay_options: Option<Bound<'_, PyAny>>,
        inference: Option<&str>,
    ) -> PyResult<Self> {
        let adaptation = crate::adaptation::options_from(py, adapt.as_ref())?;
        let delay_estimate = crate::delays::estimate_options(py, delay_range.as_ref(), per_input, delay_options.as_ref())?;
        let robot = robot.map(|r| r.model.clone()).unwrap_or_else(|| std::sync::Arc::new(nop_core::robot::bundled::xarm6()));
        let config = config.map(|c| c.inner.clone()).unwrap_or_default();
        config.validate(&robot).py(py)?;
        let predictor: String = match predictor {
            None => "numerical".to_string(),
            Some(p) => p.extract().map_err(|_| {
                let names: Vec<String> = crate::sim::PREDICTORS.iter().map(|p| format!("{p:?}")).collect();
                crate::errors::config_error(
                    py,
                    "predictor",
                    p.repr().map(|r| r.to_string()).unwrap_or_default(),
                    &format!("one of {}", names.join(", ")),
                )
            })?,
        };
        let name = with_guard_default(&predictor, guard).py(py)?;
        let (p, card) = make_predictor(py, &name, &config, model, threads.0, inference)?;
        let reference = match reference {
            None => Reference::from_config(&config, &robot),
            Some(arrays) => reference_table(py, &config, robot.nv(), p.reference_lookahead_steps(), arrays)?,
        };
        let defaults = CompensatorOptions::default();
        let options = CompensatorOptions {
            max_measurement_age: max_measurement_age.unwrap_or(defaults.max_measurement_age),
            time_calls: time_calls.unwrap_or(defaults.time_calls),
        };
        let joint_names = robot.joint_names.clone();
        let mut inner = py.detach(|| Compensator::shared(robot, &config, Some(reference), p, &options)).py(py)?;
        if let Some(a) = &adaptation {
            inner.adapt(a).py(py)?;
        }
        if let Some(e) = &delay_estimate {
            inner.estimate_delay(e).py(py)?;
        }
        if let Some(u) = initial_input {
            with_vector(py, &u, "initial_input", inner.nv(), |u| inner.set_initial_input(u))?.py(py)?;
        }
        Ok(PyCompensator { inner: Mutex::new(inner), predictor: name, card, nv: joint_names.len(), joint_names, config, options })
    }

    /// A measurement `x` = [q, q̇] (2nv) taken at time `t` (s) has arrived.
    /// Returns True when it was used; False when it was older than the
    /// newest one used or than ``max_measurement_age`` (ignored, counted in
    /// ``stats``). A late one is predicted at t and flowed forward.
    fn measure(&self, py: Python<'_>, t: Time, x: &Bound<'_, PyAny>) -> PyResult<bool> {
        let Time(t) = t;
        with_vector(py, x, "x", 2 * self.nv, |x| self.with(py, |c| c.measure(t, x)))?.py(py)
    }

    /// The input to send at time `t` (s), once per control tick: u = κ(Ẑ, t + D)
    /// against the reference (nv). Two commands in one tick, or a time
    /// before the current tick, are an ``InputError`` that changes nothing;
    /// a tick with no command holds the previous input.
    fn command<'py>(&self, py: Python<'py>, t: Time) -> PyResult<Bound<'py, PyArray1<f64>>> {
        let Time(t) = t;
        let u = self.with(py, |c| c.command(t).map(|u| u.to_vec())).py(py)?;
        Ok(PyArray1::from_vec(py, u))
    }

    /// The input to send at time `t` against the setpoint `desired` =
    /// [q_d, q̇_d, q̈_d] (3nv) at the time Ẑ predicts, t + D.
    fn command_to<'py>(&self, py: Python<'py>, t: Time, desired: &Bound<'py, PyAny>) -> PyResult<Bound<'py, PyArray1<f64>>> {
        let Time(t) = t;
        let u = with_vector(py, desired, "desired", 3 * self.nv, |d| self.with(py, |c| c.command_to(t, d).map(|u| u.to_vec())))?.py(py)?;
        Ok(PyArray1::from_vec(py, u))
    }

    /// Predict-only mode (your own controller): Ẑ(t) ≈ X(t + D) (2nv), before ``record`` of the same tick.
    fn predict<'py>(&self, py: Python<'py>, t: Time) -> PyResult<Bound<'py, PyArray1<f64>>> {
        let Time(t) = t;
        let z = self.with(py, |c| c.predict(t).map(|z| z.to_vec())).py(py)?;
        Ok(PyArray1::from_vec(py, z))
    }

    /// Predict-only mode: record the input `u` (nv) your controller sent at time `t`.
    fn record(&self, py: Python<'_>, t: Time, u: &Bound<'_, PyAny>) -> PyResult<()> {
        let Time(t) = t;
        with_vector(py, u, "u", self.nv, |u| self.with(py, |c| c.record(t, u)))?.py(py)
    }

    /// Back to the state after construction (counts zeroed, Ẑ unset).
    fn reset(&self, py: Python<'_>) -> PyResult<()> {
        self.with(py, |c| c.reset()).py(py)
    }

    /// Ẑ at ``predicted_time`` (2nv), None before the first measurement.
    #[getter]
    fn predicted_state<'py>(&self, py: Python<'py>) -> Option<Bound<'py, PyArray1<f64>>> {
        self.with(py, |c| c.predicted_state().map(|z| z.to_vec())).map(|z| PyArray1::from_vec(py, z))
    }

    /// The online adaptation now (None without ``adapt``): ``names``, ``nominal``,
    /// ``estimate`` (nominal + change), ``standard_errors`` and the counts
    /// ``updates``, ``rejected`` (not physical, not applied), ``projected``
    /// (negative damping applied as 0), ``skipped`` (interval too long).
    #[getter]
    fn adaptation<'py>(&self, py: Python<'py>) -> PyResult<Option<Bound<'py, PyDict>>> {
        let snapshot = self.with(py, |c| {
            c.adaptation().map(|a| {
                let nominal = a.nominal();
                let estimate: Vec<f64> = nominal.iter().zip(a.estimate()).map(|(n, d)| n + d).collect();
                (a.parameter_names().to_vec(), nominal, estimate, a.standard_errors(), *a.stats())
            })
        });
        let Some((names, nominal, estimate, errors, stats)) = snapshot else { return Ok(None) };
        let d = PyDict::new(py);
        d.set_item("names", names)?;
        d.set_item("nominal", PyArray1::from_vec(py, nominal))?;
        d.set_item("estimate", PyArray1::from_vec(py, estimate))?;
        d.set_item("standard_errors", PyArray1::from_vec(py, errors))?;
        d.set_item("updates", stats.updates)?;
        d.set_item("rejected", stats.rejected)?;
        d.set_item("projected", stats.projected)?;
        d.set_item("skipped", stats.skipped)?;
        Ok(Some(d))
    }

    /// The delay estimate now, s (None without ``delay_range``): a float, or
    /// one per input (an array) with ``per_input``. Its standard error and
    /// whether it is determined are in ``stats["delay"]``.
    #[getter]
    fn delay_estimate<'py>(&self, py: Python<'py>) -> PyResult<Option<Bound<'py, PyAny>>> {
        let Some((estimates, groups)) =
            self.with(py, |c| c.delay_estimator().map(|e| (e.estimate_seconds().collect::<Vec<f64>>(), e.groups())))
        else {
            return Ok(None);
        };
        if groups == 1 {
            return Ok(Some(estimates[0].into_pyobject(py)?.into_any()));
        }
        Ok(Some(PyArray1::from_vec(py, estimates).into_any()))
    }

    /// The time (s) ``predicted_state`` refers to: Ẑ(t) ≈ X(t + D).
    #[getter]
    fn predicted_time(&self, py: Python<'_>) -> f64 {
        self.with(py, |c| c.predicted_step()) as f64 * self.config.dt
    }

    /// The time (s) of the next command (the current tick).
    #[getter]
    fn next_time(&self, py: Python<'_>) -> f64 {
        self.with(py, |c| c.next_step()) as f64 * self.config.dt
    }

    /// The delay line: the inputs the plant receives at the coming ticks, oldest first (L × nv).
    #[getter]
    fn delay_line<'py>(&self, py: Python<'py>) -> PyResult<Bound<'py, PyAny>> {
        let (values, len) = self.with(py, |c| {
            let line = c.delay_line();
            let mut values = vec![0.0; line.len() * line.width()];
            line.copy_oldest_first(&mut values);
            (values, line.len())
        });
        to_numpy(py, values, &[len, self.nv])
    }

    /// Counts and call timings (s), plus the predictor's own counts
    /// (a guard's ``guard_fallbacks``, ...), readable at any time.
    #[getter]
    fn stats<'py>(&self, py: Python<'py>) -> PyResult<Bound<'py, PyDict>> {
        let (s, predictor_stats) = self.with(py, |c| (*c.stats(), c.predictor_stats()));
        let d = PyDict::new(py);
        d.set_item("measurements", s.measurements)?;
        d.set_item("late_measurements", s.late_measurements)?;
        d.set_item("stale_measurements", s.stale_measurements)?;
        d.set_item("expired_measurements", s.expired_measurements)?;
        d.set_item("commands", s.commands)?;
        d.set_item("held_ticks", s.held_ticks)?;
        d.set_item("early_measurements", s.early_measurements)?;
        for (name, times) in [("measure", s.measure_time), ("command", s.command_time), ("predict", s.predict_time)] {
            let t = PyDict::new(py);
            t.set_item("calls", times.calls)?;
            t.set_item("mean_s", times.mean_seconds())?;
            t.set_item("max_s", times.max_seconds)?;
            t.set_item("last_s", times.last_seconds)?;
            d.set_item(format!("{name}_time"), t)?;
        }
        let p = PyDict::new(py);
        for (name, value) in predictor_stats {
            p.set_item(name, value)?;
        }
        d.set_item("predictor", p)?;
        let delay = self.with(py, |c| {
            c.delay_estimator().map(|e| {
                let se: Vec<f64> = e.standard_error_seconds().collect();
                let determined: Vec<bool> = e.determined().collect();
                let compensated: Vec<f64> = (0..e.groups()).map(|g| e.steps_of(g) as f64 * self.config.dt).collect();
                (e.estimate_seconds().collect::<Vec<f64>>(), se, determined, compensated, *e.stats())
            })
        });
        if let Some((estimate, se, determined, compensated, stats)) = delay {
            let e = PyDict::new(py);
            e.set_item("estimate_s", estimate)?;
            e.set_item("standard_error_s", se)?;
            e.set_item("determined", determined)?;
            e.set_item("compensated_s", compensated)?;
            e.set_item("updates", stats.updates)?;
            e.set_item("skipped", stats.skipped)?;
            e.set_item("changes", stats.changes)?;
            e.set_item("restarts", stats.restarts)?;
            d.set_item("delay", e)?;
        }
        Ok(d)
    }

    /// The predictor's name ("case2+guard" for a guarded one).
    #[getter]
    fn predictor(&self) -> &str {
        &self.predictor
    }

    /// The model card of a neural predictor, as a dict (None for a classical one).
    #[getter]
    fn model_card<'py>(&self, py: Python<'py>) -> PyResult<Option<Bound<'py, PyAny>>> {
        self.card.as_ref().map(|c| crate::convert::from_json(py, &c.json)).transpose()
    }

    /// Column j of q, q̇ and the inputs is joint_names[j].
    #[getter]
    fn joint_names(&self) -> Vec<String> {
        self.joint_names.clone()
    }

    /// The configuration.
    #[getter]
    fn config(&self) -> PyConfig {
        PyConfig { inner: self.config.clone() }
    }

    /// The options, as a dict (``max_measurement_age``, ``time_calls``).
    #[getter]
    fn options<'py>(&self, py: Python<'py>) -> PyResult<Bound<'py, PyAny>> {
        crate::convert::to_py(py, &self.options)
    }

    /// Every option with its unit, default and meaning.
    #[staticmethod]
    fn describe_options() -> String {
        CompensatorOptions::describe()
    }

    fn __repr__(&self, py: Python<'_>) -> String {
        let (next, measurements) = self.with(py, |c| (c.next_step(), c.stats().measurements));
        format!(
            "Compensator(predictor={:?}, nv={}, dt={}, delay={}, next_time={}, measurements={})",
            self.predictor,
            self.nv,
            self.config.dt,
            self.config.delay,
            next as f64 * self.config.dt,
            measurements
        )
    }
}
