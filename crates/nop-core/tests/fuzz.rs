//! Property-based fuzzing of the readers and checks that take user input: URDF
//! text (mutated valid descriptions and random trees), configurations,
//! sampling schedules and model cards. Each must give a typed error or a
//! result that holds its invariants; never a panic, a hang or a non-finite
//! number passed on. Fixed seed; cases per property from NOP_FUZZ_CASES
//! (default 64: the CI budget). A long run:
//! `NOP_FUZZ_CASES=100000 cargo test --release -p nop-core --test fuzz`.

mod common;

use std::path::Path;

use nop_core::neural::card::{seal_text, CARD_SEAL};
use nop_core::neural::ModelCard;
use nop_core::sim::{simulate, NumericalPredictor, Reference, Sampling, SimConfig};
use nop_core::{Data, Model, NopError};
use proptest::prelude::*;
use proptest::test_runner::{Config, RngAlgorithm, TestRng, TestRunner};

fn runner() -> TestRunner {
    let cases = std::env::var("NOP_FUZZ_CASES").ok().and_then(|c| c.parse().ok()).unwrap_or(64);
    let config = Config { cases, failure_persistence: None, ..Config::default() };
    TestRunner::new_with_rng(config, TestRng::from_seed(RngAlgorithm::ChaCha, &[7; 32]))
}

const XARM6: &str = include_str!("../../../python/nop/data/xarm6.urdf");

/// Edits that hostile or careless files make: bytes cut, duplicated or replaced,
/// numbers swapped for extreme ones, tags nested or closed early.
#[derive(Clone, Debug)]
enum Edit {
    Cut(usize, usize),
    Duplicate(usize, usize),
    Insert(usize, String),
    Number(usize, String),
}

fn edit() -> impl Strategy<Value = Edit> {
    let extreme = prop_oneof![
        Just("NaN".to_string()),
        Just("inf".to_string()),
        Just("-1e308".to_string()),
        Just("1e300".to_string()),
        Just("-0".to_string()),
        Just("0".to_string()),
        Just("-5".to_string()),
        Just("1e-320".to_string()),
        any::<f64>().prop_map(|x| x.to_string()),
    ];
    let fragment = prop_oneof![
        Just("<joint name=\"x\" type=\"revolute\">".to_string()),
        Just("</link>".to_string()),
        Just("<mimic joint=\"joint1\"/>".to_string()),
        Just("<limit/>".to_string()),
        Just("<!-- c -->".to_string()),
        Just("<a><b><c><d><e>".to_string()),
        Just("&amp;&#0;".to_string()),
        "[<>/=\" a-z0-9]{0,12}",
    ];
    prop_oneof![
        (any::<usize>(), 0usize..64).prop_map(|(a, n)| Edit::Cut(a, n)),
        (any::<usize>(), 0usize..256).prop_map(|(a, n)| Edit::Duplicate(a, n)),
        (any::<usize>(), fragment).prop_map(|(a, s)| Edit::Insert(a, s)),
        (any::<usize>(), extreme).prop_map(|(a, s)| Edit::Number(a, s)),
    ]
}

fn apply(text: &str, edits: &[Edit]) -> String {
    let mut s = text.as_bytes().to_vec();
    for e in edits {
        let at = |a: usize, len: usize| if len == 0 { 0 } else { a % len };
        match e {
            Edit::Cut(a, n) => {
                let i = at(*a, s.len());
                let j = (i + n).min(s.len());
                s.drain(i..j);
            }
            Edit::Duplicate(a, n) => {
                let i = at(*a, s.len());
                let j = (i + n).min(s.len());
                let piece = s[i..j].to_vec();
                s.splice(j..j, piece);
            }
            Edit::Insert(a, t) => {
                let i = at(*a, s.len() + 1);
                s.splice(i..i, t.bytes());
            }
            Edit::Number(a, t) => {
                // Replace the next number after a random position.
                let i = at(*a, s.len());
                if let Some(k) = s[i..].iter().position(|b| b.is_ascii_digit()) {
                    let start = i + k;
                    let end = start
                        + s[start..]
                            .iter()
                            .position(|b| !(b.is_ascii_digit() || *b == b'.' || *b == b'e' || *b == b'-'))
                            .unwrap_or(s.len() - start);
                    s.splice(start..end, t.bytes());
                }
            }
        }
    }
    String::from_utf8_lossy(&s).into_owned()
}

