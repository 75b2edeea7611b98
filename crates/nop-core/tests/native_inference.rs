//! The native inference path against ONNX Runtime on every shipped model, and
//! its refusals. The agreement trials need ONNX Runtime (skipped loudly without
//! it, a failure under NOP_REQUIRE_ONNXRUNTIME=1); the refusals run without it.

mod common;

use std::path::{Path, PathBuf};
use std::process::ExitCode;

use libtest_mimic::{Arguments, Trial};

use nop_core::neural::{Inference, Operator, OperatorOptions};
use nop_core::NopError;

fn models() -> PathBuf {
    PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("../../python/nop/models")
}

/// Every model the package ships.
const SHIPPED: &[&str] = &["xarm6_residual", "xarm6_case2", "xarm6_case1", "xarm6_case2_envelope", "xarm6_case1_envelope"];

fn load(path: &Path, inference: Inference) -> nop_core::Result<Operator> {
    Operator::load(&OperatorOptions { inference: Some(inference), ..OperatorOptions::new(path) })
}

/// Inputs in the models' operating range: the xArm6's state and delay line after 1 s of the
/// paper's loop (`operating_point`), perturbed per row (±0.05 on the state, ±0.5 N·m on each
/// input); the reference of case 1 is the loop's own over the horizon, the coarse prediction
/// of a residual operator the measurement plus a small offset.
fn inputs(op: &Operator, rows: usize, seed: u64) -> (Vec<f64>, Vec<f64>, Vec<f64>) {
    let c = &op.card;
    let model = nop_core::robot::bundled::xarm6();
    let config = nop_core::sim::SimConfig::default();
    assert_eq!(config.delay_steps(), c.delay_steps, "the shipped models are the paper's D");
    let (x, line) = nop_core::sim::simulate::operating_point(&model, &config).unwrap();
    let reference = nop_core::sim::Reference::from_config(&config, &model);
    let mut r = common::rng(seed);
    let (mut measurement, mut history, mut extra) = (Vec::new(), Vec::new(), Vec::new());
    for _ in 0..rows {
        let m: Vec<f64> = x.iter().zip(common::uniform(&mut r, x.len(), 0.05)).map(|(a, b)| a + b).collect();
        for i in 0..line.len() {
            history.extend(line.get(i).iter().zip(common::uniform(&mut r, c.input_dim, 0.5)).map(|(a, b)| a + b));
        }
        if c.is_residual() {
            extra.extend(m.iter().zip(common::uniform(&mut r, m.len(), 0.01)).map(|(a, b)| a + b));
        } else if c.case == 1 {
            let mut rows = vec![0.0; c.extra_len()];
            reference.fill_rows(1.0 + config.delay, config.dt, &mut rows);
            extra.extend(rows);
        }
        measurement.extend(m);
    }
    (measurement, history, extra)
}

/// max |native − ORT| / (|ORT|_∞ of the output) over every component.
fn worst(native: &[f64], ort: &[f64]) -> f64 {
    let scale = ort.iter().fold(0.0f64, |m, v| m.max(v.abs())).max(1e-12);
    native.iter().zip(ort).map(|(a, b)| (a - b).abs()).fold(0.0, f64::max) / scale
}

/// Relative to the output's largest component. Measured: 1e-6 to 1.3e-5 (the FNOs' five GELUs
/// per layer stack amplify erf's float32 differences from ONNX Runtime's own; the order of the
/// sums differs too); a wrong op or layout gives O(1). The models' own errors are ~1e-2.
const TOLERANCE: f64 = 5e-5;

