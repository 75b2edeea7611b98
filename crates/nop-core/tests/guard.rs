//! The deployment guard around the neural predictors: bit-identical where
//! the operator agrees with the coarse check, the exact numerical predictor
//! where it does not, every fallback counted. Needs ONNX Runtime as
//! tests/neural.rs does (skipped loudly without it, or failing under
//! NOP_REQUIRE_ONNXRUNTIME=1); the card and config checks run without it.

mod common;

use std::path::{Path, PathBuf};
use std::process::ExitCode;

use libtest_mimic::{Arguments, Trial};

use nop_core::neural::card::seal_text;
use nop_core::neural::{Envelope, ModelCard, Operator, OperatorOptions};
use nop_core::robot::bundled::xarm6;
use nop_core::sim::{
    simulate, Case1Predictor, Case2Predictor, GuardedPredictor, NumericalPredictor, Predictor, Reference, Sampling, SimConfig, SimResult,
};
use nop_core::NopError;

fn operator(case: u8) -> Operator {
    let path = PathBuf::from(env!("CARGO_MANIFEST_DIR")).join(format!("../../python/nop/models/xarm6_case{case}.onnx"));
    Operator::load(&OperatorOptions::new(&path)).expect("the bundled model loads")
}

fn run(config: &SimConfig, sampling: &Sampling, predictor: &mut dyn Predictor, seed: u64) -> nop_core::Result<SimResult> {
    let model = xarm6();
    simulate(&model, config, sampling, &Reference::from_config(config, &model), predictor, seed, 0)
}

fn guarded(case: u8, config: &SimConfig) -> GuardedPredictor {
    let op = operator(case);
    let envelope = op.card.envelope.clone();
    let inner: Box<dyn Predictor + Send> = if case == 1 { Box::new(Case1Predictor::new(op)) } else { Box::new(Case2Predictor::new(op)) };
    GuardedPredictor::new(inner, config, envelope)
}

fn stat(r: &SimResult, name: &str) -> f64 {
    r.stats.iter().find(|(k, _)| k == name).unwrap_or_else(|| panic!("no stat {name} in {:?}", r.stats)).1
}

fn rms_tracking(r: &SimResult) -> f64 {
    nop_core::sim::simulate::rms(&r.tracking_error())
}

/// On the paper's experiment (its noise, its schedules, 20 s, seeds 0–2) the
/// shipped operators agree with the coarse check at every sample, and the
/// guarded run is the unguarded one bit for bit.
fn the_guard_changes_nothing_where_the_operator_agrees() {
    let config = SimConfig::default();
    for (case, sampling) in [(2, Sampling::paper()), (1, Sampling::Uniform { h: 0.05 })] {
        for seed in 0..3 {
            let plain: Box<dyn Predictor + Send> =
                if case == 1 { Box::new(Case1Predictor::new(operator(1))) } else { Box::new(Case2Predictor::new(operator(2))) };
            let mut plain = plain;
            let a = run(&config, &sampling, plain.as_mut(), seed).unwrap();
            let mut guard = guarded(case, &config);
            let b = run(&config, &sampling, &mut guard, seed).unwrap();
            let largest = guard.distances().iter().copied().fold(0.0, f64::max);
            eprintln!(
                "case{case} seed {seed}: {} fallbacks of {} samples, largest disagreement {largest:.4}",
                guard.fallbacks(),
                guard.samples()
            );
            assert_eq!(guard.fallbacks(), 0, "case{case} seed {seed}: fallbacks on the paper's experiment");
            assert_eq!(guard.samples(), a.schedule.sample_steps.len());
            assert!(largest > 0.0 && largest < config.guard_threshold, "largest disagreement {largest}");
            assert_eq!(a.z, b.z, "case{case} seed {seed}: predictions differ");
            assert_eq!(a.x, b.x, "case{case} seed {seed}: plant states differ");
            assert_eq!(a.u_cmd, b.u_cmd);
            assert_eq!(b.predictor, format!("case{case}+guard"));
            assert_eq!(stat(&b, "guard_fallbacks"), 0.0);
            assert_eq!(stat(&b, "guard_samples"), guard.samples() as f64);
            assert_eq!(stat(&b, "guard_outside_envelope"), 0.0);
            assert_eq!(b.series[0].1.len(), guard.samples());
        }
    }
}

