//! Timing helpers behind `nop bench`: per-call wall times measured in Rust,
//! without Python in the loop.

use std::time::Instant;

use nop_core::sim::{Dynamics, Reference, SimConfig};
use nop_core::Data;
use numpy::PyArray1;
use pyo3::prelude::*;

use crate::errors::{raise, IntoPyResult};
use crate::robot::PyRobot;
use crate::sim::make_predictor;

/// Seconds per call of a dynamics function on a fixed state: `samples` timings,
/// each the mean over `inner` calls.
#[pyfunction]
pub fn time_dynamics<'py>(py: Python<'py>, robot: &PyRobot, name: &str, samples: usize, inner: usize) -> PyResult<Bound<'py, PyArray1<f64>>> {
    let model = robot.model.clone();
    let n = model.nv();
    let q: Vec<f64> = (0..n).map(|i| 0.1 * i as f64 - 0.2).collect();
    let v: Vec<f64> = (0..n).map(|i| 0.3 - 0.05 * i as f64).collect();
    let a: Vec<f64> = (0..n).map(|i| 0.5 * i as f64).collect();
    let call: fn(&nop_core::Model, &mut Data, &[f64], &[f64], &[f64]) -> f64 = match name {
        "rnea" => |m, d, q, v, a| nop_core::rnea(m, d, q, v, a).unwrap()[0],
        "aba" => |m, d, q, v, a| nop_core::aba(m, d, q, v, a).unwrap()[0],
        "crba" => |m, d, q, _, _| nop_core::crba(m, d, q).unwrap()[0],
        "nonlinear_effects" => |m, d, q, v, _| nop_core::nonlinear_effects(m, d, q, v).unwrap()[0],
        "gravity" => |m, d, q, _, _| nop_core::gravity(m, d, q).unwrap()[0],
        other => return Err(raise(py, "ConfigError", format!("unknown dynamics function {other:?}"), &[])),
    };
    let inner = inner.max(1);
    let times = py.detach(|| {
        let mut data = Data::new(&model);
        let mut sink = 0.0;
        for _ in 0..inner {
            sink += call(&model, &mut data, &q, &v, &a);
        }
        let out: Vec<f64> = (0..samples)
            .map(|_| {
                let start = Instant::now();
                for _ in 0..inner {
                    sink += call(&model, &mut data, std::hint::black_box(&q), &v, &a);
                }
                start.elapsed().as_secs_f64() / inner as f64
            })
            .collect();
        std::hint::black_box(sink);
        out
    });
    Ok(PyArray1::from_vec(py, times))
}

/// Seconds per predictor evaluation at a realistic operating point (the state
/// and delay line after 1 s of the configured loop), `samples` timings.
/// Neural predictors take `model` (.onnx), `threads` and `library` as in `simulate`.
#[pyfunction]
#[pyo3(signature = (robot, config_json, predictor, samples, onnx=None, threads=1, library=None))]
#[allow(clippy::too_many_arguments)]
pub fn time_predictor<'py>(
    py: Python<'py>,
    robot: &PyRobot,
    config_json: &str,
    predictor: &str,
    samples: usize,
    onnx: Option<String>,
    threads: usize,
    library: Option<String>,
) -> PyResult<Bound<'py, PyArray1<f64>>> {
    let model = robot.model.clone();
    let config = SimConfig::from_json(config_json).py(py)?;
    config.validate(&model).py(py)?;
    let mut p = make_predictor(py, predictor, &config, &crate::neural::NeuralSpec { model: onnx, threads, library })?;
    let times = py
        .detach(|| -> nop_core::Result<Vec<f64>> {
            let (x, line) = nop_core::sim::simulate::operating_point(&model, &config)?;
            let mut dynamics = Dynamics::new(&model, config.dt);
            let mut z = vec![0.0; x.len()];
            p.prepare(&model, &config, &Reference::from_config(&config, &model))?;
            p.predict(&mut dynamics, &x, &line, 1.0, &mut z)?;
            (0..samples)
                .map(|_| {
                    let start = Instant::now();
                    p.predict(&mut dynamics, std::hint::black_box(&x), &line, 1.0, &mut z)?;
                    Ok(start.elapsed().as_secs_f64())
                })
                .collect()
        })
        .py(py)?;
    Ok(PyArray1::from_vec(py, times))
}
