//! The typed error of nop-core. The Python bindings map each variant onto one
//! exception class under `nop.NopError`.

use std::fmt::Debug;
use std::path::Path;

use thiserror::Error;

/// Everything that can go wrong in nop-core, with enough context to act on.
#[derive(Debug, Error, Clone, PartialEq)]
pub enum NopError {
    /// A robot description that cannot be read or is not a supported tree.
    #[error("URDF error in {source_name}: {message}")]
    Urdf {
        /// The file (or `<string>`) the description came from.
        source_name: String,
        /// What is wrong, naming the joint or link.
        message: String,
    },
    /// An array of the wrong length or shape.
    #[error("shape error: {what} has length {got}, expected {expected}")]
    Shape {
        /// Which argument.
        what: String,
        /// The length required.
        expected: usize,
        /// The length given.
        got: usize,
    },
    /// An invalid parameter value.
    #[error("config error: {field} = {value}: {expected}")]
    Config {
        /// The parameter's name.
        field: String,
        /// The offending value, as text.
        value: String,
        /// What would have been valid.
        expected: String,
    },
    /// A simulation that blew up, with when and where.
    #[error("divergence at t = {time:.4} s (step {step}): {message}")]
    Divergence {
        /// Simulation time of the failure, seconds.
        time: f64,
        /// Step index of the failure.
        step: usize,
        /// What diverged (which state component, which value).
        message: String,
    },
    /// An I/O failure, with the path.
    #[error("I/O error on {path}: {message}")]
    Io {
        /// The file involved.
        path: String,
        /// The system's message.
        message: String,
    },
    /// The ONNX Runtime shared library is missing, unloadable or too old.
    #[error("ONNX Runtime library {library}: {message}")]
    Runtime {
        /// The library path tried (or where it was searched for).
        library: String,
        /// What went wrong and how to fix it.
        message: String,
    },
    /// A neural operator file (ONNX model or model card) that cannot be used.
    #[error("model error in {path}: {message}")]
    Model {
        /// The .onnx or .json file at fault.
        path: String,
        /// What is wrong with it.
        message: String,
    },
    /// An input whose result cannot be represented (finite but so large that
    /// the computation overflows to infinity or NaN), naming where.
    #[error("input error: {what}: {message}")]
    Input {
        /// The function and row, or the argument.
        what: String,
        /// What went wrong and what would be valid.
        message: String,
    },
    /// An internal failure (a panic in a worker): a bug to report, with its message.
    #[error("internal error (please report it): {message}")]
    Internal {
        /// The panic's message.
        message: String,
    },
    /// The user interrupted a long computation (Ctrl-C).
    #[error("interrupted")]
    Interrupted,
}

/// One constructor per variant that carries text, so that every module words
/// its errors the same way instead of keeping a private helper.
impl NopError {
    /// A [`NopError::Config`]: parameter `field` = `value` is invalid, `expected`
    /// says what would be valid. The value is written with `Display`.
    pub fn config(field: impl Into<String>, value: impl ToString, expected: impl Into<String>) -> NopError {
        NopError::Config { field: field.into(), value: value.to_string(), expected: expected.into() }
    }

    /// [`NopError::config`] with the value written with `Debug`, for values
    /// that have no `Display` (arrays) or read better quoted (names).
    pub fn config_debug(field: impl Into<String>, value: impl Debug, expected: impl Into<String>) -> NopError {
        NopError::Config { field: field.into(), value: format!("{value:?}"), expected: expected.into() }
    }

    /// A [`NopError::Urdf`] about the description from `source_name` (a path or `<string>`).
    pub fn urdf(source_name: impl Into<String>, message: impl Into<String>) -> NopError {
        NopError::Urdf { source_name: source_name.into(), message: message.into() }
    }

    /// A [`NopError::Model`] about the operator file (.onnx or card) at `path`.
    pub fn model(path: &Path, message: impl Into<String>) -> NopError {
        NopError::Model { path: path.display().to_string(), message: message.into() }
    }

    /// A [`NopError::Io`] on `path` (a `Path`, or its text).
    pub fn io(path: impl AsRef<Path>, message: impl Into<String>) -> NopError {
        NopError::Io { path: path.as_ref().display().to_string(), message: message.into() }
    }

    /// A [`NopError::Runtime`] about the ONNX Runtime `library` (a path, or where it was searched for).
    pub fn runtime(library: impl Into<String>, message: impl Into<String>) -> NopError {
        NopError::Runtime { library: library.into(), message: message.into() }
    }

    /// A [`NopError::Input`]: the input `what` (function and row, or argument) cannot be represented.
    pub fn input(what: impl Into<String>, message: impl Into<String>) -> NopError {
        NopError::Input { what: what.into(), message: message.into() }
    }
}

/// Result alias used throughout nop-core.
pub type Result<T> = std::result::Result<T, NopError>;

/// Check that a slice has the required length.
#[inline]
pub fn check_len(what: &str, got: usize, expected: usize) -> Result<()> {
    if got == expected {
        Ok(())
    } else {
        Err(NopError::Shape { what: what.to_string(), expected, got })
    }
}

/// Check that every value of `x` is finite; the error names `what` and the first bad index.
#[inline]
pub fn check_finite(what: &str, x: &[f64]) -> Result<()> {
    match x.iter().position(|v| !v.is_finite()) {
        None => Ok(()),
        Some(i) => Err(NopError::input(what, format!("finite values, got {} at index {i}", x[i]))),
    }
}