/// At A = 0.3 rad (outside the shipped operators' training reference
/// A = 0.2 rad) the unguarded Case 2 loop diverges; the guarded one falls
/// back at part of the samples, tracks within 5 % of the exact numerical
/// predictor (measured: 0.7–1.6 % at the default threshold 0.1, seeds 0–2), and
/// says so in its notes and stats.
fn the_guard_falls_back_outside_the_envelope_and_counts_it() {
    let config = SimConfig { reference_amplitude: 0.3, ..SimConfig::default() };
    let sampling = Sampling::paper();
    for seed in 0..3 {
        let e = run(&config, &sampling, &mut Case2Predictor::new(operator(2)), seed).unwrap_err();
        assert!(matches!(e, NopError::Divergence { .. }), "unguarded case2 at A = 0.3: {e:?}");
        let mut guard = guarded(2, &config);
        let g = run(&config, &sampling, &mut guard, seed).unwrap();
        let exact = run(&config, &sampling, &mut NumericalPredictor::exact(), seed).unwrap();
        let ratio = rms_tracking(&g) / rms_tracking(&exact);
        eprintln!(
            "case2+guard at A = 0.3, seed {seed}: {} of {} samples fell back, tracking {ratio:.4}× numerical",
            guard.fallbacks(),
            guard.samples()
        );
        assert!(guard.fallbacks() > 0 && guard.fallbacks() < guard.samples(), "{} of {}", guard.fallbacks(), guard.samples());
        assert!((ratio - 1.0).abs() < 0.05, "guarded case2 tracking {ratio}× the numerical predictor");
        assert_eq!(stat(&g, "guard_fallbacks"), guard.fallbacks() as f64);
        assert_eq!(stat(&g, "guard_outside_envelope"), 1.0);
        assert!(g.notes.iter().any(|n| n.contains(&format!("at {} of {} samples", guard.fallbacks(), guard.samples()))), "{:?}", g.notes);
        assert!(g.notes.iter().any(|n| n.contains("outside the model card's envelope")), "{:?}", g.notes);
    }
    // Case 1 at A = 0.3 diverges unguarded; guarded it runs to the end.
    let sampling = Sampling::Uniform { h: 0.05 };
    assert!(run(&config, &sampling, &mut Case1Predictor::new(operator(1)), 0).is_err());
    let mut guard = guarded(1, &config);
    let g = run(&config, &sampling, &mut guard, 0).unwrap();
    let exact = run(&config, &sampling, &mut NumericalPredictor::exact(), 0).unwrap();
    let ratio = rms_tracking(&g) / rms_tracking(&exact);
    eprintln!("case1+guard at A = 0.3: {} of {} samples fell back, tracking {ratio:.4}× numerical", guard.fallbacks(), guard.samples());
    assert!(guard.fallbacks() > 0);
    assert!((ratio - 1.0).abs() < 0.05, "guarded case1 tracking {ratio}× the numerical predictor");
}

/// A guard that rejects every sample is the exact numerical predictor.
fn a_guard_that_always_falls_back_is_the_numerical_predictor() {
    let config = SimConfig { duration: 2.0, guard_threshold: 1e-300, ..SimConfig::default() };
    let sampling = Sampling::paper();
    let mut guard = guarded(2, &config);
    let g = run(&config, &sampling, &mut guard, 0).unwrap();
    let exact = run(&config, &sampling, &mut NumericalPredictor::exact(), 0).unwrap();
    assert_eq!(guard.fallbacks(), guard.samples());
    assert_eq!(g.z, exact.z);
    assert_eq!(g.x, exact.x);
}

const CARD: &str = r#"{"format": "nop-model-card/1", "name": "m", "case": 2, "dt": 0.001, "delay": 0.2, "delay_steps": 200,
  "horizon": 0.05, "horizon_points": 51, "robot": {"name": "xarm6", "nv": 6, "dynamics_hash": "40c01cb5ab660e7bf190a9789b72074465daabdf4bfeca7615d9825aa5c7302d"}, "onnx_sha256": "00" EXTRA}"#;

