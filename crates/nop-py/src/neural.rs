//! Bindings of the neural predictors: `nop.Operator` (nop-core's ONNX Runtime
//! session), `nop.ModelCard`, and the runtime library's search.

use std::path::PathBuf;

use nop_core::neural::{self, Inference, ModelCard, Operator};
use nop_core::sim::predictor::registry::{self, ModelSource};
use numpy::PyArray1;
use pyo3::prelude::*;
use pyo3::types::PyDict;

use crate::arrays::{read_array, to_numpy};
use crate::convert::{dict_to_map, from_json};
use crate::errors::{config_error, shape_error, IntoPyResult};
use crate::params::PyConfig;
use crate::robot::PyRobot;

/// The ONNX Runtime library: `library` when given, else the core's search
/// with this interpreter's `sys.path` first.
pub fn library_path(py: Python<'_>, library: Option<PathBuf>) -> PyResult<PathBuf> {
    if let Some(p) = library {
        return Ok(p);
    }
    let sys_path: Vec<PathBuf> = py.import("sys")?.getattr("path")?.extract::<Vec<String>>()?.into_iter().map(PathBuf::from).collect();
    neural::runtime::find_library_in(&sys_path).py(py)
}

/// The folder of the bundled models (python/nop/models in an installation),
/// told once by the package when it is imported (`nop/__init__.py`).
static MODELS_DIR: std::sync::RwLock<Option<PathBuf>> = std::sync::RwLock::new(None);

/// Tell the extension where the package's bundled models are (`nop` does it on import).
#[pyfunction]
pub fn _set_models_dir(path: PathBuf) {
    *MODELS_DIR.write().unwrap_or_else(|p| p.into_inner()) = Some(path);
}

/// The bundled models' folder, as the package told it.
pub fn models_dir() -> Option<PathBuf> {
    MODELS_DIR.read().unwrap_or_else(|p| p.into_inner()).clone()
}

/// Where the core's registry finds a neural predictor's operator: `model`, else
/// the bundled one; the ONNX Runtime library searched with this interpreter's
/// `sys.path` first (when none is found there, the core's own search reports it).
pub fn model_source(
    py: Python<'_>,
    model: Option<PathBuf>,
    threads: usize,
    library: Option<PathBuf>,
    inference: Option<&str>,
) -> PyResult<ModelSource> {
    let library = match library {
        Some(p) => Some(p),
        None => library_path(py, None).ok(),
    };
    Ok(ModelSource { model, bundled: models_dir(), threads, library, inference: parse_inference(py, inference)? })
}

/// The `inference` argument: "onnxruntime", "native" or None (the model card's choice).
pub fn parse_inference(py: Python<'_>, inference: Option<&str>) -> PyResult<Option<Inference>> {
    inference.map(|s| Inference::parse(s, "inference")).transpose().py(py)
}

/// The bundled model `case`: 1 (M̂), 2 (P̂), "case1_envelope", "case2_envelope" or
/// "residual" (the core's table); ``ConfigError`` for another key, ``NopIOError``
/// when the file is missing.
#[pyfunction]
pub fn bundled_model(py: Python<'_>, case: &Bound<'_, PyAny>) -> PyResult<String> {
    let key = match case.extract::<i64>() {
        Ok(i) if !case.is_instance_of::<pyo3::types::PyBool>() => i.to_string(),
        _ => case.extract::<String>().unwrap_or_else(|_| case.repr().map(|r| r.to_string()).unwrap_or_default()),
    };
    let dir = models_dir().ok_or_else(|| {
        config_error(
            py,
            "case",
            format!("{key:?}"),
            "a bundled model: this extension was not told where the package's models are (import nop)",
        )
    })?;
    registry::bundled_model(&dir, &key).map(|p| p.display().to_string()).py(py)
}

/// Load an operator: `path`, or the bundled model of `case`; refuses a model of another case.
pub fn load_operator(
    py: Python<'_>,
    path: Option<PathBuf>,
    case: Option<u8>,
    threads: usize,
    library: Option<PathBuf>,
    inference: Option<&str>,
) -> PyResult<Operator> {
    nop_core::limits::check_threads("threads", threads).py(py)?;
    if path.is_none() && case.is_none() {
        return Err(config_error(py, "case", "None", "path= (an exported .onnx file) or case= (1 for M̂, 2 for P̂)"));
    }
    let inference = parse_inference(py, inference)?;
    // The native path needs no ONNX Runtime: a missing library is reported only when it is used.
    let library = if inference == Some(Inference::Native) { library_path(py, library).ok() } else { Some(library_path(py, library)?) };
    let source = ModelSource { model: None, bundled: models_dir(), threads, library, inference };
    py.detach(|| registry::load_operator(path, case, &source)).py(py)
}

