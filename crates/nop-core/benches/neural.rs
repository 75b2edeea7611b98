//! Criterion benches of the neural predictors through ONNX Runtime (one
//! session, one intra-op thread) against the numerical ones, and one closed-loop
//! step of each method (mean over a 1 s loop, D = 0.2 s, dt = 1 ms).
//! References on this machine kind (issue #6): the public numerical predictor
//! 33 ms (tol 1e-6), its PyTorch FNOs 2.9 ms (P̂) and 5.7 ms (M̂) at batch 1.
//! Targets: P̂ ≤ 0.3 ms, M̂ ≤ 0.6 ms. Needs onnxruntime (.venv or ORT_DYLIB_PATH).

use std::hint::black_box;
use std::path::PathBuf;

use criterion::{criterion_group, Criterion, Throughput};
use nop_core::neural::{Inference, Operator, OperatorOptions};
use nop_core::sim::simulate::operating_point;
use nop_core::sim::{
    simulate, Case1Predictor, Case2Predictor, Dynamics, NumericalPredictor, PicardPredictor, Predictor, Reference, ResidualPredictor,
    Sampling, SimConfig,
};

fn operator(case: u8) -> Operator {
    let path = PathBuf::from(env!("CARGO_MANIFEST_DIR")).join(format!("../../python/nop/models/xarm6_case{case}.onnx"));
    Operator::load(&OperatorOptions::new(path)).expect("bundled model and onnxruntime")
}

/// The bundled residual operator R̂ on the inference path `inference`.
fn residual(inference: Inference) -> Operator {
    let path = PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("../../python/nop/models/xarm6_residual.onnx");
    Operator::load(&OperatorOptions { inference: Some(inference), ..OperatorOptions::new(path) }).expect("bundled model and onnxruntime")
}

fn predictors(c: &mut Criterion) {
    let model = nop_core::robot::bundled::xarm6();
    let config = SimConfig::default();
    let reference = Reference::from_config(&config, &model);
    let (x, line) = operating_point(&model, &config).unwrap();
    let mut dynamics = Dynamics::new(&model, config.dt);
    let mut z = vec![0.0; x.len()];
    let mut group = c.benchmark_group("predictor");
    let mut methods: Vec<(&str, Box<dyn Predictor>)> = vec![
        ("numerical", Box::new(NumericalPredictor::exact())),
        ("picard-tol1e-6", Box::new(PicardPredictor::new(1, 1e-6, 500))),
        ("case2-P̂", Box::new(Case2Predictor::new(operator(2)))),
        ("case1-M̂", Box::new(Case1Predictor::new(operator(1)))),
        ("residual-onnxruntime", Box::new(ResidualPredictor::new(residual(Inference::OnnxRuntime)).unwrap())),
        ("residual-native", Box::new(ResidualPredictor::new(residual(Inference::Native)).unwrap())),
    ];
    for (name, p) in methods.iter_mut() {
        p.prepare(&model, &config, Some(&reference)).unwrap();
        group.bench_function(*name, |b| b.iter(|| p.predict(&mut dynamics, black_box(&x), &line, 1.0, &mut z).unwrap()));
    }
    group.finish();
}

fn operators(c: &mut Criterion) {
    let (meas, hist) = (vec![0.01; 12], vec![0.0; 1200]);
    let mut group = c.benchmark_group("operator");
    let mut p = operator(2);
    let mut out = vec![0.0; 12];
    group.bench_function("P̂/batch1", |b| b.iter(|| p.evaluate(black_box(&meas), &hist, &[], &mut out).unwrap()));
    let mut m = operator(1);
    let reference = vec![0.0; 51 * 18];
    let mut traj = vec![0.0; 51 * 12];
    group.bench_function("M̂/batch1", |b| b.iter(|| m.evaluate(black_box(&meas), &hist, &reference, &mut traj).unwrap()));
    // R̂ at batch 1 on both inference paths (the native one has no fixed cost per call).
    for (name, inference) in [("R̂/batch1/onnxruntime", Inference::OnnxRuntime), ("R̂/batch1/native", Inference::Native)] {
        let mut r = residual(inference);
        let coarse = vec![0.01; 12];
        group.bench_function(name, |b| b.iter(|| r.evaluate(black_box(&meas), &hist, &coarse, &mut out).unwrap()));
    }
    group.finish();
}