/// A loaded model must hold its invariants and give finite dynamics for moderate inputs.
fn check_model(model: &Model, seed: u64) -> Result<(), TestCaseError> {
    let n = model.nv();
    // Per body (a mimic joint's included: nb ≥ nv).
    for i in 0..model.nb() {
        prop_assert!(model.parent[i] == nop_core::robot::model::WORLD || model.parent[i] < i);
        prop_assert!(model.inertia[i].mass.is_finite() && model.inertia[i].mass >= 0.0);
    }
    let mut rng = common::rng(seed);
    let (q, v, tau) = (common::uniform(&mut rng, n, 1.0), common::uniform(&mut rng, n, 1.0), common::uniform(&mut rng, n, 1.0));
    let mut data = Data::new(model);
    if n == 0 {
        return Ok(());
    }
    // The mass matrix of a sound model is symmetric positive definite.
    let m = nalgebra::DMatrix::from_row_slice(n, n, nop_core::crba(model, &mut data, &q).expect("crba"));
    let eigen = m.clone().symmetric_eigen().eigenvalues;
    let (lo, hi) = (eigen.min(), eigen.max());
    prop_assert!(lo > 0.0 && hi.is_finite(), "M(q) eigenvalues {eigen:?}");
    let ddq = nop_core::aba(model, &mut data, &q, &v, &tau).map(|a| a.to_vec());
    if let Ok(ddq) = ddq {
        if ddq.iter().all(|x| x.is_finite()) {
            let back = nop_core::rnea(model, &mut data, &q, &v, &ddq).expect("rnea of finite inputs").to_vec();
            let scale = tau.iter().chain(&back).fold(1.0_f64, |m, x| m.max(x.abs()));
            // Round-off grows with the condition number of M: a sound but badly
            // conditioned model (a 5e9 kg·m² link beside a 1e-3 one) loses digits.
            let tol = (1e-9_f64).max(1e-13 * hi / lo * n as f64) * scale;
            for (a, b) in back.iter().zip(&tau) {
                prop_assert!((a - b).abs() <= tol, "RNEA(ABA(τ)) = {back:?}, τ = {tau:?}, cond(M) = {:e}", hi / lo);
            }
        }
    }
    Ok(())
}

#[test]
fn mutated_urdf_text_is_a_urdf_error_or_a_sound_model() {
    let mut runner = runner();
    let parsed = std::cell::Cell::new(0usize);
    runner
        .run(&(proptest::collection::vec(edit(), 1..6), any::<u64>()), |(edits, seed)| {
            let text = apply(XARM6, &edits);
            match Model::from_urdf_str(&text) {
                Ok(model) => {
                    parsed.set(parsed.get() + 1);
                    check_model(&model, seed)?;
                }
                Err(NopError::Urdf { message, .. }) => prop_assert!(!message.is_empty()),
                Err(other) => prop_assert!(false, "not a URDF error: {other:?}"),
            }
            Ok(())
        })
        .unwrap();
    eprintln!("mutated URDF: {} cases, {} loaded", runner.config().cases, parsed.get());
}

#[test]
fn random_urdf_trees_load_with_sound_dynamics() {
    runner()
        .run(&(any::<u64>(), 1usize..12), |(seed, links)| {
            let model = Model::from_urdf_str(&common::random_urdf(seed, links)).map_err(|e| TestCaseError::fail(e.to_string()))?;
            check_model(&model, seed)
        })
        .unwrap();
}