/// The ONNX Runtime library the core would load (``ORT_DYLIB_PATH``, else
/// the onnxruntime package on ``sys.path``, else a ``.venv`` or ``python3``).
#[pyfunction]
#[pyo3(name = "library_path")]
pub fn py_library_path(py: Python<'_>) -> PyResult<String> {
    Ok(library_path(py, None)?.display().to_string())
}

/// Load (once per process) the ONNX Runtime library; returns {"library", "version"}.
#[pyfunction]
#[pyo3(signature = (library=None))]
pub fn runtime_info<'py>(py: Python<'py>, library: Option<PathBuf>) -> PyResult<Bound<'py, PyDict>> {
    let library = library_path(py, library)?;
    let info = py.detach(|| neural::init(Some(&library))).py(py)?;
    let d = PyDict::new(py);
    d.set_item("library", info.library.display().to_string())?;
    d.set_item("version", info.version)?;
    Ok(d)
}

/// The model card beside an exported operator: how it was made and what it
/// is for. Read and checked by nop-core (format, sizes, sha256 of the .onnx).
#[pyclass(name = "ModelCard", module = "nop", frozen)]
pub struct PyModelCard {
    pub inner: ModelCard,
}

#[pymethods]
impl PyModelCard {
    /// The card of the model file `model` (``model.onnx`` → ``model.json``),
    /// checked against that file's sha256 (``ModelError`` otherwise).
    #[staticmethod]
    fn load(py: Python<'_>, model: PathBuf) -> PyResult<Self> {
        Ok(PyModelCard { inner: py.detach(|| ModelCard::for_model(&model)).py(py)? })
    }

    /// Write the card of the exported model `model`: `fields` plus the format,
    /// the I/O contract and the file's sha256; checked, then written atomically.
    #[staticmethod]
    fn write(py: Python<'_>, model: PathBuf, fields: &Bound<'_, PyDict>) -> PyResult<Self> {
        let fields = dict_to_map(py, fields, Some("card"))?;
        Ok(PyModelCard { inner: ModelCard::write(&model, fields).py(py)? })
    }

    /// Re-seal the card file `path` (an ``.onnx`` names its card): its
    /// ``card_sha256`` set to the digest of its contents as they are now, for
    /// a card edited on purpose; the fields are checked, then it is written
    /// again atomically. ``ModelError`` when it is not a valid card.
    #[staticmethod]
    fn reseal(py: Python<'_>, path: PathBuf) -> PyResult<Self> {
        Ok(PyModelCard { inner: py.detach(|| ModelCard::reseal(&path)).py(py)? })
    }

    /// A card's JSON text with its ``card_sha256`` set to the digest of its
    /// contents (pretty JSON); only the JSON is checked, not the fields
    /// (``reseal`` checks both). ``ModelError`` when it is not a JSON object.
    #[staticmethod]
    fn seal_text(py: Python<'_>, text: &str) -> PyResult<String> {
        nop_core::neural::card::seal_text(text, std::path::Path::new("<text>")).py(py)
    }

