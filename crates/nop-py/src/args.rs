//! Typed arguments: a wrong type, a negative count or a non-finite time is a nop error naming
//! the argument (a `ConfigError` for what configures, an `InputError` for a call's time), never
//! PyO3's bare `TypeError`/`OverflowError`. The argument's name is the type's; a class passed
//! as an argument says its name and what is expected by implementing [`Named`] beside it.

use std::ops::Deref;

use pyo3::prelude::*;
use pyo3::types::{PyBool, PyFloat, PyInt};
use pyo3::{Borrowed, PyClass};

use crate::errors::{config_error, to_py};

/// An integer argument `name` in `min..=max`.
fn count(obj: &Bound<'_, PyAny>, name: &str, min: usize, max: usize) -> PyResult<usize> {
    let py = obj.py();
    let expected = format!("an integer in {min}..={max}");
    if obj.is_instance_of::<PyBool>() || !obj.hasattr("__index__")? {
        return Err(config_error(py, name, obj.repr()?, &format!("{expected}, not {}", obj.get_type().name()?)));
    }
    let value: i128 = obj.call_method0("__index__")?.extract().map_err(|_| config_error(py, name, "a huge integer", &expected))?;
    match usize::try_from(value) {
        Ok(v) if (min..=max).contains(&v) => Ok(v),
        _ => Err(config_error(py, name, value, &expected)),
    }
}

/// A real-number argument (a Python or NumPy int or float; not a bool or a string).
fn real(obj: &Bound<'_, PyAny>) -> Option<f64> {
    if obj.is_instance_of::<PyBool>() {
        return None;
    }
    if obj.is_instance_of::<PyFloat>() || obj.is_instance_of::<PyInt>() || obj.hasattr("__float__").unwrap_or(false) {
        return obj.extract::<f64>().ok();
    }
    None
}

/// `threads`: worker threads, 1..=`nop_core::limits::MAX_THREADS`.
pub struct Threads(pub usize);

impl<'a, 'py> FromPyObject<'a, 'py> for Threads {
    type Error = PyErr;
    fn extract(obj: Borrowed<'a, 'py, PyAny>) -> PyResult<Self> {
        count(&obj, "threads", 1, nop_core::limits::MAX_THREADS).map(Threads)
    }
}

/// `num_envs`: environments, 1..=`nop_core::limits::MAX_STEPS` (the core checks their memory).
pub struct NumEnvs(pub usize);

impl<'a, 'py> FromPyObject<'a, 'py> for NumEnvs {
    type Error = PyErr;
    fn extract(obj: Borrowed<'a, 'py, PyAny>) -> PyResult<Self> {
        count(&obj, "num_envs", 1, nop_core::limits::MAX_STEPS).map(NumEnvs)
    }
}

/// `t`: a time, s, a real number (the core checks that it is finite and in range).
pub struct Time(pub f64);

impl<'a, 'py> FromPyObject<'a, 'py> for Time {
    type Error = PyErr;
    fn extract(obj: Borrowed<'a, 'py, PyAny>) -> PyResult<Self> {
        match real(&obj) {
            Some(t) => Ok(Time(t)),
            None => Err(to_py(
                obj.py(),
                nop_core::NopError::input("t", format!("a time in seconds (a number), got {} {}", obj.get_type().name()?, obj.repr()?)),
            )),
        }
    }
}

/// `dt` or `h`: a step, s, a real number (the core checks its range).
pub struct Seconds<const NAME: char>(pub f64);

/// A step `dt`, s.
pub type Dt = Seconds<'d'>;
/// A sampling interval `h`, s.
pub type H = Seconds<'h'>;

impl<'a, 'py, const NAME: char> FromPyObject<'a, 'py> for Seconds<NAME> {
    type Error = PyErr;
    fn extract(obj: Borrowed<'a, 'py, PyAny>) -> PyResult<Self> {
        let name = if NAME == 'd' { "dt" } else { "h" };
        real(&obj).map(Seconds).ok_or_else(|| {
            config_error(obj.py(), name, obj.repr().map(|r| r.to_string()).unwrap_or_default(), "a step in seconds (a number)")
        })
    }
}

/// `path`: a file path (a str or an os.PathLike).
pub struct PathArg(pub std::path::PathBuf);

impl<'a, 'py> FromPyObject<'a, 'py> for PathArg {
    type Error = PyErr;
    fn extract(obj: Borrowed<'a, 'py, PyAny>) -> PyResult<Self> {
        obj.extract::<std::path::PathBuf>().map(PathArg).map_err(|_| {
            let got = obj.repr().map(|r| r.to_string()).unwrap_or_default();
            config_error(obj.py(), "path", got, "a file path (a str or an os.PathLike)")
        })
    }
}

/// `locked_joints`: {joint name: value (rad or m)}.
pub struct LockedJoints(pub Vec<(String, f64)>);

impl<'a, 'py> FromPyObject<'a, 'py> for LockedJoints {
    type Error = PyErr;
    fn extract(obj: Borrowed<'a, 'py, PyAny>) -> PyResult<Self> {
        obj.extract::<std::collections::BTreeMap<String, f64>>().map(|m| LockedJoints(m.into_iter().collect())).map_err(|_| {
            let got = obj.repr().map(|r| r.to_string()).unwrap_or_default();
            config_error(obj.py(), "locked_joints", got, "a dict {joint name: value in rad or m}")
        })
    }
}

/// A nop object passed as an argument: the name it is passed as and what it should be.
pub trait Named {
    /// The argument's name.
    const ARG: &'static str;
    /// What is expected, for the error.
    const EXPECTED: &'static str;
}

/// A nop object argument, borrowed; a wrong type is a `ConfigError` naming the argument.
pub struct Arg<'py, T: PyClass>(pub PyRef<'py, T>);

impl<'a, 'py, T: PyClass + Named> FromPyObject<'a, 'py> for Arg<'py, T> {
    type Error = PyErr;
    fn extract(obj: Borrowed<'a, 'py, PyAny>) -> PyResult<Self> {
        match obj.extract::<PyRef<'py, T>>() {
            Ok(r) => Ok(Arg(r)),
            Err(_) => Err(config_error(obj.py(), T::ARG, obj.repr()?, &format!("{}, not {}", T::EXPECTED, obj.get_type().name()?))),
        }
    }
}

impl<T: PyClass> Deref for Arg<'_, T> {
    type Target = T;
    fn deref(&self) -> &T {
        &self.0
    }
}