fn config_strategy() -> impl Strategy<Value = SimConfig> {
    let value =
        prop_oneof![Just(0.0), Just(-1.0), Just(f64::NAN), Just(f64::INFINITY), Just(1e300), Just(1e-300), 0.0001f64..2.0, any::<f64>(),];
    (value.clone(), value.clone(), value.clone(), value.clone(), value.clone(), value, 0usize..5, any::<usize>()).prop_map(
        |(dt, delay, duration, kp, noise, step, substeps, iterations)| SimConfig {
            dt: if dt > 0.0005 && dt < 0.01 { 0.001 } else { dt },
            delay: if delay.is_finite() && delay.abs() < 1.0 { (delay.abs() * 100.0).round() / 1000.0 } else { delay },
            duration: if duration.is_finite() && duration.abs() < 2.0 { (duration.abs() * 100.0).round() / 1000.0 } else { duration },
            kp,
            noise_std_q: noise,
            predictor_step: if step.is_finite() && step.abs() < 1.0 { (step.abs() * 50.0).round() / 1000.0 } else { step },
            picard_substeps: substeps,
            picard_max_iterations: iterations,
            ..SimConfig::default()
        },
    )
}

#[test]
fn configs_are_config_errors_or_run() {
    let model = nop_core::robot::bundled::xarm6();
    runner()
        .run(&config_strategy(), |config| {
            match config.validate(&model) {
                Err(NopError::Config { field, .. }) => prop_assert!(!field.is_empty()),
                Err(other) => prop_assert!(false, "not a config error: {other:?}"),
                Ok(()) => {
                    // Valid configs run (short ones only: the strategy keeps most of them short).
                    if config.steps() <= 300 {
                        let reference = Reference::from_config(&config, &model);
                        let r = simulate(
                            &model,
                            &config,
                            &Sampling::Uniform { h: 0.05 },
                            &reference,
                            &mut NumericalPredictor::from_config(&config),
                            0,
                            0,
                        );
                        match r {
                            Ok(r) => prop_assert!(r.x.iter().all(|x| x.is_finite())),
                            Err(NopError::Divergence { .. }) => {}
                            Err(other) => prop_assert!(false, "valid config failed: {other:?}"),
                        }
                    }
                }
            }
            Ok(())
        })
        .unwrap();
}

#[test]
fn schedules_are_config_errors_or_valid() {
    let value = prop_oneof![Just(0.0), Just(-0.1), Just(f64::NAN), Just(f64::INFINITY), Just(1e300), 0.0f64..0.3, any::<f64>()];
    let sampling = prop_oneof![
        value.clone().prop_map(|h| Sampling::Uniform { h }),
        (value.clone(), value.clone()).prop_map(|(h_min, h_max)| Sampling::Bounded { h_min, h_max }),
        (value.clone(), value.clone()).prop_map(|(h, p)| Sampling::Dropout { base: Box::new(Sampling::Uniform { h }), p }),
        proptest::collection::vec(value, 0..20).prop_map(|times| Sampling::At { times }),
    ];
    runner()
        .run(&sampling, |s| {
            match s.validate(0.001) {
                Err(NopError::Config { .. }) => {}
                Err(other) => prop_assert!(false, "not a config error: {other:?}"),
                Ok(()) => {
                    let mut rng = common::rng(3);
                    if let Ok(schedule) = s.draw(0.001, 2000, &mut rng) {
                        prop_assert!(schedule.sample_steps.first() == Some(&0));
                        prop_assert!(schedule.sample_steps.windows(2).all(|w| w[0] < w[1]));
                        prop_assert!(schedule.sample_steps.iter().all(|&k| k < 2000));
                    }
                }
            }
            Ok(())
        })
        .unwrap();
}

const CARD: &str = include_str!("../../../python/nop/models/xarm6_case2.json");

#[test]
fn mutated_model_cards_are_model_errors_or_parse() {
    runner()
        .run(&proptest::collection::vec(edit(), 1..5), |edits| {
            let text = apply(CARD, &edits);
            let path = Path::new("fuzz.json");
            // As edited (the seal refuses what changed the contents), then sealed again, as a
            // user's deliberate edit would be: the field checks' turn.
            let original = ModelCard::parse(CARD, path).unwrap();
            match ModelCard::parse(&text, path) {
                Ok(card) => prop_assert!(card == original, "an edit loaded as another card"),
                Err(NopError::Model { message, .. }) => prop_assert!(!message.is_empty()),
                Err(other) => prop_assert!(false, "not a model error: {other:?}"),
            }
            let Ok(resealed) = seal_text(&text, path) else { return Ok(()) };
            match ModelCard::parse(&resealed, path) {
                Ok(card) => {
                    prop_assert!(card.case == 1 || card.case == 2);
                    prop_assert!(card.delay_steps <= nop_core::limits::MAX_DELAY_STEPS);
                }
                Err(NopError::Model { .. }) => {}
                Err(other) => prop_assert!(false, "not a model error: {other:?}"),
            }
            Ok(())
        })
        .unwrap();
}