fn every_shipped_model_agrees_with_onnx_runtime() {
    for stem in SHIPPED {
        let mut largest = 0.0f64;
        let path = models().join(format!("{stem}.onnx"));
        let mut ort = load(&path, Inference::OnnxRuntime).unwrap();
        let mut native = load(&path, Inference::Native).unwrap_or_else(|e| panic!("{stem} on the native path: {e}"));
        assert_eq!((ort.inference(), native.inference()), (Inference::OnnxRuntime, Inference::Native));
        let out_len = if ort.card.case == 1 { ort.card.horizon_points * ort.card.state_dim } else { ort.card.state_dim };
        // One row at a time, as the loop calls it.
        for seed in 0..5 {
            let (m, h, e) = inputs(&ort, 1, seed);
            let (mut a, mut b) = (vec![0.0; out_len], vec![0.0; out_len]);
            ort.evaluate(&m, &h, &e, &mut a).unwrap();
            native.evaluate(&m, &h, &e, &mut b).unwrap();
            let err = worst(&b, &a);
            largest = largest.max(err);
            assert!(err < TOLERANCE, "{stem}, row {seed}: native differs from ONNX Runtime by {err:.3e} of the output's scale");
            assert!(b.iter().zip(&a).any(|(x, y)| x != y) || a.iter().all(|v| *v == 0.0) || err == 0.0);
        }
        // A batch of 70 rows (the native path's chunks of 64 and 6) against ONNX Runtime's batch.
        let rows = 70;
        let (m, h, e) = inputs(&ort, rows, 99);
        let a = ort.evaluate_batch(rows, &m, &h, &e).unwrap();
        let b = native.evaluate_batch(rows, &m, &h, &e).unwrap();
        for row in 0..rows {
            let (x, y) = (&b[row * out_len..(row + 1) * out_len], &a[row * out_len..(row + 1) * out_len]);
            let err = worst(x, y);
            largest = largest.max(err);
            assert!(err < TOLERANCE, "{stem}, batch row {row}: native differs by {err:.3e}");
        }
        eprintln!("{stem}: native against ONNX Runtime, largest difference {largest:.2e} of the output's scale (75 rows)");
        // A fleet's call on all 70 rows (one graph of batch 70) gives the batch's numbers bit for bit.
        let mut fleet = vec![0.0; rows * out_len];
        native.evaluate_rows(rows, &m, &h, &e, &mut fleet).unwrap();
        assert_eq!(fleet, b, "{stem}: evaluate_rows differs from evaluate_batch");
        let mut fleet_ort = vec![0.0; rows * out_len];
        ort.evaluate_rows(rows, &m, &h, &e, &mut fleet_ort).unwrap();
        assert_eq!(fleet_ort, a, "{stem}: ONNX Runtime's evaluate_rows differs from its evaluate_batch");
        // Batch row r is the single evaluation of row r, bit for bit (the same graph per row).
        let mut single = vec![0.0; out_len];
        native.evaluate(&m[..ort.card.state_dim], &h[..h.len() / rows], &e[..e.len() / rows], &mut single).unwrap();
        assert_eq!(&b[..out_len], &single[..], "{stem}: batch row 0 differs from the single call");
    }
}

