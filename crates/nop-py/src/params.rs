//! `nop.Config` and `nop.RolloutOptions`: nop-core's parameter structs as
//! immutable Python classes. Their properties are generated from the core's
//! field lists (`sim_config_fields!`, `rollout_options_fields!`); parsing,
//! defaults, checks and the TOML/YAML/JSON forms are the core's.

use std::path::PathBuf;

use nop_core::rollouts::RolloutOptions;
use nop_core::sim::SimConfig;
use nop_core::system::{System, Unicycle, UnicycleParams};
use nop_core::Params;
use pyo3::prelude::*;
use pyo3::types::{PyDict, PyList, PyTuple};

use crate::convert::{dict_to_map, from_json, FieldToPy};
use crate::errors::IntoPyResult;
use crate::robot::PyRobot;

/// Declare a frozen Python class over a core parameter struct, with one
/// property per field of its list and `extra` methods.
macro_rules! params_class {
    ({ $py:ident, $rust:ty, $pyname:literal, { $($extra:tt)* } }
     $( $(#[doc = $doc:literal])* $field:ident : $ty:ty = $default:expr, $unit:literal; )*) => {
        #[pyclass(name = $pyname, module = "nop", frozen, eq)]
        #[derive(Clone, PartialEq)]
        pub struct $py {
            pub inner: $rust,
        }

        impl $py {
            /// The core struct from an optional dict of keyword arguments.
            fn with(base: &$rust, py: Python<'_>, fields: Option<&Bound<'_, PyDict>>) -> PyResult<Self> {
                match fields {
                    None => Ok($py { inner: base.clone() }),
                    Some(d) => Ok($py { inner: base.with_changes(&dict_to_map(py, d, None)?).py(py)? }),
                }
            }
        }

        #[pymethods]
        impl $py {
            $(
                #[doc = concat!($($doc,)* " [", $unit, "]")]
                #[getter]
                fn $field<'py>(&self, py: Python<'py>) -> PyResult<Bound<'py, PyAny>> {
                    FieldToPy::to_py(&self.inner.$field, py)
                }
            )*

            /// The defaults, with any fields given as keywords (unknown names and
            /// ill-typed values raise ``ConfigError`` naming the field).
            #[new]
            #[pyo3(signature = (**fields))]
            fn new(py: Python<'_>, fields: Option<&Bound<'_, PyDict>>) -> PyResult<Self> {
                Self::with(&<$rust>::default(), py, fields)
            }

            /// A copy with some fields changed (checked as in the constructor).
            #[pyo3(signature = (**changes))]
            fn replace(&self, py: Python<'_>, changes: Option<&Bound<'_, PyDict>>) -> PyResult<Self> {
                Self::with(&self.inner, py, changes)
            }

            /// Every field and its value, as plain Python values.
            fn to_dict<'py>(&self, py: Python<'py>) -> PyResult<Bound<'py, PyAny>> {
                from_json(py, &serde_json::Value::Object(self.inner.to_map()))
            }

            /// From a dict of fields (missing ones take their defaults).
            #[staticmethod]
            fn from_dict(py: Python<'_>, values: &Bound<'_, PyDict>) -> PyResult<Self> {
                Self::with(&<$rust>::default(), py, Some(values))
            }

            /// Compact JSON (as recorded in artefacts).
            fn to_json(&self) -> String {
                self.inner.to_json()
            }

            /// From JSON text.
            #[staticmethod]
            fn from_json(py: Python<'_>, text: &str) -> PyResult<Self> {
                Ok($py { inner: <$rust>::from_json(text).py(py)? })
            }

            /// TOML with one commented line per field (unit and meaning).
            fn to_toml(&self) -> String {
                self.inner.to_toml()
            }

            /// From TOML text.
            #[staticmethod]
            fn from_toml(py: Python<'_>, text: &str) -> PyResult<Self> {
                Ok($py { inner: <$rust>::from_toml(text, "<string>").py(py)? })
            }

            /// YAML with a comment per field.
            fn to_yaml(&self) -> String {
                self.inner.to_yaml()
            }

            /// From YAML text.
            #[staticmethod]
            fn from_yaml(py: Python<'_>, text: &str) -> PyResult<Self> {
                Ok($py { inner: <$rust>::from_yaml(text, "<string>").py(py)? })
            }

            /// Read a .toml, .yaml or .yml file.
            #[staticmethod]
            fn load(py: Python<'_>, path: PathBuf) -> PyResult<Self> {
                Ok($py { inner: <$rust>::load(&path).py(py)? })
            }

            /// Write TOML (YAML for .yaml/.yml) atomically; returns the path.
            fn save(&self, py: Python<'_>, path: PathBuf) -> PyResult<PathBuf> {
                self.inner.save(&path).py(py)?;
                Ok(path)
            }

            /// Every field: dicts of name, unit, doc and default.
            #[staticmethod]
            fn fields<'py>(py: Python<'py>) -> PyResult<Bound<'py, PyList>> {
                let defaults = <$rust>::default().to_map();
                let rows = <$rust as Params>::FIELDS.iter().map(|f| {
                    let d = PyDict::new(py);
                    d.set_item("name", f.name)?;
                    d.set_item("unit", f.unit)?;
                    d.set_item("doc", f.doc.trim())?;
                    d.set_item("default", from_json(py, &defaults[f.name])?)?;
                    Ok(d)
                });
                PyList::new(py, rows.collect::<PyResult<Vec<_>>>()?)
            }

            /// A table of every field with its default, unit and meaning.
            #[staticmethod]
            fn describe() -> String {
                <$rust>::describe()
            }

            fn __repr__(&self) -> String {
                // The fields that differ from the defaults, as keyword arguments.
                let (mine, defaults) = (self.inner.to_map(), <$rust>::default().to_map());
                let changed: Vec<String> = mine.iter().filter(|(k, v)| defaults.get(*k) != Some(v)).map(|(k, v)| format!("{k}={v}")).collect();
                format!("{}({})", $pyname, changed.join(", "))
            }

            fn __reduce__<'py>(&self, py: Python<'py>) -> PyResult<(Bound<'py, PyAny>, Bound<'py, PyTuple>)> {
                let from_json = py.get_type::<$py>().getattr("from_json")?;
                Ok((from_json, PyTuple::new(py, [self.inner.to_json()])?))
            }

            $($extra)*
        }
    };
}

