//! A time-varying input delay D(t): the exact predictor stays exact, a
//! constant profile is the fixed-delay loop bit for bit, bad profiles and
//! predictors that cannot follow them are refused.

use nop_core::neural::card::seal_text;
use nop_core::neural::ModelCard;
use nop_core::robot::bundled;
use nop_core::rollouts::{self, DatasetArrays, RolloutOptions};
use nop_core::sim::{simulate, DelayVariation, NumericalPredictor, PicardPredictor, Predictor, Reference, Sampling, SimConfig, SimResult};
use nop_core::{Model, NopError};
use std::path::Path;
use std::sync::atomic::{AtomicBool, AtomicUsize};

fn run(model: &Model, config: &SimConfig, sampling: &Sampling, predictor: &mut dyn Predictor) -> nop_core::Result<SimResult> {
    simulate(model, config, sampling, &Reference::from_config(config, model), predictor, 3, 0)
}

fn noise_free(variation: DelayVariation) -> SimConfig {
    SimConfig { duration: 2.0, noise_std_q: 0.0, noise_std_v: 0.0, delay_variation: variation, ..SimConfig::default() }
}

fn profiles() -> Vec<DelayVariation> {
    vec![
        DelayVariation::Sinusoid { amplitude: 0.08, frequency: 3.0 },
        // Up by 0.1 s at 0.5 s (the plant holds its input), down by 0.2 s at 1.2 s (inputs overtaken).
        DelayVariation::Piecewise { times: vec![0.5, 1.2], delays: vec![0.3, 0.1] },
    ]
}

#[test]
fn the_exact_predictor_is_exact_under_a_varying_delay() {
    let model = bundled::xarm6();
    for variation in profiles() {
        for sampling in [Sampling::Uniform { h: 0.001 }, Sampling::Bounded { h_min: 0.02, h_max: 0.1 }] {
            let config = noise_free(variation.clone());
            let r = run(&model, &config, &sampling, &mut NumericalPredictor::exact()).unwrap();
            let (lo, hi) = (r.horizon_steps.iter().min().unwrap(), r.horizon_steps.iter().max().unwrap());
            assert!(hi - lo >= 100, "{variation:?}: the horizon varies ({lo}..{hi} steps)");
            let err = r.state_prediction_error();
            assert!(err.len() > 1000);
            let worst = err.iter().cloned().fold(0.0, f64::max);
            assert!(worst <= 1e-9, "{variation:?} {sampling:?}: max |Ẑ_k − X(σ_k)| = {worst:e}");
            // The same Ẑ against X(t_k + D_0), the fixed-delay horizon, is far off:
            // the test would see a wrong horizon.
            let w = r.state_dim;
            let fixed = (0..r.t.len() - r.delay_steps)
                .map(|k| (0..w).map(|i| (r.z[k * w + i] - r.x[(k + r.delay_steps) * w + i]).powi(2)).sum::<f64>().sqrt())
                .fold(0.0, f64::max);
            assert!(fixed > 1e-4, "{variation:?}: against the fixed horizon {fixed:e}");
            assert!(r.x.iter().any(|v| v.abs() > 0.05), "the robot moved");
        }
    }
}

#[test]
fn a_coarse_predictor_follows_a_varying_delay_to_its_accuracy() {
    let model = bundled::xarm6();
    let config = SimConfig { predictor_step: 0.01, ..noise_free(profiles().remove(0)) };
    let r = run(&model, &config, &Sampling::Bounded { h_min: 0.02, h_max: 0.1 }, &mut NumericalPredictor::from_config(&config)).unwrap();
    let worst = r.state_prediction_error().iter().cloned().fold(0.0, f64::max);
    assert!(worst > 0.0 && worst < 1e-4, "10 ms steps: {worst:e}");
}

#[test]
fn a_constant_profile_is_the_fixed_delay_loop_bit_for_bit() {
    let model = bundled::xarm6();
    let fixed = SimConfig { duration: 1.5, ..SimConfig::default() };
    let constant =
        SimConfig { delay_variation: DelayVariation::Piecewise { times: vec![0.0], delays: vec![fixed.delay] }, ..fixed.clone() };
    let sampling = Sampling::paper();
    let a = run(&model, &fixed, &sampling, &mut NumericalPredictor::exact()).unwrap();
    let b = run(&model, &constant, &sampling, &mut NumericalPredictor::exact()).unwrap();
    assert!(a.horizon_steps.is_empty() && b.horizon_steps.iter().all(|&h| h == fixed.delay_steps()));
    assert_eq!(a.x, b.x);
    assert_eq!(a.z, b.z);
    assert_eq!(a.u_cmd, b.u_cmd);
    assert_eq!(a.u_applied, b.u_applied);
    assert_eq!(a.state_prediction_error(), b.state_prediction_error());
}

