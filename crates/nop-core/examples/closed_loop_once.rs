//! Run the paper's 20 s closed loop `loops` times with one predictor, for
//! instruction counts and side-by-side timings of a change to the loop:
//! `cargo run --release --example closed_loop_once -- numerical 3`, or under
//! `valgrind --tool=callgrind` with 0 and 1 loops (the difference is one loop).
//! Predictors: numerical, case2, case1 (the bundled models; ONNX Runtime from
//! ORT_DYLIB_PATH or .venv).

use std::path::PathBuf;
use std::time::Instant;

use nop_core::neural::{Operator, OperatorOptions};
use nop_core::sim::{simulate, Case1Predictor, Case2Predictor, NumericalPredictor, Predictor, Reference, Sampling, SimConfig};

fn main() {
    let args: Vec<String> = std::env::args().collect();
    let name = args.get(1).map(String::as_str).unwrap_or("numerical");
    let loops: usize = args.get(2).and_then(|s| s.parse().ok()).unwrap_or(1);
    let model = nop_core::robot::bundled::xarm6();
    let config = SimConfig::default();
    let reference = Reference::from_config(&config, &model);
    let operator = |case: u8| {
        let path = PathBuf::from(env!("CARGO_MANIFEST_DIR")).join(format!("../../python/nop/models/xarm6_case{case}.onnx"));
        Operator::load(&OperatorOptions::new(path)).expect("bundled model and onnxruntime")
    };
    let (mut predictor, sampling): (Box<dyn Predictor>, Sampling) = match name {
        "numerical" => (Box::new(NumericalPredictor::exact()), Sampling::Bounded { h_min: 0.02, h_max: 0.1 }),
        "case2" => (Box::new(Case2Predictor::new(operator(2))), Sampling::Bounded { h_min: 0.02, h_max: 0.1 }),
        "case1" => (Box::new(Case1Predictor::new(operator(1))), Sampling::Uniform { h: 0.05 }),
        other => panic!("unknown predictor {other}: numerical, case2 or case1"),
    };
    let start = Instant::now();
    let mut rows = 0;
    for _ in 0..loops {
        rows += simulate(&model, &config, &sampling, &reference, predictor.as_mut(), 0, 0).expect("the paper's loop").t.len();
    }
    let seconds = start.elapsed().as_secs_f64();
    println!("{name}: {loops} loops, {rows} rows, {:.4} s per loop", if loops > 0 { seconds / loops as f64 } else { 0.0 });
}
