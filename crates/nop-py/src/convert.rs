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