#[test]
fn bad_profiles_and_fixed_horizon_predictors_are_refused() {
    let model = bundled::xarm6();
    let fast = noise_free(DelayVariation::Sinusoid { amplitude: 0.1, frequency: 12.0 });
    match run(&model, &fast, &Sampling::paper(), &mut NumericalPredictor::exact()) {
        Err(NopError::Config { field, .. }) => assert_eq!(field, "delay_variation.frequency"),
        other => panic!("{:?}", other.map(|r| r.predictor)),
    }
    let config = noise_free(profiles().remove(0));
    match run(&model, &config, &Sampling::paper(), &mut PicardPredictor::from_config(&config)) {
        Err(NopError::Config { field, expected, .. }) => {
            assert_eq!(field, "delay_variation");
            assert!(expected.contains("picard"), "{expected}");
        }
        other => panic!("{:?}", other.map(|r| r.predictor)),
    }
}

fn pairs(config: &SimConfig, options: &RolloutOptions, seed: u64) -> DatasetArrays<f64> {
    let (cancel, done) = (AtomicBool::new(false), AtomicUsize::new(0));
    rollouts::generate::<f64>(&bundled::xarm6(), None, config, options, seed, &cancel, &done).unwrap()
}

#[test]
fn varying_delay_pairs_hold_the_padded_line_its_horizon_and_the_exact_future() {
    // Noise-free measurements: every label must be the plant's own state at σ_k.
    let model = bundled::xarm6();
    let config = noise_free(DelayVariation::Sinusoid { amplitude: 0.05, frequency: 3.0 });
    let options = RolloutOptions { n_pairs: 150, stride: 10, ..RolloutOptions::default() };
    let d = pairs(&config, &options, 5);
    let (n, w, n_max, dt) = (model.nv(), 2 * model.nv(), config.max_delay_steps(), config.dt);
    assert_eq!(n_max, 250);
    assert_eq!(d.input_history.len(), 150 * n_max * n);
    // The same rollout (seed 5, index 0), recorded: pair j is its step 10 j.
    let rcfg = rollouts::rollout_config(&config, &options, &model, 5, 0);
    let reference = Reference::from_config(&rcfg, &model);
    let r = simulate(&model, &rcfg, &options.sampling, &reference, &mut NumericalPredictor::exact(), 5, 0).unwrap();
    let mut lengths = std::collections::BTreeSet::new();
    for j in 0..d.time.len() {
        let k = j * options.stride;
        let len = r.horizon_steps[k];
        assert!((d.delay[j] - len as f64 * dt).abs() < 1e-12, "pair {j}: delay {} for L = {len}", d.delay[j]);
        lengths.insert(len);
        let hist = &d.input_history[j * n_max * n..(j + 1) * n_max * n];
        // The real rows: the inputs the plant applies at steps k .. k + L − 1 (the hold before the first command arrives).
        for i in 0..len {
            assert_eq!(&hist[i * n..(i + 1) * n], &r.u_applied[(k + i) * n..(k + i + 1) * n], "pair {j} row {i}");
        }
        // The padding: the newest real input repeated.
        for i in len..n_max {
            assert_eq!(&hist[i * n..(i + 1) * n], &hist[(len - 1) * n..len * n], "pair {j} padded row {i}");
        }
        let label = &d.prediction[j * w..(j + 1) * w];
        let future = &r.x[(k + len) * w..(k + len + 1) * w];
        let err = label.iter().zip(future).map(|(a, b)| (a - b).abs()).fold(0.0, f64::max);
        assert!(err <= 1e-9, "pair {j}: |P(0) − X(t_σ)| = {err:e}");
        // label_pair on the unpadded rows recomputes it.
        let desired = &d.reference[j * 51 * 3 * n..(j + 1) * 51 * 3 * n];
        let (p0, _) = rollouts::label_pair(&model, &config, &d.measurement[j * w..(j + 1) * w], &hist[..len * n], desired).unwrap();
        assert_eq!(p0, label);
    }
    assert!(lengths.len() > 20, "the horizon varies: {lengths:?}");
}

