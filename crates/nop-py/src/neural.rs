//! Bindings of the neural predictors: the ONNX Runtime operator and its runtime.

use std::path::PathBuf;
use std::time::Instant;

use nop_core::neural::{self, OnnxOperator, OperatorOptions};
use numpy::PyArray1;
use pyo3::prelude::*;
use pyo3::types::PyDict;

use crate::arrays::{read_rows, to_numpy};
use crate::errors::IntoPyResult;

/// Where a neural predictor's model is and how to run it (from Python).
#[derive(Clone, Debug, Default)]
pub struct NeuralSpec {
    pub model: Option<String>,
    pub threads: usize,
    pub library: Option<String>,
}

impl NeuralSpec {
    pub fn options(&self, model: String) -> OperatorOptions {
        OperatorOptions { model: PathBuf::from(model), card: None, threads: self.threads.max(1), library: self.library.as_ref().map(PathBuf::from) }
    }
}

/// Load (once per process) the ONNX Runtime library; returns {"library", "version"}.
#[pyfunction]
#[pyo3(signature = (library=None))]
pub fn runtime_info<'py>(py: Python<'py>, library: Option<String>) -> PyResult<Bound<'py, PyDict>> {
    let info = py.detach(|| neural::init(library.as_deref().map(std::path::Path::new))).py(py)?;
    let d = PyDict::new(py);
    d.set_item("library", info.library.display().to_string())?;
    d.set_item("version", info.version)?;
    Ok(d)
}

/// An exported operator run by nop-core's ONNX Runtime session (the one the
/// closed loop uses), for parity checks and latency measurements.
#[pyclass(name = "Operator", module = "nop._core", frozen)]
pub struct PyOperator {
    // A session serves one evaluation at a time; any thread may hold it.
    inner: std::sync::Mutex<OnnxOperator>,
}

impl PyOperator {
    fn lock(&self) -> std::sync::MutexGuard<'_, OnnxOperator> {
        // A panic cannot leave the session half-updated: its buffers are rewritten per call.
        self.inner.lock().unwrap_or_else(|poisoned| poisoned.into_inner())
    }
}

#[pymethods]
impl PyOperator {
    #[new]
    #[pyo3(signature = (model, threads=1, library=None))]
    fn new(py: Python<'_>, model: String, threads: usize, library: Option<String>) -> PyResult<Self> {
        let spec = NeuralSpec { model: None, threads, library };
        let options = spec.options(model);
        nop_core::sim::config::check_threads("threads", threads).py(py)?;
        let options = OperatorOptions { threads, ..options };
        let inner = py.detach(|| OnnxOperator::load(&options)).py(py)?;
        Ok(PyOperator { inner: std::sync::Mutex::new(inner) })
    }

    /// 1 (M̂) or 2 (P̂).
    #[getter]
    fn case(&self) -> u8 {
        self.lock().card.case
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

    /// Delay steps N (rows of the input history).
    #[getter]
    fn delay_steps(&self) -> usize {
        self.lock().card.delay_steps
    }

    /// Trajectory points H + 1 (case 1).
    #[getter]
    fn horizon_points(&self) -> usize {
        self.lock().card.horizon_points
    }

    /// One evaluation: measurement (2nv,), input_history (N, nv), reference
    /// (H+1, 3nv) for case 1; returns (2nv,) for case 2, (H+1, 2nv) for case 1.
    #[pyo3(signature = (measurement, input_history, reference=None))]
    fn evaluate<'py>(
        &self,
        py: Python<'py>,
        measurement: &Bound<'py, PyAny>,
        input_history: &Bound<'py, PyAny>,
        reference: Option<&Bound<'py, PyAny>>,
    ) -> PyResult<Bound<'py, PyAny>> {
        let card = self.lock().card.clone();
        let (n, w) = (card.nv, 2 * card.nv);
        let m = read_rows(py, measurement, "measurement", w)?;
        if m.batched {
            return Err(crate::errors::raise(py, "ShapeError", format!("measurement has {} rows, expected one vector ({w},)", m.rows), &[]));
        }
        let h = read_rows(py, input_history, "input_history", n)?;
        if h.rows != card.delay_steps {
            return Err(crate::errors::raise(py, "ShapeError", format!("input_history has {} rows, expected N = {}", h.rows, card.delay_steps), &[]));
        }
        let r = match (card.case, reference) {
            (1, Some(r)) => {
                let r = read_rows(py, r, "reference", 3 * n)?;
                if r.rows != card.horizon_points {
                    return Err(crate::errors::raise(py, "ShapeError", format!("reference has {} rows, expected H + 1 = {}", r.rows, card.horizon_points), &[]));
                }
                r.values
            }
            (1, None) => return Err(crate::errors::raise(py, "ShapeError", "a case-1 model needs reference (H+1, 3nv)".into(), &[])),
            (_, Some(_)) => return Err(crate::errors::raise(py, "ShapeError", "a case-2 model takes no reference".into(), &[])),
            (_, None) => Vec::new(),
        };
        let shape: Vec<usize> = if card.case == 1 { vec![card.horizon_points, w] } else { vec![w] };
        let mut out = vec![0.0; shape.iter().product()];
        py.detach(|| self.lock().evaluate(&m.values, &h.values, &r, &mut out)).py(py)?;
        to_numpy(py, out, &shape)
    }

    /// Seconds per evaluation, `samples` timings after `warmup` untimed calls,
    /// on a fixed input (cost does not depend on the values).
    #[pyo3(signature = (samples=1000, warmup=100))]
    fn time<'py>(&self, py: Python<'py>, samples: usize, warmup: usize) -> PyResult<Bound<'py, PyArray1<f64>>> {
        let card = self.lock().card.clone();
        let (n, w) = (card.nv, 2 * card.nv);
        let m = vec![0.01; w];
        let h = vec![0.0; card.delay_steps * n];
        let r = if card.case == 1 { vec![0.0; card.horizon_points * 3 * n] } else { Vec::new() };
        let mut out = vec![0.0; if card.case == 1 { card.horizon_points * w } else { w }];
        let times = py
            .detach(|| -> nop_core::Result<Vec<f64>> {
                let mut inner = self.lock();
                for _ in 0..warmup {
                    inner.evaluate(&m, &h, &r, &mut out)?;
                }
                (0..samples)
                    .map(|_| {
                        let start = Instant::now();
                        inner.evaluate(std::hint::black_box(&m), &h, &r, &mut out)?;
                        Ok(start.elapsed().as_secs_f64())
                    })
                    .collect()
            })
            .py(py)?;
        Ok(PyArray1::from_vec(py, times))
    }

    fn __repr__(&self) -> String {
        let inner = self.lock();
        format!("Operator(case={}, path={:?}, threads={})", inner.card.case, inner.path().display().to_string(), inner.threads())
    }
}
