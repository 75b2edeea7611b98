//! NumPy in, NumPy out: conversion and shape checks for the bindings.

use numpy::{PyArray1, PyArrayMethods, PyReadonlyArrayDyn, PyUntypedArrayMethods};
use pyo3::prelude::*;

use crate::errors::{raise, shape_error};

/// A float64 input of shape `(width,)` or `(rows, width)`, copied row-major.
pub struct Rows {
    pub values: Vec<f64>,
    pub rows: usize,
    pub batched: bool,
}

/// Convert any real array-like to float64, refusing complex, object and text data.
fn as_f64<'py>(py: Python<'py>, obj: &Bound<'py, PyAny>, what: &str) -> PyResult<PyReadonlyArrayDyn<'py, f64>> {
    if let Ok(a) = obj.extract::<PyReadonlyArrayDyn<'py, f64>>() {
        return Ok(a);
    }
    let np = py.import("numpy")?;
    let arr = np
        .call_method1("asarray", (obj,))
        .map_err(|e| shape_error(py, what, "a real array of float64".into(), format!("an object numpy cannot read ({e})")))?;
    let dtype = arr.getattr("dtype")?;
    let kind: String = dtype.getattr("kind")?.extract()?;
    if !matches!(kind.as_str(), "b" | "i" | "u" | "f") {
        return Err(shape_error(py, what, "real numbers (float64)".into(), format!("dtype {}", dtype.str()?)));
    }
    arr.call_method1("astype", ("float64",))?.extract::<PyReadonlyArrayDyn<'py, f64>>()
}

/// Read `obj` as `(width,)` or `(rows, width)` float64 with finite values.
pub fn read_rows(py: Python<'_>, obj: &Bound<'_, PyAny>, what: &str, width: usize) -> PyResult<Rows> {
    let arr = as_f64(py, obj, what)?;
    let shape = arr.shape().to_vec();
    let (rows, batched) = match shape.as_slice() {
        [w] if *w == width => (1, false),
        [r, w] if *w == width => (*r, true),
        _ => return Err(shape_error(py, what, format!("({width},) or (N, {width})"), format!("{shape:?}"))),
    };
    // The raw slice only when it is in row-major order: a Fortran-ordered or
    // transposed array is contiguous too, but its memory is column-major.
    let values: Vec<f64> = match (arr.is_c_contiguous(), arr.as_slice()) {
        (true, Ok(s)) => s.to_vec(),
        _ => arr.as_array().iter().copied().collect(),
    };
    if let Some(k) = values.iter().position(|v| !v.is_finite()) {
        let index = if batched { format!("[{}, {}]", k / width, k % width) } else { format!("[{k}]") };
        return Err(raise(py, "InputError", format!("{what}{index} is {}, expected a finite number", values[k]), &[]));
    }
    Ok(Rows { values, rows, batched })
}

/// A float64 input of shape `trailing` (one item) or `(B, *trailing)` (a batch), row-major.
pub struct Batch {
    pub values: Vec<f64>,
    /// `None` for one item, `Some(B)` for a batch.
    pub batch: Option<usize>,
}

/// Read `obj` as one item of shape `trailing` or a batch `(B, *trailing)`, with finite values.
pub fn read_array(py: Python<'_>, obj: &Bound<'_, PyAny>, what: &str, trailing: &[usize]) -> PyResult<Batch> {
    let arr = as_f64(py, obj, what)?;
    let shape = arr.shape().to_vec();
    let batch = if shape == trailing {
        None
    } else if shape.len() == trailing.len() + 1 && shape[1..] == *trailing {
        Some(shape[0])
    } else {
        let dims = trailing.iter().map(|d| d.to_string()).collect::<Vec<_>>().join(", ");
        return Err(shape_error(py, what, format!("({dims}) or (B, {dims})"), format!("{shape:?}")));
    };
    let values: Vec<f64> = match (arr.is_c_contiguous(), arr.as_slice()) {
        (true, Ok(s)) => s.to_vec(),
        _ => arr.as_array().iter().copied().collect(),
    };
    if let Some(k) = values.iter().position(|v| !v.is_finite()) {
        return Err(raise(py, "InputError", format!("{what} (flat index {k}) is {}, expected a finite number", values[k]), &[]));
    }
    Ok(Batch { values, batch })
}

/// Check that several inputs agree on batching and row count.
pub fn same_rows(py: Python<'_>, inputs: &[(&str, &Rows)]) -> PyResult<(usize, bool)> {
    let (first_name, first) = inputs[0];
    for (name, r) in &inputs[1..] {
        if r.batched != first.batched || r.rows != first.rows {
            let desc = |r: &Rows| if r.batched { format!("{} rows", r.rows) } else { "a single vector".to_string() };
            return Err(shape_error(py, name, format!("the same as {first_name} ({})", desc(first)), desc(r)));
        }
    }
    Ok((first.rows, first.batched))
}

/// Wrap a row-major buffer as an array of the given shape.
pub fn to_numpy<'py>(py: Python<'py>, values: Vec<f64>, shape: &[usize]) -> PyResult<Bound<'py, PyAny>> {
    let flat = PyArray1::from_vec(py, values);
    Ok(flat.reshape(shape.to_vec())?.into_any())
}