/// The card with `extra` fields, sealed as `ModelCard::write` would (the fields are what is tested).
fn card(extra: &str) -> nop_core::Result<ModelCard> {
    let path = Path::new("m.json");
    ModelCard::parse(&seal_text(&CARD.replace(" EXTRA", extra), path)?, path)
}

fn cards_record_their_envelope() {
    assert_eq!(card("").unwrap().envelope, None);
    let e = card(r#", "envelope": {"amplitude": [0, 0.5], "frequency": [0.2, 1.5]}"#).unwrap().envelope.unwrap();
    assert_eq!(e, Envelope { amplitude: [0.0, 0.5], frequency: [0.2, 1.5] });
    assert!(e.contains(0.5, 0.2) && e.contains(0.0, 1.5) && !e.contains(0.51, 1.0) && !e.contains(0.3, 0.1));
    // Without the field: the ranges of its training rollouts.
    let old = card(r#", "dataset": {"options": {"amplitude_range": [0.2, 0.2], "frequency_range": [0.6, 0.6]}}"#).unwrap();
    assert_eq!(old.envelope, Some(Envelope { amplitude: [0.2, 0.2], frequency: [0.6, 0.6] }));
    // The shipped cards have no field and give the paper's reference.
    let path = PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("../../python/nop/models/xarm6_case2.json");
    assert_eq!(ModelCard::load(&path).unwrap().envelope, Some(Envelope { amplitude: [0.2, 0.2], frequency: [0.6, 0.6] }));
    for bad in [
        r#"{"amplitude": [0.5, 0], "frequency": [0.2, 1.5]}"#,
        r#"{"amplitude": [0], "frequency": [0.2, 1.5]}"#,
        r#"{"amplitude": [0, 0.5]}"#,
    ] {
        let e = card(&format!(r#", "envelope": {bad}"#)).unwrap_err();
        assert!(matches!(e, NopError::Model { .. }) && e.to_string().contains("envelope"), "{bad}: {e}");
    }
}

fn guard_parameters_are_checked() {
    let model = xarm6();
    for (config, field) in [
        (SimConfig { guard_step: 0.0, ..SimConfig::default() }, "guard_step"),
        (SimConfig { guard_step: 0.0005, ..SimConfig::default() }, "guard_step"),
        (SimConfig { guard_step: 1e6, ..SimConfig::default() }, "guard_step"),
        (SimConfig { guard_threshold: 0.0, ..SimConfig::default() }, "guard_threshold"),
        (SimConfig { guard_threshold: f64::NAN, ..SimConfig::default() }, "guard_threshold"),
    ] {
        match config.validate(&model) {
            Err(NopError::Config { field: f, .. }) => assert_eq!(f, field),
            other => panic!("{field}: {other:?}"),
        }
    }
    assert_eq!(SimConfig::default().guard_step_steps(), 50);
    // Without a guard any delay is valid: a step beyond D is one step over the delay line.
    SimConfig { delay: 0.0, ..SimConfig::default() }.validate(&model).unwrap();
    SimConfig { delay: 0.02, ..SimConfig::default() }.validate(&model).unwrap();
}

fn main() -> ExitCode {
    let args = Arguments::from_args();
    let available = match common::onnx_runtime_available("tests/guard.rs", 3) {
        Ok(available) => available,
        Err(message) => {
            eprintln!("error: {message}");
            return ExitCode::FAILURE;
        }
    };
    let neural: Vec<(&str, fn())> = vec![
        ("the_guard_changes_nothing_where_the_operator_agrees", the_guard_changes_nothing_where_the_operator_agrees),
        ("the_guard_falls_back_outside_the_envelope_and_counts_it", the_guard_falls_back_outside_the_envelope_and_counts_it),
        ("a_guard_that_always_falls_back_is_the_numerical_predictor", a_guard_that_always_falls_back_is_the_numerical_predictor),
    ];
    let mut trials: Vec<Trial> =
        neural.into_iter().map(|(name, f)| Trial::test(name, move || common::catch(f)).with_ignored_flag(!available)).collect();
    trials.push(Trial::test("cards_record_their_envelope", || common::catch(cards_record_their_envelope)));
    trials.push(Trial::test("guard_parameters_are_checked", || common::catch(guard_parameters_are_checked)));
    libtest_mimic::run(&args, trials).exit_code()
}
