//! Python values to and from the JSON values of nop-core's parameter structs
//! (the core parses and checks them; this only converts).

use pyo3::prelude::*;
use pyo3::types::{PyBool, PyDict, PyFloat, PyInt, PyList, PyString, PyTuple};
use serde_json::{Map, Value};

use crate::errors::config_error;
use crate::sim::PySampling;

/// A Python value as JSON; `field` names it in errors. Non-finite floats are refused.
pub fn to_json(py: Python<'_>, field: &str, obj: &Bound<'_, PyAny>) -> PyResult<Value> {
    if obj.is_none() {
        return Ok(Value::Null);
    }
    if let Ok(b) = obj.cast::<PyBool>() {
        return Ok(Value::Bool(b.is_true()));
    }
    if obj.is_instance_of::<PyInt>() {
        if let Ok(i) = obj.extract::<i64>() {
            return Ok(Value::from(i));
        }
        if let Ok(u) = obj.extract::<u64>() {
            return Ok(Value::from(u));
        }
        return Err(config_error(py, field, obj.repr()?, "an integer within 64 bits"));
    }
    if obj.is_instance_of::<PyFloat>() {
        let x: f64 = obj.extract()?;
        return serde_json::Number::from_f64(x).map(Value::Number).ok_or_else(|| config_error(py, field, x, "a finite number"));
    }
    if let Ok(s) = obj.cast::<PyString>() {
        return Ok(Value::String(s.to_str()?.to_string()));
    }
    if let Ok(s) = obj.cast::<PySampling>() {
        return serde_json::to_value(&s.get().inner).map_err(|e| config_error(py, field, "a Sampling", &e.to_string()));
    }
    if let Ok(d) = obj.cast::<PyDict>() {
        return Ok(Value::Object(dict_to_map(py, d, Some(field))?));
    }
    if obj.is_instance_of::<PyList>() || obj.is_instance_of::<PyTuple>() {
        return obj.try_iter()?.map(|item| to_json(py, field, &item?)).collect::<PyResult<Vec<_>>>().map(Value::Array);
    }
    // NumPy scalars and arrays.
    if obj.hasattr("tolist")? {
        let plain = obj.call_method0("tolist")?;
        if !plain.is(obj) {
            return to_json(py, field, &plain);
        }
    }
    Err(config_error(py, field, obj.repr()?, &format!("a number, a bool, a string or a list, not {}", obj.get_type().name()?)))
}

/// A dict of keyword arguments (or nested values) as a JSON object.
pub fn dict_to_map(py: Python<'_>, d: &Bound<'_, PyDict>, parent: Option<&str>) -> PyResult<Map<String, Value>> {
    let mut map = Map::new();
    for (k, v) in d.iter() {
        let key: String = k.extract().map_err(|_| {
            config_error(py, parent.unwrap_or("config"), k.repr().map(|r| r.to_string()).unwrap_or_default(), "string keys")
        })?;
        let name = match parent {
            Some(p) => format!("{p}.{key}"),
            None => key.clone(),
        };
        map.insert(key, to_json(py, &name, &v)?);
    }
    Ok(map)
}

/// A parameter struct of the core as a dict of plain Python values (its JSON fields).
pub fn to_py<'py, T: nop_core::params::Params>(py: Python<'py>, value: &T) -> PyResult<Bound<'py, PyAny>> {
    from_json(py, &Value::Object(value.to_map()))
}

/// JSON as plain Python values (dicts, lists, floats, ints, bools, strings, None).
pub fn from_json<'py>(py: Python<'py>, v: &Value) -> PyResult<Bound<'py, PyAny>> {
    Ok(match v {
        Value::Null => py.None().into_bound(py),
        Value::Bool(b) => PyBool::new(py, *b).to_owned().into_any(),
        Value::Number(n) => match (n.as_u64(), n.as_i64()) {
            (Some(u), _) => u.into_pyobject(py)?.into_any(),
            (_, Some(i)) => i.into_pyobject(py)?.into_any(),
            _ => n.as_f64().unwrap_or(f64::NAN).into_pyobject(py)?.into_any(),
        },
        Value::String(s) => s.into_pyobject(py)?.into_any(),
        Value::Array(a) => PyList::new(py, a.iter().map(|x| from_json(py, x)).collect::<PyResult<Vec<_>>>()?)?.into_any(),
        Value::Object(m) => {
            let d = PyDict::new(py);
            for (k, x) in m {
                d.set_item(k, from_json(py, x)?)?;
            }
            d.into_any()
        }
    })
}