#[test]
fn constant_delay_pairs_are_unchanged_by_the_delay_field() {
    // A constant profile written as piecewise runs the varying-delay code path: same pairs bit for bit.
    let fixed = SimConfig { duration: 1.0, ..SimConfig::default() };
    let piecewise =
        SimConfig { delay_variation: DelayVariation::Piecewise { times: vec![0.0], delays: vec![fixed.delay] }, ..fixed.clone() };
    let options = RolloutOptions { n_pairs: 80, stride: 25, ..RolloutOptions::default() };
    let (a, b) = (pairs(&fixed, &options, 2), pairs(&piecewise, &options, 2));
    assert_eq!(a.input_history, b.input_history);
    assert_eq!(a.prediction, b.prediction);
    assert_eq!(a.measurement, b.measurement);
    assert_eq!(a.reference, b.reference);
    assert_eq!(a.horizon, b.horizon);
    assert!(a.delay.iter().chain(&b.delay).all(|&d| (d - 0.2).abs() < 1e-12));
}

const CARD: &str = r#"{"format": "nop-model-card/1", "name": "m", "case": 2, "dt": 0.001, "delay": 0.2, "delay_steps": 250,
  "horizon": 0.05, "horizon_points": 51, "robot": {"name": "xarm6", "nv": 6, "dynamics_hash": "40c01cb5ab660e7bf190a9789b72074465daabdf4bfeca7615d9825aa5c7302d"}, "onnx_sha256": "00" EXTRA}"#;

/// The card with `extra` fields, sealed as `ModelCard::write` would (the fields are what is tested).
fn card(extra: &str) -> nop_core::Result<ModelCard> {
    let path = Path::new("m.json");
    ModelCard::parse(&seal_text(&CARD.replace(" EXTRA", extra), path)?, path)
}

fn field_of(e: NopError) -> (String, String) {
    match e {
        NopError::Config { field, expected, .. } => (field, expected),
        other => panic!("expected a Config error, got {other:?}"),
    }
}

const DELAY_INPUT: &str =
    r#", "delay_input": {"max_delay_steps": 250, "variation": {"kind": "sinusoid", "amplitude": 0.05, "frequency": 1.0}}"#;

#[test]
fn delay_input_cards_take_the_delay_and_check_the_largest_delay() {
    let model = bundled::xarm6();
    let c = card(DELAY_INPUT).unwrap();
    let d = c.delay_input.as_ref().unwrap();
    assert_eq!((d.max_delay_steps, &d.variation), (250, &DelayVariation::Sinusoid { amplitude: 0.05, frequency: 1.0 }));
    let io = c.io();
    assert_eq!(io.inputs.last().unwrap(), &("delay", vec![-1, 1]));
    assert_eq!(io.inputs[1], ("input_history", vec![-1, 250, 6]));
    assert_eq!((c.extra_name(), c.extra_len()), (Some("delay"), 1));
    // It serves a varying delay up to N_max, and a constant one within it.
    let varying = noise_free(DelayVariation::Sinusoid { amplitude: 0.05, frequency: 1.0 });
    c.check(&model, &varying, 2).unwrap();
    c.check(&model, &SimConfig { delay: 0.15, ..SimConfig::default() }, 2).unwrap();
    let longer = SimConfig { delay_variation: DelayVariation::Sinusoid { amplitude: 0.06, frequency: 1.0 }, ..varying.clone() };
    let (f, expected) = field_of(c.check(&model, &longer, 2).unwrap_err());
    assert_eq!(f, "model.delay_input.max_delay_steps");
    assert!(expected.contains("at least 260 steps"), "{expected}");
    // A fixed-delay card refuses a varying delay, naming it.
    let fixed = card("").unwrap();
    assert!(fixed.delay_input.is_none() && fixed.io().inputs.len() == 2);
    let (f, expected) = field_of(fixed.check(&model, &varying, 2).unwrap_err());
    assert_eq!(f, "model.delay_input");
    assert!(expected.contains("sinusoid") && expected.contains("constant delay"), "{expected}");
}

#[test]
fn malformed_delay_input_cards_are_refused() {
    let message = |extra: &str| match card(extra) {
        Err(NopError::Model { message, .. }) => message,
        other => panic!("{extra}: {other:?}"),
    };
    assert!(message(&DELAY_INPUT.replace("250", "200")).contains("max_delay_steps"));
    assert!(message(&DELAY_INPUT.replace("sinusoid", "wobble")).contains("delay_input.variation"));
    assert!(message(&DELAY_INPUT.replace("0.05", "0.5")).contains("delay_input.variation"));
    assert!(message(&format!(r#"{DELAY_INPUT}, "residual": {{"coarse_step": 0.05}}"#)).contains("delay_input"));
    let case1 = CARD.replace("\"case\": 2", "\"case\": 1").replace(" EXTRA", DELAY_INPUT);
    assert!(
        matches!(ModelCard::parse(&seal_text(&case1, Path::new("m.json")).unwrap(), Path::new("m.json")), Err(NopError::Model { message, .. }) if message.contains("delay_input"))
    );
}