/// Single-byte flips (four masks) at 1 500 spread positions of the bundled case-2 card: each is a
/// `Model` error or the very same card (a flip that leaves the JSON's values as they were),
/// never another valid card. Without the seal about half the flips loaded as other cards.
#[test]
fn flipped_bytes_of_a_sealed_card_never_load_as_another_card() {
    let path = Path::new("flipped.json");
    let original = ModelCard::parse(CARD, path).unwrap();
    let bytes = CARD.as_bytes();
    let (mut refused, mut same, mut seal_named) = (0, 0, 0);
    for pos in (0..bytes.len()).step_by((bytes.len() / 1500).max(1)) {
        for mask in [0x01u8, 0x04, 0x20, 0x80] {
            let mut flipped = bytes.to_vec();
            flipped[pos] ^= mask;
            let Ok(text) = std::str::from_utf8(&flipped) else {
                refused += 1; // read_to_string refuses a card that is not UTF-8 (an Io error)
                continue;
            };
            match ModelCard::parse(text, path) {
                Ok(card) => {
                    assert!(card == original, "a flip of byte {pos} (mask {mask:#04x}) loaded as another card");
                    same += 1;
                }
                Err(NopError::Model { path: p, message }) => {
                    assert_eq!(p, "flipped.json");
                    seal_named += usize::from(message.contains(CARD_SEAL));
                    refused += 1;
                }
                Err(other) => panic!("a flip of byte {pos}: not a model error: {other:?}"),
            }
        }
    }
    // Most flips break the JSON; those that keep it valid JSON are the seal's to refuse.
    assert!(seal_named > 0 && refused + same == 4 * bytes.len().div_ceil((bytes.len() / 1500).max(1)), "{refused} {seal_named} {same}");
}

/// The seal is over the card's values, not its text: reformatted (compact, keys in another
/// order) the card loads the same; a value edited is refused until the card is sealed again.
#[test]
fn a_cards_seal_covers_its_values_not_its_formatting() {
    let path = Path::new("card.json");
    let original = ModelCard::parse(CARD, path).unwrap();
    let mut v: serde_json::Value = serde_json::from_str(CARD).unwrap();
    let map = v.as_object_mut().unwrap();
    let mut keys: Vec<String> = map.keys().cloned().collect();
    keys.reverse();
    let reordered: serde_json::Map<String, serde_json::Value> = keys.iter().map(|k| (k.clone(), map[k].clone())).collect();
    let compact = serde_json::to_string(&serde_json::Value::Object(reordered.clone())).unwrap();
    assert_eq!(ModelCard::parse(&compact, path).unwrap(), original);
    assert_eq!(nop_core::neural::card::canonical_json(&serde_json::from_str(&compact).unwrap()), {
        nop_core::neural::card::canonical_json(&serde_json::from_str(CARD).unwrap())
    });
    let mut edited = reordered;
    edited.insert("dt".into(), serde_json::json!(0.002));
    let text = serde_json::to_string(&serde_json::Value::Object(edited)).unwrap();
    match ModelCard::parse(&text, path) {
        Err(NopError::Model { message, .. }) => assert!(message.contains("edited or damaged"), "{message}"),
        other => panic!("{other:?}"),
    }
    assert_eq!(ModelCard::parse(&seal_text(&text, path).unwrap(), path).unwrap().dt, 0.002);
    // Without the seal: refused, saying how to seal it.
    let mut unsealed: serde_json::Value = serde_json::from_str(CARD).unwrap();
    unsealed.as_object_mut().unwrap().shift_remove(CARD_SEAL);
    match ModelCard::parse(&unsealed.to_string(), path) {
        Err(NopError::Model { message, .. }) => assert!(message.contains("has no 'card_sha256'") && message.contains("nop card reseal")),
        other => panic!("{other:?}"),
    }
}