fn closed_loop_step(c: &mut Criterion) {
    let model = nop_core::robot::bundled::xarm6();
    let config = SimConfig { duration: 1.0, ..SimConfig::default() };
    let reference = Reference::from_config(&config, &model);
    let bounded = Sampling::Bounded { h_min: 0.02, h_max: 0.1 };
    let uniform = Sampling::Uniform { h: 0.05 };
    let mut group = c.benchmark_group("closed_loop_step");
    group.sample_size(10);
    group.throughput(Throughput::Elements(config.steps() as u64));
    let mut methods: Vec<(&str, Box<dyn Predictor>, &Sampling)> = vec![
        ("numerical", Box::new(NumericalPredictor::exact()), &bounded),
        ("picard-tol1e-6", Box::new(PicardPredictor::new(1, 1e-6, 500)), &bounded),
        ("case2", Box::new(Case2Predictor::new(operator(2))), &bounded),
        ("case1", Box::new(Case1Predictor::new(operator(1))), &uniform),
    ];
    for (name, p, sampling) in methods.iter_mut() {
        group.bench_function(*name, |b| {
            b.iter(|| simulate(&model, &config, sampling, &reference, p.as_mut(), black_box(0), 0).unwrap().t.len())
        });
    }
    group.finish();
}

/// The paper's 20 s closed loop of the numerical predictor, Case 1 and Case 2
/// (the figure the one-loop refactor must keep: compare it side by side with
/// the commit before a change to the loop).
fn closed_loop_20s(c: &mut Criterion) {
    let model = nop_core::robot::bundled::xarm6();
    let config = SimConfig::default();
    let reference = Reference::from_config(&config, &model);
    let bounded = Sampling::Bounded { h_min: 0.02, h_max: 0.1 };
    let uniform = Sampling::Uniform { h: 0.05 };
    let mut group = c.benchmark_group("closed_loop_20s");
    group.sample_size(10);
    let mut methods: Vec<(&str, Box<dyn Predictor>, &Sampling)> = vec![
        ("numerical", Box::new(NumericalPredictor::exact()), &bounded),
        ("case2", Box::new(Case2Predictor::new(operator(2))), &bounded),
        ("case1", Box::new(Case1Predictor::new(operator(1))), &uniform),
    ];
    for (name, p, sampling) in methods.iter_mut() {
        group.bench_function(*name, |b| {
            b.iter(|| simulate(&model, &config, sampling, &reference, p.as_mut(), black_box(0), 0).unwrap().t.len())
        });
    }
    group.finish();
}

criterion_group!(benches, predictors, operators, closed_loop_step, closed_loop_20s);

/// `criterion_main!`, after checking for ONNX Runtime: without it these
/// benches are skipped with one loud message (an error under
/// NOP_REQUIRE_ONNXRUNTIME=1, which `make test` sets).
fn main() -> std::process::ExitCode {
    if let Err(e) = nop_core::neural::find_library() {
        let bar = "=".repeat(78);
        let message = format!(
            "ONNX Runtime not found ({e}).\nbenches/neural.rs needs it: `pip install onnxruntime` into .venv, or set ORT_DYLIB_PATH=/abs/path/libonnxruntime.so.1.x.y."
        );
        if std::env::var("NOP_REQUIRE_ONNXRUNTIME").is_ok_and(|v| v == "1") {
            eprintln!("error: {message}\nNOP_REQUIRE_ONNXRUNTIME=1: failing instead of skipping.");
            return std::process::ExitCode::FAILURE;
        }
        eprintln!("\n{bar}\nSKIPPED benches/neural.rs: {message}\n{bar}\n");
        return std::process::ExitCode::SUCCESS;
    }
    benches();
    Criterion::default().configure_from_args().final_summary();
    std::process::ExitCode::SUCCESS
}
