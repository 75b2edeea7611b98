//! Neural predictors through ONNX Runtime: loading, model checks, the loop.
//! Needs the onnxruntime Python package (found in .venv, or ORT_DYLIB_PATH);
//! `make test` installs it before running these. Without it they are skipped
//! with one loud message (a libtest-mimic harness, so that the skip is decided
//! at run time), or fail under NOP_REQUIRE_ONNXRUNTIME=1.

mod common;

use std::path::{Path, PathBuf};
use std::process::ExitCode;

use libtest_mimic::{Arguments, Trial};

use nop_core::neural::{Operator, OperatorOptions};
use nop_core::robot::bundled::xarm6;
use nop_core::robot::model::Model;
use nop_core::rollouts::label_pair;
use nop_core::sim::simulate::{run_loop, LoopSpec};
use nop_core::sim::{
    simulate, Case1Predictor, Case2Predictor, DelayLine, Dynamics, NumericalPredictor, Predictor, Reference, ResidualPredictor, Sampling,
    SimConfig, SimResult,
};
use nop_core::NopError;

fn models() -> PathBuf {
    PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("../../python/nop/models")
}

fn load(path: &Path) -> nop_core::Result<Operator> {
    Operator::load(&OperatorOptions::new(path))
}

fn operator(case: u8) -> Operator {
    load(&models().join(format!("xarm6_case{case}.onnx"))).expect("the bundled model loads")
}

fn noise_free(duration: f64) -> SimConfig {
    SimConfig { duration, noise_std_q: 0.0, noise_std_v: 0.0, ..SimConfig::default() }
}

fn run(config: &SimConfig, sampling: &Sampling, predictor: &mut dyn Predictor) -> nop_core::Result<SimResult> {
    let model = xarm6();
    simulate(&model, config, sampling, &Reference::from_config(config, &model), predictor, 0, 0)
}

/// Mean over steps k (after `skip`) of |Ẑ_k − X_{k+N}| / |X_{k+N}|.
fn relative_prediction_error(r: &SimResult, steps: impl Iterator<Item = usize>) -> f64 {
    let (w, n) = (r.state_dim, r.delay_steps);
    let errs: Vec<f64> = steps
        .filter(|&k| k + n < r.t.len())
        .map(|k| {
            let (z, x) = (&r.z[k * w..(k + 1) * w], &r.x[(k + n) * w..(k + n + 1) * w]);
            let d: f64 = z.iter().zip(x).map(|(a, b)| (a - b) * (a - b)).sum::<f64>().sqrt();
            d / x.iter().map(|a| a * a).sum::<f64>().sqrt()
        })
        .collect();
    errs.iter().sum::<f64>() / errs.len() as f64
}

fn config_field(e: NopError) -> String {
    match e {
        NopError::Config { field, .. } => field,
        other => panic!("expected a Config error, got {other:?}"),
    }
}

fn bundled_models_load_with_the_documented_shapes() {
    let p = operator(2);
    assert_eq!((p.card.case, p.card.nv, p.card.delay_steps), (2, 6, 200));
    let m = operator(1);
    assert_eq!((m.card.case, m.card.nv, m.card.horizon_points), (1, 6, 51));
    assert!((m.card.horizon - 0.05).abs() < 1e-12);
}

fn evaluation_is_deterministic_and_depends_on_every_input() {
    let mut p = operator(2);
    let (meas, hist) = (vec![0.01; 12], vec![0.5; 1200]);
    let (mut a, mut b) = (vec![0.0; 12], vec![0.0; 12]);
    p.evaluate(&meas, &hist, &[], &mut a).unwrap();
    p.evaluate(&meas, &hist, &[], &mut b).unwrap();
    assert_eq!(a, b);
    let mut hist2 = hist.clone();
    hist2[600] += 1.0;
    p.evaluate(&meas, &hist2, &[], &mut b).unwrap();
    assert_ne!(a, b, "the output must depend on the input history");

    let mut m = operator(1);
    let mut out = vec![0.0; 51 * 12];
    let mut out2 = vec![0.0; 51 * 12];
    let reference = vec![0.1; 51 * 18];
    m.evaluate(&meas, &hist, &reference, &mut out).unwrap();
    let mut reference2 = reference.clone();
    reference2[25 * 18] = 0.3;
    m.evaluate(&meas, &hist, &reference2, &mut out2).unwrap();
    assert_ne!(out, out2, "M̂ must depend on the reference");
    // That the first point is P(0) is checked on a realistic input in
    // operators_give_p0_and_the_flow_from_it.
    assert!(out.iter().all(|v| v.is_finite()));
    let mut wrong = vec![0.0; 10];
    assert!(matches!(p.evaluate(&meas, &hist, &[], &mut wrong), Err(NopError::Shape { .. })));
}