    /// The I/O contract of a case-`case` model: {"inputs": [(name, shape)],
    /// "output": (name, shape)}, -1 for the batch axis. States have 2nv
    /// components (a robot's) unless `state_dim` says otherwise (a system's);
    /// `residual`: a residual operator (case 2 of a robot); `delay_input`: a
    /// delay-input P̂ (case 2 of a robot; `delay_steps` is then N_max).
    #[staticmethod]
    #[pyo3(signature = (case, nv, delay_steps, horizon_points, state_dim=None, residual=false, delay_input=false))]
    #[allow(clippy::too_many_arguments)] // the Python signature
    fn io_contract<'py>(
        py: Python<'py>,
        case: u8,
        nv: usize,
        delay_steps: usize,
        horizon_points: usize,
        state_dim: Option<usize>,
        residual: bool,
        delay_input: bool,
    ) -> PyResult<Bound<'py, PyDict>> {
        let robot_state = state_dim.is_none() || (delay_input && state_dim == Some(2 * nv));
        if (residual || delay_input) && (case != 2 || !robot_state) {
            let what = if residual { "a residual operator" } else { "a delay-input operator" };
            return Err(config_error(py, "case", case, &format!("2 of a robot: {what} predicts P(0) of a robot's state")));
        }
        if residual && delay_input {
            return Err(config_error(py, "delay_input", true, "False for a residual operator"));
        }
        let io = if residual {
            neural::card::IoContract::residual(nv, delay_steps)
        } else if delay_input {
            neural::card::IoContract::new(case, nv, delay_steps, horizon_points).with_delay()
        } else {
            neural::card::IoContract::for_sizes(case, state_dim.unwrap_or(2 * nv), nv, delay_steps, horizon_points)
        };
        let d = PyDict::new(py);
        d.set_item("inputs", io.inputs)?;
        d.set_item("output", io.output)?;
        Ok(d)
    }

    /// Refuse (``ConfigError`` naming the field) a model that does not fit a
    /// simulation of `robot` (default the xArm6) with `config` (default the
    /// paper's), as the loop would; `case` the predictor's (default the card's).
    #[pyo3(signature = (robot=None, config=None, case=None))]
    fn check(
        &self,
        py: Python<'_>,
        robot: Option<PyRef<'_, PyRobot>>,
        config: Option<PyRef<'_, PyConfig>>,
        case: Option<u8>,
    ) -> PyResult<()> {
        let model = robot.map(|r| r.model.clone()).unwrap_or_else(|| std::sync::Arc::new(nop_core::robot::bundled::xarm6()));
        let config = config.map(|c| c.inner.clone()).unwrap_or_default();
        self.inner.check(&model, &config, case.unwrap_or(self.inner.case)).py(py)
    }

    /// A delay-input P̂'s {"max_delay_steps": N_max, "variation": {...}} (its
    /// history's rows and the delay variation it was trained for); None for an
    /// operator of a constant delay.
    #[getter]
    fn delay_input<'py>(&self, py: Python<'py>) -> PyResult<Option<Bound<'py, PyAny>>> {
        match &self.inner.delay_input {
            None => Ok(None),
            Some(d) => {
                let value = serde_json::json!({"max_delay_steps": d.max_delay_steps, "variation": d.variation});
                from_json(py, &value).map(Some)
            }
        }
    }

    /// A residual operator's base predictor step, s (None for P̂ and M̂).
    #[getter]
    fn coarse_step(&self) -> Option<f64> {
        self.inner.coarse_step
    }

    /// The whole card as a dict (training recipe, curves, provenance).
    fn to_dict<'py>(&self, py: Python<'py>) -> PyResult<Bound<'py, PyAny>> {
        from_json(py, &self.inner.json)
    }

    /// The operating envelope it was trained for, {"amplitude": [lo, hi] rad,
    /// "frequency": [lo, hi] rad/s} (the card's `envelope`, else its dataset's
    /// rollout ranges); None when the card records neither.
    #[getter]
    fn envelope<'py>(&self, py: Python<'py>) -> PyResult<Option<Bound<'py, PyAny>>> {
        self.inner.envelope.as_ref().map(|e| from_json(py, &e.to_json())).transpose()
    }

    /// The card file.
    #[getter]
    fn path(&self) -> String {
        self.inner.path.display().to_string()
    }
    /// Model name.
    #[getter]
    fn name(&self) -> &str {
        &self.inner.name
    }
    /// 1 (M̂: the trajectory over the horizon) or 2 (P̂: the prediction P(0)).
    #[getter]
    fn case(&self) -> u8 {
        self.inner.case
    }
    /// Step dt the model was trained for, s.
    #[getter]
    fn dt(&self) -> f64 {
        self.inner.dt
    }
    /// Delay D, s.
    #[getter]
    fn delay(&self) -> f64 {
        self.inner.delay
    }
    /// N = D / dt rows of the input history.
    #[getter]
    fn delay_steps(&self) -> usize {
        self.inner.delay_steps
    }
    /// Case 1 horizon h, s.
    #[getter]
    fn horizon(&self) -> f64 {
        self.inner.horizon
    }
    /// H + 1 trajectory points of case 1.
    #[getter]
    fn horizon_points(&self) -> usize {
        self.inner.horizon_points
    }
    /// The robot's name.
    #[getter]
    fn robot(&self) -> &str {
        &self.inner.robot
    }
    /// Joints nv.
    #[getter]
    fn nv(&self) -> usize {
        self.inner.nv
    }
    /// Joint names in the model's coordinate order.
    #[getter]
    fn joint_names(&self) -> Vec<String> {
        self.inner.joint_names.clone()
    }
    /// sha256 of the dynamics parameters of the robot it was trained for (None on old cards).
    #[getter]
    fn dynamics_hash(&self) -> Option<String> {
        self.inner.dynamics_hash.clone()
    }
    /// sha256 of the .onnx file, hex.
    #[getter]
    fn onnx_sha256(&self) -> &str {
        &self.inner.onnx_sha256
    }
    /// The inference path the card asks for: "onnxruntime" (also when the card has no field `inference`) or "native".
    #[getter]
    fn inference(&self) -> &'static str {
        self.inner.inference.as_str()
    }

    fn __repr__(&self) -> String {
        format!(
            "ModelCard(name={:?}, case={}, robot={:?}, dt={}, delay={}, path={:?})",
            self.inner.name,
            self.inner.case,
            self.inner.robot,
            self.inner.dt,
            self.inner.delay,
            self.inner.path.display().to_string()
        )
    }
}

