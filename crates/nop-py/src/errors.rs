//! Map nop-core's typed error onto the Python hierarchy in `nop.errors`.

use nop_core::NopError;
use pyo3::exceptions::PyKeyboardInterrupt;
use pyo3::prelude::*;
use pyo3::BoundObject;

/// Build an instance of `nop.errors.<class>` with `message` and attributes.
pub fn raise(py: Python<'_>, class: &str, message: String, attrs: &[(&str, Py<PyAny>)]) -> PyErr {
    let build = || -> PyResult<PyErr> {
        let cls = py.import("nop.errors")?.getattr(class)?;
        let err = cls.call1((message.clone(),))?;
        for (k, v) in attrs {
            err.setattr(*k, v.bind(py))?;
        }
        Ok(PyErr::from_value(err))
    };
    build().unwrap_or_else(|e| e)
}

fn obj<'py, T: IntoPyObject<'py>>(py: Python<'py>, v: T) -> Py<PyAny> {
    v.into_pyobject(py).map(|b| b.into_any().unbind()).unwrap_or_else(|_| py.None())
}

/// Convert a core error into the matching Python exception.
pub fn to_py(py: Python<'_>, e: NopError) -> PyErr {
    let msg = e.to_string();
    match e {
        NopError::Urdf { source_name, message } => raise(py, "UrdfError", msg, &[("source", obj(py, source_name)), ("detail", obj(py, message))]),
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
        NopError::Runtime { library, message } => raise(py, "RuntimeLibraryError", msg, &[("library", obj(py, library)), ("detail", obj(py, message))]),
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