/// X(t_k) and the delay line at step `k` of a noise-free closed loop under the
/// numerical predictor: an input like those the operators were trained on.
fn loop_state_at(config: &SimConfig, reference: &Reference, k: usize) -> (Vec<f64>, DelayLine) {
    let model = xarm6();
    let spec = LoopSpec {
        plant: &model,
        model: &model,
        config,
        sampling: &Sampling::Uniform { h: 0.05 },
        reference,
        adaptation: None,
        delays: Default::default(),
    };
    let mut seen = None;
    run_loop(&spec, &mut NumericalPredictor::exact(), 0, 0, false, &mut |step, x, line| {
        if step == k {
            seen = Some((x.to_vec(), line.clone()));
        }
        Ok(())
    })
    .unwrap();
    seen.expect("the loop reaches step k")
}

fn relative_error(a: &[f64], b: &[f64]) -> f64 {
    let d = a.iter().zip(b).map(|(x, y)| (x - y) * (x - y)).sum::<f64>().sqrt();
    d / b.iter().map(|y| y * y).sum::<f64>().sqrt()
}

/// P(0), the Case 2 label, is the exact prediction X(T + D) from the
/// measurement and the line; the Case 1 label is the flow from P(0) over the
/// horizon (rollouts::label_pair computes both as the dataset does). P̂ must
/// give P(0), the Case 2 predictor at a sample must return exactly P̂'s raw
/// output, and M̂'s trajectory must start at P(0) and follow the flow from it.
fn operators_give_p0_and_the_flow_from_it() {
    let model = xarm6();
    let config = noise_free(1.5);
    let reference = Reference::from_config(&config, &model);
    let k = 1000;
    let t = k as f64 * config.dt;
    let (x, line) = loop_state_at(&config, &reference, k);
    let mut history = vec![0.0; line.len() * model.nv()];
    line.copy_oldest_first(&mut history);
    let points = operator(1).card.horizon_points;
    let mut desired = vec![0.0; points * 3 * model.nv()];
    reference.fill_rows(t + config.delay, config.dt, &mut desired);
    let (p0, flow) = label_pair(&model, &config, &x, &history, &desired).unwrap();
    // P(0) is D = 0.2 s ahead of X(T) (≈ 20 % away): returning the measurement must fail the 2 % checks below.
    let e_hold = relative_error(&x, &p0);
    eprintln!("X(T) against P(0): relative error {e_hold:.4}");
    assert!(e_hold > 0.1, "X(T) is within {e_hold} of P(0): this state cannot tell a predictor from a hold");

    let mut dynamics = Dynamics::new(&model, config.dt);
    let mut p_hat = vec![0.0; 2 * model.nv()];
    operator(2).evaluate(&x, &history, &[], &mut p_hat).unwrap();
    let mut case2 = Case2Predictor::new(operator(2));
    case2.prepare(&model, &config, Some(&reference)).unwrap();
    let mut z = vec![0.0; 2 * model.nv()];
    case2.predict(&mut dynamics, &x, &line, t, &mut z).unwrap();
    assert_eq!(z, p_hat, "the Case 2 predictor at a sample is P̂ on the same measurement and line");
    let e2 = relative_error(&p_hat, &p0);
    eprintln!("P̂ against P(0): relative error {e2:.4}");
    assert!(e2 < 0.02, "P̂ {p_hat:?} against P(0) {p0:?}: relative error {e2}");

    let mut m_hat = vec![0.0; points * 2 * model.nv()];
    operator(1).evaluate(&x, &history, &desired, &mut m_hat).unwrap();
    let mut case1 = Case1Predictor::new(operator(1));
    case1.prepare(&model, &config, Some(&reference)).unwrap();
    case1.predict(&mut dynamics, &x, &line, t, &mut z).unwrap();
    assert_eq!(z, m_hat[..2 * model.nv()], "the Case 1 predictor at a sample is M̂'s first point on the same input");
    let e1 = relative_error(&m_hat[..2 * model.nv()], &p0);
    let e_flow = relative_error(&m_hat, &flow);
    eprintln!("M̂ against P(0): relative error {e1:.4}; against the flow from P(0): {e_flow:.4}");
    assert!(e1 < 0.02, "M̂'s first point {:?} against P(0) {p0:?}: relative error {e1}", &m_hat[..2 * model.nv()]);
    assert!(e_flow < 0.02, "M̂ against the flow from P(0): relative error {e_flow}");
}