nop_core::sim_config_fields!(params_class! { PyConfig, SimConfig, "Config", {
    /// Check every field for `robot` (default the bundled xArm6); returns
    /// self, or raises ``ConfigError`` naming the field.
    #[pyo3(signature = (robot=None))]
    fn validate<'py>(slf: Bound<'py, Self>, robot: Option<PyRef<'py, PyRobot>>) -> PyResult<Bound<'py, Self>> {
        let py = slf.py();
        let model = robot.map(|r| r.model.clone()).unwrap_or_else(|| std::sync::Arc::new(nop_core::robot::bundled::xarm6()));
        slf.get().inner.validate(&model).py(py)?;
        Ok(slf)
    }

    /// The paper's data rollouts: its experiment with measurement noise σ = 0.01.
    #[staticmethod]
    fn paper_data() -> Self {
        PyConfig { inner: SimConfig::paper_data() }
    }

    /// This configuration for `robot` from its own URDF: the torque clip at
    /// the URDF effort limits when every joint has a finite one > 0, else
    /// `torque_limit` as it is (`SimConfig::for_robot`).
    fn for_robot(&self, robot: PyRef<'_, PyRobot>) -> Self {
        PyConfig { inner: self.inner.for_robot(&robot.model) }
    }

    /// Delay steps N = delay / dt.
    #[getter]
    fn delay_steps(&self) -> usize {
        self.inner.delay_steps()
    }

    /// The most delay steps N_max = max_t D(t) / dt (N for a constant delay).
    #[getter]
    fn max_delay_steps(&self) -> usize {
        self.inner.max_delay_steps()
    }

    /// Simulated steps K = duration / dt.
    #[getter]
    fn steps(&self) -> usize {
        self.inner.steps()
    }
}});

nop_core::rollout_options_fields!(params_class! { PyRolloutOptions, RolloutOptions, "RolloutOptions", {
    /// Check against the closed-loop `config` and a robot of `nv` joints.
    fn validate<'py>(slf: Bound<'py, Self>, config: &PyConfig, nv: usize) -> PyResult<Bound<'py, Self>> {
        let py = slf.py();
        slf.get().inner.validate(&config.inner, nv).py(py)?;
        Ok(slf)
    }

    /// Pairs one rollout of `config` yields: ⌈K / stride⌉.
    fn pairs_per_rollout(&self, config: &PyConfig) -> usize {
        self.inner.pairs_per_rollout(&config.inner)
    }

    /// Rollouts a run of `n_pairs` needs under `config`.
    fn rollout_count(&self, config: &PyConfig) -> usize {
        self.inner.rollouts(&config.inner)
    }

    /// Pairs that rollouts `start..end` of the run hold (the last one cut at
    /// `n_pairs`); ``ConfigError`` for an empty range or one past the run.
    fn range_pairs(&self, py: Python<'_>, config: &PyConfig, start: usize, end: usize) -> PyResult<usize> {
        self.inner.range_pairs(&config.inner, &(start..end)).py(py)
    }
}});

nop_core::unicycle_fields!(params_class! { PyUnicycle, UnicycleParams, "Unicycle", {
    /// "unicycle": the name results, datasets and model cards record.
    #[getter]
    fn name(&self) -> &'static str {
        "unicycle"
    }

    /// State components: ["x", "y", "theta"] (m, m, rad).
    #[getter]
    fn state_names(&self) -> Vec<String> {
        Unicycle::new(self.inner.clone()).state_names()
    }

    /// Input components: ["v", "omega"] (m/s, rad/s).
    #[getter]
    fn input_names(&self) -> Vec<String> {
        Unicycle::new(self.inner.clone()).input_names()
    }

    /// The reference at time `t`: (x_r, y_r, θ_r, v_r, ω_r).
    fn reference(&self, t: f64) -> (f64, f64, f64, f64, f64) {
        let [a, b, c, d, e] = Unicycle::new(self.inner.clone()).reference(t);
        (a, b, c, d, e)
    }

    /// Check the parameters with the loop's `config`; returns self, or raises ``ConfigError``.
    fn validate<'py>(slf: Bound<'py, Self>, config: &PyConfig) -> PyResult<Bound<'py, Self>> {
        let py = slf.py();
        Unicycle::new(slf.get().inner.clone()).validate(&config.inner).py(py)?;
        Ok(slf)
    }

}});

impl crate::args::Named for PyConfig {
    const ARG: &'static str = "config";
    const EXPECTED: &'static str = "a nop.Config (nop.Config(), nop.Config.load(path))";
}
