//! Every predictor of the one `Predictor` trait in the generic loop, on the
//! unicycle: the classical ones predict what they should (exact, coarse,
//! Picard), the guard falls back exactly when its inner predictor is wrong,
//! and the neural ones refuse what they cannot serve with a typed error
//! naming the field (Case 1 needs a robot; a robot's card is not the
//! unicycle's). The robot through the same trait (`RigidBody`) runs Picard
//! and the guard bit for bit as the robot loop. The neural checks need ONNX
//! Runtime as tests/neural.rs does (skipped loudly without it, or failing
//! under NOP_REQUIRE_ONNXRUNTIME=1).

use std::process::ExitCode;

use libtest_mimic::{Arguments, Trial};
use nop_core::neural::{Operator, OperatorOptions};
use nop_core::robot::bundled;
use nop_core::sim::simulate::{run_loop, LoopSpec};
use nop_core::sim::{
    Case1Predictor, Case2Predictor, GuardedPredictor, NoPrediction, NumericalPredictor, PicardPredictor, Predictor, Reference,
    ResidualPredictor, Sampling, SimConfig,
};
use nop_core::system::{run_system, RigidBody, System, SystemResult, SystemSpec, Unicycle};
use nop_core::NopError;

mod common;

fn load(path: &std::path::Path) -> nop_core::Result<Operator> {
    Operator::load(&OperatorOptions::new(path))
}

fn run<S: System>(system: &S, config: &SimConfig, predictor: &mut dyn Predictor<S>) -> nop_core::Result<SystemResult> {
    let spec = SystemSpec { plant: system, model: system, config, sampling: &Sampling::paper() };
    run_system(&spec, predictor, 3, 0, true, &mut |_, _, _| Ok(()))
}

fn worst(xs: &[f64]) -> f64 {
    xs.iter().cloned().fold(0.0, f64::max)
}

/// Exact measurements, so that the exact predictor's error is rounding only.
fn config() -> SimConfig {
    SimConfig { duration: 10.0, noise_std_q: 0.0, noise_std_v: 0.0, initial_state_range: 0.1, ..SimConfig::default() }
}

fn classical_predictors_predict_the_unicycle() {
    let (unicycle, config) = (Unicycle::default(), config());
    let exact = run(&unicycle, &config, &mut NumericalPredictor::exact()).unwrap();
    let e_exact = worst(&exact.state_prediction_error());
    assert!(e_exact <= 1e-9, "exact: {e_exact:e}");

    // Coarse RK4 at 20 ms over D = 0.2 s: fourth order in the step, far from rounding and from a hold.
    let coarse = run(&unicycle, &config, &mut NumericalPredictor::with_steps(20)).unwrap();
    let e_coarse = worst(&coarse.state_prediction_error());
    let hold = run(&unicycle, &config, &mut NoPrediction).unwrap();
    let e_hold = worst(&hold.state_prediction_error());
    assert!(coarse.z != exact.z && e_coarse < 1e-4, "coarse: {e_coarse:e}");
    assert!(e_hold > 1e-2, "no prediction: Ẑ is the measurement, {e_hold:e} from X(t + D)");

    // Picard (trapezoid, second order in h = dt/M): its error falls about 4× when M doubles.
    let picard = |m| {
        let r = run(&unicycle, &config, &mut PicardPredictor::new(m, 1e-12, 500)).unwrap();
        assert_eq!(r.predictor, "picard");
        assert!(r.notes.iter().any(|n| n.starts_with("picard:")), "{:?}", r.notes);
        worst(&r.state_prediction_error())
    };
    let (e1, e2) = (picard(1), picard(2));
    assert!(e1 < 1e-4 && e1 > 1e-12, "Picard M = 1: {e1:e}");
    let ratio = e1 / e2;
    assert!((3.0..5.0).contains(&ratio), "Picard M = 1 → 2: error ratio {ratio} ({e1:e}, {e2:e})");
}

fn the_guard_checks_any_predictor_of_any_system() {
    let (unicycle, config) = (Unicycle::default(), config());
    // An exact inner predictor agrees with the coarse check: no fallback, Ẑ bit for bit the unguarded one.
    let plain = run(&unicycle, &config, &mut NumericalPredictor::exact()).unwrap();
    let inner: Box<dyn Predictor<Unicycle> + Send> = Box::new(NumericalPredictor::exact());
    let mut guarded = GuardedPredictor::new(inner, &config, None);
    let r = run(&unicycle, &config, &mut guarded).unwrap();
    assert_eq!(r.z, plain.z);
    assert_eq!(r.predictor, "numerical+guard");
    assert_eq!((guarded.fallbacks(), guarded.samples()), (0, plain.schedule.sample_steps.len()));

    // No prediction is 0.2 s of motion (about 0.1 m) off: rejected above a 1 cm threshold at
    // every sample but the first (at t = 0 the line holds the unicycle at rest, so the
    // measurement is the future state), and the exact predictor's Ẑ stands in.
    let config = SimConfig { guard_threshold: 0.01, ..config };
    let inner: Box<dyn Predictor<Unicycle> + Send> = Box::new(NoPrediction);
    let mut guarded = GuardedPredictor::new(inner, &config, None);
    let r = run(&unicycle, &config, &mut guarded).unwrap();
    let d = guarded.distances();
    assert_eq!(d[0], 0.0, "at rest, no prediction is the prediction");
    assert!(d[1..].iter().all(|&d| d > 0.01), "smallest later disagreement {}", d[1..].iter().cloned().fold(f64::INFINITY, f64::min));
    assert_eq!(guarded.fallbacks(), guarded.samples() - 1);
    let second = r.schedule.sample_steps[1];
    assert!(worst(&r.state_prediction_error()[second..]) <= 1e-9, "from the second sample on, Ẑ is the exact predictor's");
}