fn case2_predicts_the_future_state_and_tracks_like_the_numerical_predictor() {
    let config = noise_free(4.0);
    let sampling = Sampling::Bounded { h_min: 0.02, h_max: 0.1 };
    let neural = run(&config, &sampling, &mut Case2Predictor::new(operator(2))).unwrap();
    let exact = run(&config, &sampling, &mut NumericalPredictor::exact()).unwrap();
    assert_eq!(neural.predictor, "case2");
    assert_eq!(neural.predictor_seconds.len(), neural.schedule.sample_steps.len());
    // At the samples, Ẑ = P̂(X, U) against the true X(T_i + D); the card's
    // relative L2 on fresh pairs is ~4 %.
    let at_samples = relative_prediction_error(&neural, neural.schedule.sample_steps.iter().copied().filter(|&k| k >= 500));
    eprintln!("case2: relative error at the samples {at_samples:.4}");
    assert!(at_samples < 0.03, "relative error of P̂ at the samples: {at_samples}");
    let skip = 1000;
    let rms = |r: &SimResult| nop_core::sim::simulate::rms(&r.tracking_error()[skip..]);
    let (a, b) = (rms(&neural), rms(&exact));
    eprintln!("case2: tracking RMS {a:.4} vs numerical {b:.4}");
    assert!((a - b).abs() < 0.1 * b, "tracking RMS case2 {a} vs numerical {b}");
}

fn case1_reads_the_trajectory_between_uniform_samples() {
    let config = noise_free(4.0);
    let mut predictor = Case1Predictor::new(operator(1));
    let r = run(&config, &Sampling::Uniform { h: 0.05 }, &mut predictor).unwrap();
    assert_eq!(predictor.fallbacks(), 0);
    assert_eq!(r.notes.len(), 1, "no fallback note expected: {:?}", r.notes);
    // Every step, not only the samples, comes from M̂'s trajectory.
    let rel = relative_prediction_error(&r, 500..r.t.len());
    eprintln!("case1: relative error over the horizon {rel:.4}");
    assert!(rel < 0.03, "relative error of M̂ over the horizon: {rel}");
    let exact = run(&config, &Sampling::Uniform { h: 0.05 }, &mut NumericalPredictor::exact()).unwrap();
    let rms = |r: &SimResult| nop_core::sim::simulate::rms(&r.tracking_error()[1000..]);
    let (a, b) = (rms(&r), rms(&exact));
    eprintln!("case1: tracking RMS {a:.4} vs numerical {b:.4}");
    assert!((a - b).abs() < 0.1 * b, "tracking RMS case1 {a} vs numerical {b}");
}

fn case1_falls_back_to_the_flow_when_samples_are_lost_and_says_so() {
    let config = noise_free(3.0);
    let sampling = Sampling::Dropout { base: Box::new(Sampling::Uniform { h: 0.05 }), p: 0.4 };
    let mut predictor = Case1Predictor::new(operator(1));
    let r = run(&config, &sampling, &mut predictor).unwrap();
    assert!(!r.schedule.dropped_steps.is_empty());
    assert!(predictor.fallbacks() > 0);
    assert!(r.notes.iter().any(|n| n.contains("horizon exceeded")), "{:?}", r.notes);
    // The flow from the end of the horizon keeps the prediction useful.
    let rel = relative_prediction_error(&r, 500..r.t.len());
    eprintln!("case1 with dropouts: relative error {rel:.4}, {} fallbacks", predictor.fallbacks());
    assert!(rel < 0.04, "relative error with dropouts: {rel}");
}