/// A parameter field's value as Python sees it.
pub trait FieldToPy {
    fn to_py<'py>(&self, py: Python<'py>) -> PyResult<Bound<'py, PyAny>>;
}

macro_rules! plain_field {
    ($($t:ty),*) => {$(
        impl FieldToPy for $t {
            fn to_py<'py>(&self, py: Python<'py>) -> PyResult<Bound<'py, PyAny>> {
                Ok(self.clone().into_pyobject(py)?.into_any())
            }
        }
    )*};
}
plain_field!(f64, usize, Vec<f64>);

impl FieldToPy for bool {
    fn to_py<'py>(&self, py: Python<'py>) -> PyResult<Bound<'py, PyAny>> {
        Ok(PyBool::new(py, *self).to_owned().into_any())
    }
}

impl FieldToPy for [f64; 2] {
    fn to_py<'py>(&self, py: Python<'py>) -> PyResult<Bound<'py, PyAny>> {
        Ok(PyTuple::new(py, self)?.into_any())
    }
}

impl FieldToPy for nop_core::sim::Sampling {
    fn to_py<'py>(&self, py: Python<'py>) -> PyResult<Bound<'py, PyAny>> {
        Ok(Bound::new(py, PySampling { inner: self.clone() })?.into_any())
    }
}

impl FieldToPy for nop_core::sim::DelayVariation {
    fn to_py<'py>(&self, py: Python<'py>) -> PyResult<Bound<'py, PyAny>> {
        // A dict, as the field is written in files: {"kind": "sinusoid", "amplitude": ..., ...}.
        let value = serde_json::to_value(self).map_err(|e| pyo3::exceptions::PyValueError::new_err(e.to_string()))?;
        from_json(py, &value)
    }
}

/// A seed: an integer in [0, 2⁶⁴) (the core's u64), else `ConfigError`.
pub fn seed(py: Python<'_>, obj: &Bound<'_, PyAny>) -> PyResult<u64> {
    if obj.is_instance_of::<PyBool>() || !obj.hasattr("__index__")? {
        return Err(config_error(py, "seed", obj.repr()?, "an integer in [0, 2**64)"));
    }
    obj.call_method0("__index__")?
        .extract::<u64>()
        .map_err(|_| config_error(py, "seed", obj.repr().map(|r| r.to_string()).unwrap_or_default(), "an integer in [0, 2**64)"))
}

/// Typed arguments: a wrong type, a negative count or a non-finite time is a nop error naming
/// the argument (a `ConfigError` for what configures, an `InputError` for a call's time), never
/// PyO3's bare `TypeError`/`OverflowError`. The argument's name is the type's.
mod args {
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

    impl Named for crate::robot::PyRobot {
        const ARG: &'static str = "robot";
        const EXPECTED: &'static str = "a nop.Robot (nop.Robot.xarm6(), nop.Robot.from_urdf(path))";
    }

    impl Named for crate::params::PyConfig {
        const ARG: &'static str = "config";
        const EXPECTED: &'static str = "a nop.Config (nop.Config(), nop.Config.load(path))";
    }

    impl Named for crate::sim::PySampling {
        const ARG: &'static str = "sampling";
        const EXPECTED: &'static str = "a nop.Sampling (nop.Sampling.paper(), nop.Sampling.uniform(h))";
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
}

pub use args::{Arg, Dt, LockedJoints, NumEnvs, PathArg, Threads, Time, H};
