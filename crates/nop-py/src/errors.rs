//! The exception hierarchy of nop, created here (the one definition), and the
//! mapping of nop-core's typed error onto it. `nop.errors` re-exports it.

use nop_core::NopError;
use pyo3::exceptions::PyKeyboardInterrupt;
use pyo3::prelude::*;
use pyo3::sync::PyOnceLock;
use pyo3::types::{PyDict, PyTuple, PyType};
use pyo3::BoundObject;

/// (class, builtin base besides `NopError`, docstring). `NopError` itself is first.
const HIERARCHY: &[(&str, &str, &str)] = &[
    ("NopError", "Exception", "Base class of every error nop raises. Attribute: ``detail`` where the core gave one."),
    ("UrdfError", "ValueError", "A robot description that cannot be read or is not a supported tree.\n\nAttributes: ``source`` (the file, or ``\"<string>\"``), ``detail``."),
    ("ShapeError", "ValueError", "An array of the wrong shape, length or dtype.\n\nAttributes: ``what`` (the argument), ``expected``, ``got``."),
    ("InputError", "ValueError", "An input value that cannot be used (NaN, infinity, or beyond what the computation represents).\n\nAttributes: ``what``, ``detail``."),
    ("ConfigError", "ValueError", "An invalid parameter value.\n\nAttributes: ``field``, ``value``, ``expected``."),
    ("DivergenceError", "RuntimeError", "A simulation that diverged.\n\nAttributes: ``time`` (s), ``step``, ``detail``."),
    ("NopIOError", "OSError", "A file that cannot be read or written.\n\nAttributes: ``path``, ``detail``."),
    (
        "RuntimeLibraryError",
        "ImportError",
        "The ONNX Runtime library is missing, cannot be loaded or is too old.\n\nAttributes: ``library`` (the path tried), ``detail``. Fix: ``pip install onnxruntime`` or set ``ORT_DYLIB_PATH`` to ``libonnxruntime.so.*``.",
    ),
    ("ModelError", "ValueError", "A neural operator file (.onnx or its model card) that cannot be used, or one that does not fit the simulation.\n\nAttributes: ``path``, ``detail``."),
];

static CLASSES: PyOnceLock<Vec<Py<PyType>>> = PyOnceLock::new();

fn build(py: Python<'_>) -> PyResult<Vec<Py<PyType>>> {
    let builtins = py.import("builtins")?;
    let type_ = builtins.getattr("type")?;
    let mut classes: Vec<Py<PyType>> = Vec::new();
    for (name, base, doc) in HIERARCHY {
        let builtin = builtins.getattr(*base)?;
        let bases = match classes.first() {
            Some(root) => PyTuple::new(py, [root.bind(py).clone().into_any(), builtin])?,
            None => PyTuple::new(py, [builtin])?,
        };
        let namespace = PyDict::new(py);
        namespace.set_item("__doc__", *doc)?;
        namespace.set_item("__module__", "nop.errors")?;
        classes.push(type_.call1((*name, bases, namespace))?.cast_into::<PyType>()?.unbind());
    }
    Ok(classes)
}

/// Create the classes (once) and add them to the module.
pub fn register(m: &Bound<'_, PyModule>) -> PyResult<()> {
    let py = m.py();
    let classes = CLASSES.get_or_try_init(py, || build(py))?;
    for ((name, _, _), class) in HIERARCHY.iter().zip(classes) {
        m.add(*name, class.bind(py))?;
    }
    Ok(())
}

/// The class `name` of the hierarchy.
pub fn class<'py>(py: Python<'py>, name: &str) -> PyResult<Bound<'py, PyType>> {
    let classes = CLASSES.get_or_try_init(py, || build(py))?;
    let i = HIERARCHY.iter().position(|(n, _, _)| *n == name).unwrap_or(0);
    Ok(classes[i].bind(py).clone())
}

/// An instance of the class `name` with `message` and attributes.
pub fn raise(py: Python<'_>, name: &str, message: String, attrs: &[(&str, Py<PyAny>)]) -> PyErr {
    let made = || -> PyResult<PyErr> {
        let err = class(py, name)?.call1((message.clone(),))?;
        for (k, v) in attrs {
            err.setattr(*k, v.bind(py))?;
        }
        Ok(PyErr::from_value(err))
    };
    made().unwrap_or_else(|e| e)
}

/// A Python object from a Rust value (None when it cannot be converted).
pub fn obj<'py, T: IntoPyObject<'py>>(py: Python<'py>, v: T) -> Py<PyAny> {
    v.into_pyobject(py).map(|b| b.into_any().unbind()).unwrap_or_else(|_| py.None())
}

/// `ConfigError` naming `field`, its value and what was expected.
pub fn config_error(py: Python<'_>, field: &str, value: impl std::fmt::Display, expected: &str) -> PyErr {
    to_py(py, NopError::config(field, value, expected))
}

/// `ShapeError` on argument `what`.
pub fn shape_error(py: Python<'_>, what: &str, expected: String, got: String) -> PyErr {
    let message = format!("{what} has shape {got}, expected {expected}");
    raise(py, "ShapeError", message, &[("what", obj(py, what)), ("expected", obj(py, expected)), ("got", obj(py, got))])
}

/// Convert a core error into the matching Python exception.
pub fn to_py(py: Python<'_>, e: NopError) -> PyErr {
    let msg = e.to_string();
    match e {
        NopError::Urdf { source_name, message } => {
            raise(py, "UrdfError", msg, &[("source", obj(py, source_name)), ("detail", obj(py, message))])
        }
        NopError::Shape { what, expected, got } => {
            raise(py, "ShapeError", msg, &[("what", obj(py, what)), ("expected", obj(py, expected)), ("got", obj(py, got))])
        }
        NopError::Config { field, value, expected } => {
            raise(py, "ConfigError", msg, &[("field", obj(py, field)), ("value", obj(py, value)), ("expected", obj(py, expected))])
        }
        NopError::Divergence { time, step, message } => {
            raise(py, "DivergenceError", msg, &[("time", obj(py, time)), ("step", obj(py, step)), ("detail", obj(py, message))])
        }
        NopError::Io { path, message } => raise(py, "NopIOError", msg, &[("path", obj(py, path)), ("detail", obj(py, message))]),
        NopError::Runtime { library, message } => {
            raise(py, "RuntimeLibraryError", msg, &[("library", obj(py, library)), ("detail", obj(py, message))])
        }
        NopError::Model { path, message } => raise(py, "ModelError", msg, &[("path", obj(py, path)), ("detail", obj(py, message))]),
        NopError::Input { what, message } => raise(py, "InputError", msg, &[("what", obj(py, what)), ("detail", obj(py, message))]),
        NopError::Internal { message } => raise(py, "NopError", msg, &[("detail", obj(py, message))]),
        NopError::Interrupted => PyKeyboardInterrupt::new_err("interrupted"),
    }
}

/// Extension trait: `result.py(py)?` turns a core result into a Python one.
pub trait IntoPyResult<T> {
    fn py(self, py: Python<'_>) -> PyResult<T>;
}

impl<T> IntoPyResult<T> for nop_core::Result<T> {
    fn py(self, py: Python<'_>) -> PyResult<T> {
        self.map_err(|e| to_py(py, e))
    }
}