fn a_model_for_another_experiment_is_refused_before_the_first_step() {
    let sampling = Sampling::Uniform { h: 0.05 };
    // Case 2 model behind the case-1 predictor, and the reverse.
    let e = run(&noise_free(0.1), &sampling, &mut Case1Predictor::new(operator(2))).unwrap_err();
    assert_eq!(config_field(e), "model.case");
    let e = run(&noise_free(0.1), &sampling, &mut Case2Predictor::new(operator(1))).unwrap_err();
    assert_eq!(config_field(e), "model.case");
    // Another delay or step.
    let e = run(&SimConfig { delay: 0.1, ..noise_free(0.1) }, &sampling, &mut Case2Predictor::new(operator(2))).unwrap_err();
    assert_eq!(config_field(e), "model.delay");
    let e = run(&SimConfig { dt: 0.002, delay: 0.2, ..noise_free(0.1) }, &sampling, &mut Case2Predictor::new(operator(2))).unwrap_err();
    assert_eq!(config_field(e), "model.dt");
    // Another robot.
    let two = Model::from_urdf_str(TWO_LINK).unwrap();
    let config = noise_free(0.1);
    let e = simulate(&two, &config, &sampling, &Reference::from_config(&config, &two), &mut Case2Predictor::new(operator(2)), 0, 0)
        .unwrap_err();
    assert_eq!(config_field(e), "model.robot.nv");
}

fn model_message(e: NopError) -> String {
    match e {
        NopError::Model { message, .. } => message,
        other => panic!("expected a Model error, got {other:?}"),
    }
}