fn neural_predictors_refuse_what_they_cannot_serve() {
    let models = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("../../python/nop/models");
    let case1 = load(&models.join("xarm6_case1.onnx")).unwrap();
    let (unicycle, config) = (Unicycle::default(), config());
    let field = |e: NopError| match e {
        NopError::Config { field, expected, .. } => (field, expected),
        other => panic!("{other:?}"),
    };
    // Case 1 reads a joint reference over its horizon: a system that is not a robot has none.
    let (f, why) = field(run(&unicycle, &config, &mut Case1Predictor::new(case1)).unwrap_err());
    assert_eq!(f, "predictor");
    assert!(why.contains("not a robot") && why.contains("unicycle"), "{why}");
    // The robot's Case 2 and residual operators: their cards name the robot, not the unicycle.
    let case2 = load(&models.join("xarm6_case2.onnx")).unwrap();
    assert_eq!(field(run(&unicycle, &config, &mut Case2Predictor::new(case2)).unwrap_err()).0, "model.robot");
    let mut residual = ResidualPredictor::new(load(&models.join("xarm6_residual.onnx")).unwrap()).unwrap();
    assert_eq!(field(run(&unicycle, &config, &mut residual).unwrap_err()).0, "model.robot");

    // The robot as a system runs the robot's cards: Case 1 and Case 2 through the generic loop
    // are the robot loop bit for bit.
    let model = bundled::xarm6();
    let config = SimConfig { duration: 1.0, ..SimConfig::default() };
    let body = RigidBody::from_config(&model, &config);
    let reference = Reference::from_config(&config, &model);
    let sampling = Sampling::paper();
    let spec = LoopSpec {
        plant: &model,
        model: &model,
        config: &config,
        sampling: &sampling,
        reference: &reference,
        adaptation: None,
        delays: Default::default(),
    };
    for case in [1u8, 2] {
        let op = || load(&models.join(format!("xarm6_case{case}.onnx"))).unwrap();
        let (mut robot, mut generic): (Box<dyn Predictor + Send>, Box<dyn Predictor<RigidBody> + Send>) = if case == 1 {
            (Box::new(Case1Predictor::new(op())), Box::new(Case1Predictor::new(op())))
        } else {
            (Box::new(Case2Predictor::new(op())), Box::new(Case2Predictor::new(op())))
        };
        let a = run_loop(&spec, robot.as_mut(), 3, 0, true, &mut |_, _, _| Ok(())).unwrap();
        let b = run(&body, &config, generic.as_mut()).unwrap();
        assert_eq!(a.z, b.z, "case {case}");
        assert_eq!(a.x, b.x, "case {case}");
    }
}

fn picard_and_the_guard_on_the_robot_as_a_system_are_the_robot_loop() {
    let model = bundled::xarm6();
    let config = SimConfig { duration: 1.0, ..SimConfig::default() };
    let (body, reference, sampling) = (RigidBody::from_config(&model, &config), Reference::from_config(&config, &model), Sampling::paper());
    let spec = LoopSpec {
        plant: &model,
        model: &model,
        config: &config,
        sampling: &sampling,
        reference: &reference,
        adaptation: None,
        delays: Default::default(),
    };
    let a = run_loop(&spec, &mut PicardPredictor::from_config(&config), 3, 0, true, &mut |_, _, _| Ok(())).unwrap();
    let b = run(&body, &config, &mut PicardPredictor::from_config(&config)).unwrap();
    assert_eq!((a.z, a.x, a.notes), (b.z, b.x, b.notes));
    let robot_inner: Box<dyn Predictor + Send> = Box::new(NumericalPredictor::with_steps(10));
    let body_inner: Box<dyn Predictor<RigidBody> + Send> = Box::new(NumericalPredictor::with_steps(10));
    let a = run_loop(&spec, &mut GuardedPredictor::new(robot_inner, &config, None), 3, 0, true, &mut |_, _, _| Ok(())).unwrap();
    let b = run(&body, &config, &mut GuardedPredictor::new(body_inner, &config, None)).unwrap();
    assert_eq!((a.z, a.x, a.stats), (b.z, b.x, b.stats));
}