/// A copy of the residual model with its first Tanh renamed `op` (a four-letter op), its card
/// re-hashed and re-sealed, in a fresh folder.
fn residual_with_op(op: &str) -> PathBuf {
    assert_eq!(op.len(), 4);
    let dir = std::env::temp_dir().join(format!("nop-native-{}-{op}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let mut bytes = std::fs::read(models().join("xarm6_residual.onnx")).unwrap();
    let at = bytes.windows(4).position(|w| w == b"Tanh").expect("the residual graph has a Tanh");
    bytes[at..at + 4].copy_from_slice(op.as_bytes());
    let onnx = dir.join("changed.onnx");
    std::fs::write(&onnx, &bytes).unwrap();
    let card = std::fs::read_to_string(models().join("xarm6_residual.json")).unwrap();
    let mut v: serde_json::Value = serde_json::from_str(&card).unwrap();
    v["onnx_sha256"] = nop_core::neural::card::sha256_file(&onnx).unwrap().into();
    let sealed = nop_core::neural::card::seal_text(&v.to_string(), &dir.join("changed.json")).unwrap();
    std::fs::write(dir.join("changed.json"), sealed).unwrap();
    onnx
}

fn an_op_the_native_path_does_not_evaluate_is_a_model_error_naming_it() {
    let onnx = residual_with_op("Sinh");
    match load(&onnx, Inference::Native) {
        Err(NopError::Model { path, message }) => {
            assert!(path.ends_with("changed.onnx"), "{path}");
            assert!(message.contains("'Sinh'") && message.contains("onnxruntime"), "{message}");
        }
        other => panic!("expected a Model error, got {other:?}"),
    }
    std::fs::remove_dir_all(onnx.parent().unwrap()).unwrap();
}

fn the_native_path_needs_no_onnx_runtime_and_the_card_chooses_the_path() {
    // Loaded without any ONNX Runtime library reachable: ORT_DYLIB_PATH points nowhere in a
    // child process, so that this process's runtime is not touched.
    if std::env::var("NOP_NATIVE_CHILD").is_ok() {
        let op = load(&models().join("xarm6_residual.onnx"), Inference::Native).expect("native without ONNX Runtime");
        let mut out = vec![0.0; op.card.state_dim];
        let mut op = op;
        let (m, h, e) = inputs(&op, 1, 3);
        op.evaluate(&m, &h, &e, &mut out).unwrap();
        assert!(out.iter().all(|v| v.is_finite()));
        return;
    }
    let exe = std::env::current_exe().unwrap();
    let status = std::process::Command::new(exe)
        .args(["--exact", "the_native_path_needs_no_onnx_runtime_and_the_card_chooses_the_path", "--test-threads", "1"])
        .env("NOP_NATIVE_CHILD", "1")
        .env("ORT_DYLIB_PATH", "/nonexistent/libonnxruntime.so")
        .output()
        .unwrap();
    assert!(status.status.success(), "{}", String::from_utf8_lossy(&status.stdout));
    // The card's field picks the default path; a wrong value names the field.
    let dir = std::env::temp_dir().join(format!("nop-native-card-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    std::fs::copy(models().join("xarm6_residual.onnx"), dir.join("r.onnx")).unwrap();
    let card = std::fs::read_to_string(models().join("xarm6_residual.json")).unwrap();
    for (value, want) in [(Some("native"), Ok(Inference::Native)), (None, Ok(Inference::OnnxRuntime)), (Some("tpu"), Err("'inference'"))] {
        let mut v: serde_json::Value = serde_json::from_str(&card).unwrap();
        match value {
            Some(s) => v["inference"] = s.into(),
            None => {
                v.as_object_mut().unwrap().remove("inference");
            }
        }
        let sealed = nop_core::neural::card::seal_text(&v.to_string(), &dir.join("r.json")).unwrap();
        std::fs::write(dir.join("r.json"), sealed).unwrap();
        match (nop_core::neural::ModelCard::for_model(&dir.join("r.onnx")), want) {
            (Ok(c), Ok(w)) => assert_eq!(c.inference, w),
            (Err(e), Err(field)) => assert!(e.to_string().contains(field), "{e}"),
            (got, want) => panic!("inference {value:?}: got {got:?}, expected {want:?}"),
        }
    }
    std::fs::write(dir.join("r.json"), {
        let mut v: serde_json::Value = serde_json::from_str(&card).unwrap();
        v["inference"] = "native".into();
        nop_core::neural::card::seal_text(&v.to_string(), &dir.join("r.json")).unwrap()
    })
    .unwrap();
    assert_eq!(Operator::load(&OperatorOptions::new(dir.join("r.onnx"))).unwrap().inference(), Inference::Native);
    std::fs::remove_dir_all(&dir).unwrap();
}

fn main() -> ExitCode {
    let args = Arguments::from_args();
    let available = match common::onnx_runtime_available("tests/native_inference.rs", 1) {
        Ok(available) => available,
        Err(message) => {
            eprintln!("error: {message}");
            return ExitCode::FAILURE;
        }
    };
    let trials = vec![
        Trial::test("every_shipped_model_agrees_with_onnx_runtime", || common::catch(every_shipped_model_agrees_with_onnx_runtime))
            .with_ignored_flag(!available),
        Trial::test("an_op_the_native_path_does_not_evaluate_is_a_model_error_naming_it", || {
            common::catch(an_op_the_native_path_does_not_evaluate_is_a_model_error_naming_it)
        }),
        Trial::test("the_native_path_needs_no_onnx_runtime_and_the_card_chooses_the_path", || {
            common::catch(the_native_path_needs_no_onnx_runtime_and_the_card_chooses_the_path)
        }),
    ];
    libtest_mimic::run(&args, trials).exit_code()
}