/// An exported neural operator (P̂ or M̂) in nop-core's ONNX Runtime session,
/// the one the closed loop runs. ``op(measurement, input_history[, reference])``
/// evaluates one input or a batch.
#[pyclass(name = "Operator", module = "nop", frozen)]
pub struct PyOperator {
    // A session serves one evaluation at a time; any thread may hold it.
    inner: std::sync::Mutex<Operator>,
    card: Py<PyModelCard>,
}

impl PyOperator {
    fn lock(&self) -> std::sync::MutexGuard<'_, Operator> {
        // A panic cannot leave the session half-updated: its buffers are rewritten per call.
        self.inner.lock().unwrap_or_else(|poisoned| poisoned.into_inner())
    }
}

#[pymethods]
impl PyOperator {
    /// Load `path` (an exported .onnx with its card beside it), or the bundled
    /// xArm6 model of `case` (1: M̂, 2: P̂); `threads` ONNX Runtime intra-op
    /// threads; `library` the ONNX Runtime library (default: found);
    /// `inference` "onnxruntime" or "native" (default: the card's field
    /// `inference`, ONNX Runtime when it has none).
    #[new]
    #[pyo3(signature = (path=None, case=None, threads=1, library=None, inference=None))]
    fn new(
        py: Python<'_>,
        path: Option<PathBuf>,
        case: Option<u8>,
        threads: usize,
        library: Option<PathBuf>,
        inference: Option<&str>,
    ) -> PyResult<Self> {
        let op = load_operator(py, path, case, threads, library, inference)?;
        let card = Py::new(py, PyModelCard { inner: op.card.clone() })?;
        Ok(PyOperator { inner: std::sync::Mutex::new(op), card })
    }

    /// The model card.
    #[getter]
    fn card(&self, py: Python<'_>) -> Py<PyModelCard> {
        self.card.clone_ref(py)
    }

    /// 1 (M̂) or 2 (P̂).
    #[getter]
    fn case(&self) -> u8 {
        self.card.get().inner.case
    }

    /// The .onnx file.
    #[getter]
    fn path(&self) -> String {
        self.lock().path().display().to_string()
    }

    /// ONNX Runtime intra-op threads.
    #[getter]
    fn threads(&self) -> usize {
        self.lock().threads()
    }