/// The generic compensator, driven tick by tick as a user's loop would (its
/// plant the unicycle's RK4 flow), is `run_system`; a late measurement of an
/// exact state gives the Ẑ an on-time one would have.
fn the_system_compensator_step_by_step_is_run_system() {
    use nop_core::sim::rng::{stream_rng, Stream};
    use nop_core::sim::{Compensator, CompensatorOptions, DelayVariation};
    use nop_core::system::Flow;
    let unicycle = Unicycle::default();
    let varying = DelayVariation::Sinusoid { amplitude: 0.05, frequency: 1.5 };
    for config in [SimConfig { duration: 5.0, ..config() }, SimConfig { duration: 5.0, delay_variation: varying, ..config() }] {
        let sampling = Sampling::Uniform { h: 0.02 };
        let spec = SystemSpec { plant: &unicycle, model: &unicycle, config: &config, sampling: &sampling };
        let reference = run_system(&spec, &mut NumericalPredictor::exact(), 3, 0, true, &mut |_, _, _| Ok(())).unwrap();

        let options = CompensatorOptions { max_measurement_age: 0.1, ..CompensatorOptions::default() };
        let mut c = Compensator::for_system(&unicycle, &config, NumericalPredictor::exact(), &options).unwrap();
        let mut x = unicycle.initial_state(&config, &mut stream_rng(3, 0, Stream::InitialState));
        let mut plant = Flow::new(&unicycle, config.dt);
        let (mut xs, mut zs, mut us) = (vec![], vec![], vec![]);
        for k in 0..config.steps() {
            xs.extend_from_slice(&x);
            if k % 20 == 0 {
                c.measure(k as f64 * config.dt, &x).unwrap();
            }
            us.extend_from_slice(c.command(k as f64 * config.dt).unwrap());
            zs.extend_from_slice(c.predicted_state().unwrap());
            let applied = c.applied().to_vec();
            plant.rk4_step(&mut x, &applied);
        }
        assert_eq!(xs, reference.x, "{:?}", config.delay_variation);
        assert_eq!(zs, reference.z);
        assert_eq!(us, reference.u_cmd);
        assert_eq!(c.stats().measurements as usize, reference.schedule.sample_steps.len());
    }

    // Late: the state of tick 990 reported at tick 1000 is predicted then and flowed forward.
    let config = SimConfig { duration: 2.0, ..config() };
    let options = CompensatorOptions { max_measurement_age: 0.1, ..CompensatorOptions::default() };
    let run_to = |late: bool| {
        let mut c = Compensator::for_system(&unicycle, &config, NumericalPredictor::exact(), &options).unwrap();
        let mut x = unicycle.initial_state(&config, &mut stream_rng(3, 0, Stream::InitialState));
        let mut plant = Flow::new(&unicycle, config.dt);
        let mut kept = vec![];
        for k in 0..1000 {
            if k % 100 == 0 {
                c.measure(k as f64 * config.dt, &x).unwrap();
            }
            if k == 990 {
                kept = x.clone();
            }
            c.command(k as f64 * config.dt).unwrap();
            let applied = c.applied().to_vec();
            plant.rk4_step(&mut x, &applied);
        }
        if late {
            assert!(c.measure(0.990, &kept).unwrap(), "a 10 ms late measurement is used");
        } else {
            c.measure(1.0, &x).unwrap();
        }
        (c.predict(1.0).unwrap().to_vec(), c.stats().late_measurements)
    };
    let ((on_time, l0), (late, l1)) = (run_to(false), run_to(true));
    assert_eq!((l0, l1), (0, 1));
    let gap = on_time.iter().zip(&late).map(|(a, b)| (a - b).abs()).fold(0.0, f64::max);
    assert!(gap <= 1e-9, "late against on-time Ẑ: {gap:e}");
}

fn main() -> ExitCode {
    let args = Arguments::from_args();
    let available = match common::onnx_runtime_available("tests/system_predictors.rs", 1) {
        Ok(available) => available,
        Err(message) => {
            eprintln!("error: {message}");
            return ExitCode::FAILURE;
        }
    };
    let classical: Vec<(&str, fn())> = vec![
        ("classical_predictors_predict_the_unicycle", classical_predictors_predict_the_unicycle),
        ("the_guard_checks_any_predictor_of_any_system", the_guard_checks_any_predictor_of_any_system),
        ("the_system_compensator_step_by_step_is_run_system", the_system_compensator_step_by_step_is_run_system),
        (
            "picard_and_the_guard_on_the_robot_as_a_system_are_the_robot_loop",
            picard_and_the_guard_on_the_robot_as_a_system_are_the_robot_loop,
        ),
    ];
    let mut trials: Vec<Trial> = classical.into_iter().map(|(name, f)| Trial::test(name, move || common::catch(f))).collect();
    trials.push(
        Trial::test("neural_predictors_refuse_what_they_cannot_serve", || common::catch(neural_predictors_refuse_what_they_cannot_serve))
            .with_ignored_flag(!available),
    );
    libtest_mimic::run(&args, trials).exit_code()
}