fn broken_or_mismatched_model_files_give_clear_errors() {
    let dir = std::env::temp_dir().join(format!("nop-neural-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let onnx2 = std::fs::read(models().join("xarm6_case2.onnx")).unwrap();
    let card1 = std::fs::read_to_string(models().join("xarm6_case1.json")).unwrap();
    let card2 = std::fs::read_to_string(models().join("xarm6_case2.json")).unwrap();

    // No card beside the model.
    let lonely = dir.join("lonely.onnx");
    std::fs::write(&lonely, &onnx2).unwrap();
    assert!(model_message(load(&lonely).unwrap_err()).contains("model card"));

    // The card of another export.
    let swapped = dir.join("swapped.onnx");
    std::fs::write(&swapped, &onnx2).unwrap();
    std::fs::write(dir.join("swapped.json"), &card1).unwrap();
    assert!(model_message(load(&swapped).unwrap_err()).contains("sha256"));

    // A file that is not an ONNX model, with a card that matches its hash.
    let junk = dir.join("junk.onnx");
    std::fs::write(&junk, b"not a model").unwrap();
    let digest = nop_core::neural::card::sha256_file(&junk).unwrap();
    let v: serde_json::Value = serde_json::from_str(&card2).unwrap();
    let old = v["onnx_sha256"].as_str().unwrap().to_string();
    std::fs::write(dir.join("junk.json"), sealed(&card2.replace(&old, &digest))).unwrap();
    assert!(model_message(load(&junk).unwrap_err()).contains("ONNX Runtime cannot load it"));

    // A case-1 graph whose card claims case 2 (hash matches, I/O does not).
    let onnx1 = std::fs::read(models().join("xarm6_case1.onnx")).unwrap();
    let liar = dir.join("liar.onnx");
    std::fs::write(&liar, &onnx1).unwrap();
    let digest1 = nop_core::neural::card::sha256_file(&liar).unwrap();
    std::fs::write(dir.join("liar.json"), sealed(&card2.replace(&old, &digest1))).unwrap();
    let msg = model_message(load(&liar).unwrap_err());
    assert!(msg.contains("'prediction'") || msg.contains("inputs"), "{msg}");

    // Not a card at all, and an unknown format.
    let bad = dir.join("bad.onnx");
    std::fs::write(&bad, &onnx2).unwrap();
    std::fs::write(dir.join("bad.json"), "{").unwrap();
    assert!(model_message(load(&bad).unwrap_err()).contains("not valid JSON"));
    std::fs::write(dir.join("bad.json"), sealed(&card2.replace("nop-model-card/1", "other/9"))).unwrap();
    assert!(model_message(load(&bad).unwrap_err()).contains("format"));
    // An edited card, unsealed: refused, naming the card and how to re-seal it.
    std::fs::write(dir.join("bad.json"), card2.replace("\"case\": 2", "\"case\": 2.0")).unwrap();
    match load(&bad).unwrap_err() {
        NopError::Model { path, message } => assert!(
            path.ends_with("bad.json") && message.contains("edited or damaged") && message.contains("nop card reseal"),
            "{path}: {message}"
        ),
        other => panic!("expected a Model error, got {other:?}"),
    }

    // A missing file, and zero threads.
    assert!(matches!(load(&dir.join("missing.onnx")), Err(NopError::Io { .. })));
    let e = Operator::load(&OperatorOptions { threads: 0, ..OperatorOptions::new(models().join("xarm6_case2.onnx")) }).unwrap_err();
    assert_eq!(config_field(e), "threads");
    std::fs::remove_dir_all(&dir).unwrap();
}

const TWO_LINK: &str = r#"<robot name="two">
  <link name="base"/>
  <link name="a"><inertial><mass value="1"/><inertia ixx="0.01" iyy="0.01" izz="0.01" ixy="0" ixz="0" iyz="0"/></inertial></link>
  <link name="b"><inertial><origin xyz="0 0 0.1"/><mass value="1"/><inertia ixx="0.01" iyy="0.01" izz="0.01" ixy="0" ixz="0" iyz="0"/></inertial></link>
  <joint name="j1" type="revolute"><parent link="base"/><child link="a"/><axis xyz="0 0 1"/><limit effort="10" velocity="1" lower="-3" upper="3"/></joint>
  <joint name="j2" type="revolute"><parent link="a"/><child link="b"/><origin xyz="0 0 0.2"/><axis xyz="0 1 0"/><limit effort="10" velocity="1" lower="-3" upper="3"/></joint>
</robot>"#;

fn residual() -> Operator {
    load(&models().join("xarm6_residual.onnx")).expect("the bundled residual operator loads")
}

/// The residual predictor at a sample is the coarse numerical predictor of
/// its card's step plus the operator's correction, summed in float64. On
/// states of the paper's noisy loop the correction stays small against the
/// coarse error (a correction in the wrong units or of the wrong sign fails
/// this). Its accuracy on the pairs it was trained for, where it beats the
/// coarse predictor, is checked on fresh pairs in tests/test_residual.py; on
/// loop states, whose inputs differ from the training data's, the gain is
/// smaller (see the README).
fn residual_is_the_coarse_prediction_plus_its_correction() {
    let model = xarm6();
    let config = SimConfig { duration: 3.0, ..SimConfig::default() };
    let reference = Reference::from_config(&config, &model);
    let op = residual();
    let steps = op.card.coarse_steps().expect("a residual card");
    assert!(steps > 1, "the base of the shipped residual operator is a coarse predictor");
    let mut predictor = ResidualPredictor::new(op).unwrap();
    predictor.prepare(&model, &config, Some(&reference)).unwrap();
    let mut raw = residual();
    let mut base = NumericalPredictor::with_steps(steps);
    let mut dynamics = Dynamics::new(&model, config.dt);
    let (w, mut se_coarse, mut se_residual) = (2 * model.nv(), 0.0, 0.0);
    for k in (400..2800).step_by(300) {
        let t = k as f64 * config.dt;
        let (x, line) = loop_state_at(&config, &reference, k);
        let mut history = vec![0.0; line.len() * model.nv()];
        line.copy_oldest_first(&mut history);
        let (p0, _) = label_pair(&model, &config, &x, &history, &vec![0.0; 3 * model.nv()]).unwrap();
        let (mut z, mut coarse, mut correction) = (vec![0.0; w], vec![0.0; w], vec![0.0; w]);
        predictor.predict(&mut dynamics, &x, &line, t, &mut z).unwrap();
        base.predict(&mut dynamics, &x, &line, t, &mut coarse).unwrap();
        raw.evaluate(&x, &history, &coarse, &mut correction).unwrap();
        let sum: Vec<f64> = coarse.iter().zip(&correction).map(|(c, r)| c + r).collect();
        assert_eq!(z, sum, "step {k}: the residual predictor is the coarse prediction plus the correction");
        assert!(correction.iter().any(|&r| r != 0.0), "step {k}: the correction is zero");
        let se = |a: &[f64]| a.iter().zip(&p0).map(|(a, b)| (a - b) * (a - b)).sum::<f64>();
        se_coarse += se(&coarse);
        se_residual += se(&z);
    }
    eprintln!("squared error against P(0): coarse {se_coarse:.3e}, residual {se_residual:.3e}");
    assert!(se_residual < 2.0 * se_coarse, "the correction makes the coarse prediction worse: {se_residual:e} vs {se_coarse:e}");
}

/// A residual operator is not a P̂ (and a P̂ is not a residual operator): each
/// predictor refuses the other's model, naming what to use.
fn residual_and_p_hat_models_are_not_interchangeable() {
    let model = xarm6();
    let config = SimConfig::default();
    let reference = Reference::from_config(&config, &model);
    let e = Case2Predictor::new(residual()).prepare(&model, &config, Some(&reference)).unwrap_err();
    assert!(format!("{e}").contains("residual"), "{e}");
    assert_eq!(config_field(e), "predictor");
    match ResidualPredictor::new(operator(2)) {
        Err(NopError::Model { message, .. }) => assert!(message.contains("not a residual operator"), "{message}"),
        other => panic!("expected a Model error, got {other:?}"),
    }
    let mut p_hat = operator(2);
    let mut out = vec![0.0; 12];
    assert!(p_hat.correct(&[0.0; 12], &mut |_| {}, &[0.0; 12], &mut out).is_err());
    let mut r = residual();
    assert!(r.predict(&[0.0; 12], &mut |_| {}, &mut out).is_err());
    // The coarse prediction is checked like every input.
    assert!(r.correct(&[0.0; 12], &mut |_| {}, &[0.0; 3], &mut out).is_err());
}

/// The card's `residual` field: case 2 only, a whole multiple of dt.
fn residual_cards_are_checked() {
    let card_file = models().join("xarm6_residual.json");
    let body = std::fs::read_to_string(&card_file).unwrap();
    let card = nop_core::neural::ModelCard::parse(&body, &card_file).unwrap();
    assert!(card.is_residual());
    assert_eq!(card.io().inputs.last().unwrap().0, "coarse_prediction");
    assert_eq!(card.io().output.0, "correction");
    let mut v: serde_json::Value = serde_json::from_str(&body).unwrap();
    v["residual"]["coarse_step"] = serde_json::json!(0.0505);
    let e = nop_core::neural::ModelCard::parse(&sealed(&v.to_string()), &card_file).unwrap_err();
    assert!(format!("{e}").contains("whole multiple"), "{e}");
    v["residual"]["coarse_step"] = serde_json::json!(0.05);
    v["case"] = serde_json::json!(1);
    let e = nop_core::neural::ModelCard::parse(&sealed(&v.to_string()), &card_file).unwrap_err();
    assert!(format!("{e}").contains("case 2"), "{e}");
}

/// A card's text edited on purpose, sealed again (what `nop card reseal` does), so that the
/// field checks, not the seal, are what refuses it.
fn sealed(text: &str) -> String {
    nop_core::neural::card::seal_text(text, Path::new("edited.json")).unwrap()
}

fn main() -> ExitCode {
    let args = Arguments::from_args();
    let available = match common::onnx_runtime_available("tests/neural.rs", 8) {
        Ok(available) => available,
        Err(message) => {
            eprintln!("error: {message}");
            return ExitCode::FAILURE;
        }
    };
    let trials = vec![
        Trial::test("bundled_models_load_with_the_documented_shapes", || common::catch(bundled_models_load_with_the_documented_shapes)),
        Trial::test("evaluation_is_deterministic_and_depends_on_every_input", || {
            common::catch(evaluation_is_deterministic_and_depends_on_every_input)
        }),
        Trial::test("operators_give_p0_and_the_flow_from_it", || common::catch(operators_give_p0_and_the_flow_from_it)),
        Trial::test("case2_predicts_the_future_state_and_tracks_like_the_numerical_predictor", || {
            common::catch(case2_predicts_the_future_state_and_tracks_like_the_numerical_predictor)
        }),
        Trial::test("case1_reads_the_trajectory_between_uniform_samples", || {
            common::catch(case1_reads_the_trajectory_between_uniform_samples)
        }),
        Trial::test("case1_falls_back_to_the_flow_when_samples_are_lost_and_says_so", || {
            common::catch(case1_falls_back_to_the_flow_when_samples_are_lost_and_says_so)
        }),
        Trial::test("a_model_for_another_experiment_is_refused_before_the_first_step", || {
            common::catch(a_model_for_another_experiment_is_refused_before_the_first_step)
        }),
        Trial::test("broken_or_mismatched_model_files_give_clear_errors", || {
            common::catch(broken_or_mismatched_model_files_give_clear_errors)
        }),
        Trial::test("residual_is_the_coarse_prediction_plus_its_correction", || {
            common::catch(residual_is_the_coarse_prediction_plus_its_correction)
        }),
        Trial::test("residual_and_p_hat_models_are_not_interchangeable", || {
            common::catch(residual_and_p_hat_models_are_not_interchangeable)
        }),
        Trial::test("residual_cards_are_checked", || common::catch(residual_cards_are_checked)),
    ];
    libtest_mimic::run(&args, trials.into_iter().map(|t| t.with_ignored_flag(!available)).collect()).exit_code()
}