    /// The inference path that runs it: "onnxruntime" or "native".
    #[getter]
    fn inference(&self) -> &'static str {
        self.lock().inference().as_str()
    }

    /// N, rows of the input history.
    #[getter]
    fn delay_steps(&self) -> usize {
        self.card.get().inner.delay_steps
    }

    /// H + 1, points of the case-1 trajectory.
    #[getter]
    fn horizon_points(&self) -> usize {
        self.card.get().inner.horizon_points
    }

    /// Refuse (``ConfigError``) a model that does not fit the simulation; see ``ModelCard.check``.
    #[pyo3(signature = (robot=None, config=None))]
    fn check<'py>(
        slf: Bound<'py, Self>,
        robot: Option<PyRef<'py, PyRobot>>,
        config: Option<PyRef<'py, PyConfig>>,
    ) -> PyResult<Bound<'py, Self>> {
        slf.get().card.get().check(slf.py(), robot, config, None)?;
        Ok(slf)
    }

    /// Evaluate: `measurement` (2nv,) or (B, 2nv); `input_history` (N, nv) or
    /// (B, N, nv), oldest first; case 1 also `reference` (H+1, 3nv) or
    /// (B, H+1, 3nv); a residual operator also `coarse_prediction` (2nv,) or
    /// (B, 2nv); a delay-input P̂ also `delay` (1,) or (B, 1), the horizon in s,
    /// with `input_history` of N_max rows padded as `nop.dataset` documents.
    /// Returns (2nv,) / (B, 2nv) for case 2 (the correction for a
    /// residual operator), (H+1, 2nv) / (B, H+1, 2nv) for case 1, in SI
    /// units, float64.
    #[pyo3(signature = (measurement, input_history, reference=None, coarse_prediction=None, delay=None))]
    fn __call__<'py>(
        &self,
        py: Python<'py>,
        measurement: &Bound<'py, PyAny>,
        input_history: &Bound<'py, PyAny>,
        reference: Option<&Bound<'py, PyAny>>,
        coarse_prediction: Option<&Bound<'py, PyAny>>,
        delay: Option<&Bound<'py, PyAny>>,
    ) -> PyResult<Bound<'py, PyAny>> {
        let c = &self.card.get().inner;
        let (n, w, points) = (c.input_dim, c.state_dim, c.horizon_points);
        let m = read_array(py, measurement, "measurement", &[w])?;
        let h = read_array(py, input_history, "input_history", &[c.delay_steps, n])?;
        let wanted = c.extra_name();
        let mut extra = None;
        let kind = if c.case == 1 {
            "a case-1 model"
        } else if c.is_residual() {
            "a residual operator"
        } else if c.takes_delay() {
            "a delay-input P̂"
        } else {
            "a case-2 model"
        };
        let extras =
            [("reference", reference, vec![points, 3 * n]), ("coarse_prediction", coarse_prediction, vec![w]), ("delay", delay, vec![1])];
        for (name, given, dims) in extras {
            match (wanted == Some(name), given) {
                (true, Some(a)) => extra = Some(read_array(py, a, name, &dims)?),
                (true, None) => {
                    let shape = dims.iter().map(|d| d.to_string()).collect::<Vec<_>>().join(", ");
                    return Err(shape_error(py, name, format!("({shape}) or (B, {shape}) for {kind}"), "nothing".into()));
                }
                (false, Some(_)) => return Err(shape_error(py, name, format!("no {name}: {kind} does not take one"), format!("a {name}"))),
                (false, None) => {}
            }
        }
        for (what, other) in [("input_history", Some(&h)), (wanted.unwrap_or("reference"), extra.as_ref())] {
            if let Some(other) = other {
                if other.batch != m.batch {
                    let desc = |b: Option<usize>| b.map(|b| format!("a batch of {b}")).unwrap_or_else(|| "one input".into());
                    return Err(shape_error(py, what, format!("{} like measurement", desc(m.batch)), desc(other.batch)));
                }
            }
        }
        let extra = extra.map(|r| r.values).unwrap_or_default();
        let mut shape: Vec<usize> = if c.case == 1 { vec![points, w] } else { vec![w] };
        // One input goes through the session's own staging buffers; a batch is one run of B rows.
        let out = match m.batch {
            None => {
                let mut out = vec![0.0; shape.iter().product()];
                py.detach(|| self.lock().evaluate(&m.values, &h.values, &extra, &mut out)).py(py)?;
                out
            }
            Some(rows) => py.detach(|| self.lock().evaluate_batch(rows, &m.values, &h.values, &extra)).py(py)?,
        };
        if let Some(b) = m.batch {
            shape.insert(0, b);
        }
        to_numpy(py, out, &shape)
    }

    /// Wall times of `samples` single evaluations (seconds each, a NumPy
    /// array) after `warmup` untimed ones, on a fixed input (the cost does not
    /// depend on the values), measured in Rust. `rows` > 1: each a call on
    /// `rows` rows at once (a fleet's batched call, `evaluate_rows`), seconds per call.
    #[pyo3(signature = (samples=1000, warmup=100, rows=1))]
    fn time<'py>(&self, py: Python<'py>, samples: usize, warmup: usize, rows: usize) -> PyResult<Bound<'py, PyArray1<f64>>> {
        let times = py
            .detach(|| {
                if rows == 1 {
                    nop_core::sim::timing::time_operator(&mut self.lock(), samples, warmup)
                } else {
                    nop_core::sim::timing::time_operator_rows(&mut self.lock(), rows, samples, warmup)
                }
            })
            .py(py)?;
        Ok(PyArray1::from_vec(py, times))
    }

    fn __repr__(&self) -> String {
        let inner = self.lock();
        format!("Operator(case={}, path={:?}, threads={})", inner.card.case, inner.path().display().to_string(), inner.threads())
    }
}
