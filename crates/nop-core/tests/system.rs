//! The generic `System` path: the robot through it is the robot loop bit for
//! bit; the unicycle's exact predictor is exact (constant and varying delay)
//! and compensates the delay; its training pairs hold what they claim.

use std::sync::atomic::{AtomicBool, AtomicUsize};

use nop_core::robot::bundled;
use nop_core::rollouts::RolloutOptions;
use nop_core::sim::simulate::{run_loop, LoopSpec};
use nop_core::sim::{DelayLine, DelayVariation, NumericalPredictor, Reference, Sampling, SimConfig};
use nop_core::system::predictor::SystemUncompensated;
use nop_core::system::{run_system, Flow, RigidBody, System, SystemNumerical, SystemPredictor, SystemResult, SystemSpec, Unicycle};
use nop_core::NopError;

fn run<S: System>(
    system: &S,
    config: &SimConfig,
    sampling: &Sampling,
    predictor: &mut dyn SystemPredictor<S>,
) -> nop_core::Result<SystemResult> {
    let spec = SystemSpec { plant: system, model: system, config, sampling };
    run_system(&spec, predictor, 5, 0, true, &mut |_, _, _| Ok(()))
}

fn worst(xs: &[f64]) -> f64 {
    xs.iter().cloned().fold(0.0, f64::max)
}

#[test]
fn the_robot_as_a_system_is_the_robot_loop_bit_for_bit() {
    let model = bundled::xarm6();
    let varying = DelayVariation::Sinusoid { amplitude: 0.05, frequency: 2.0 };
    for config in [
        SimConfig { duration: 1.5, torque_noise_std: 0.1, ..SimConfig::default() },
        SimConfig { duration: 1.0, delay_variation: varying, predictor_step: 0.01, ..SimConfig::default() },
    ] {
        let sampling = Sampling::paper();
        let reference = Reference::from_config(&config, &model);
        let spec = LoopSpec {
            plant: &model,
            model: &model,
            config: &config,
            sampling: &sampling,
            reference: &reference,
            adaptation: None,
            delays: Default::default(),
        };
        let a = run_loop(&spec, &mut NumericalPredictor::from_config(&config), 5, 0, true, &mut |_, _, _| Ok(())).unwrap();
        let body = RigidBody::from_config(&model, &config);
        let b = run(&body, &config, &sampling, &mut SystemNumerical::from_config(&config)).unwrap();
        assert_eq!(a.x, b.x);
        assert_eq!(a.z, b.z);
        assert_eq!(a.x_meas, b.x_meas);
        assert_eq!(a.x_des, b.x_des);
        assert_eq!(a.u_cmd, b.u_cmd);
        assert_eq!(a.u_applied, b.u_applied);
        assert_eq!(a.state_prediction_error(), b.state_prediction_error());
        assert_eq!(a.tracking_error(), b.tracking_error());
    }
}

fn unicycle_config(variation: DelayVariation) -> SimConfig {
    SimConfig {
        duration: 20.0,
        noise_std_q: 0.0,
        noise_std_v: 0.0,
        initial_state_range: 0.1,
        delay_variation: variation,
        ..SimConfig::default()
    }
}

#[test]
fn the_unicycle_predictor_is_exact_for_exact_measurements() {
    let unicycle = Unicycle::default();
    for variation in [
        DelayVariation::Constant {},
        DelayVariation::Sinusoid { amplitude: 0.1, frequency: 1.5 },
        DelayVariation::Piecewise { times: vec![3.0, 8.0], delays: vec![0.4, 0.1] },
    ] {
        let config = unicycle_config(variation.clone());
        let r = run(&unicycle, &config, &Sampling::paper(), &mut SystemNumerical::with_steps(1)).unwrap();
        let err = r.state_prediction_error();
        assert!(err.len() > 15_000);
        assert!(worst(&err) <= 1e-9, "{variation:?}: max |Ẑ − X(σ_k)| = {:e}", worst(&err));
        let moved = r.x.chunks(3).map(|s| s[0].abs()).fold(0.0, f64::max);
        assert!(moved > 0.9, "the unicycle drove the eight ({moved} m)");
    }
}

#[test]
fn the_unicycle_tracks_with_compensation_and_worse_without() {
    let unicycle = Unicycle::default();
    let config = SimConfig { delay: 0.5, ..unicycle_config(DelayVariation::Constant {}) };
    let config = SimConfig { noise_std_q: 0.005, ..config };
    let with = run(&unicycle, &config, &Sampling::paper(), &mut SystemNumerical::with_steps(1)).unwrap();
    let without = run(&unicycle, &config, &Sampling::paper(), &mut SystemUncompensated).unwrap();
    let (a, b) = (with.rms_tracking_error(5.0), without.rms_tracking_error(5.0));
    assert!(a < 0.05, "compensated RMS tracking error {a}");
    assert!(b > 2.0 * a, "uncompensated {b} against compensated {a}");
}

#[test]
fn unicycle_pairs_hold_their_labels() {
    let unicycle = Unicycle::default();
    let config = SimConfig { duration: 4.0, noise_std_q: 0.01, initial_state_range: 0.2, ..SimConfig::default() };
    let options = RolloutOptions { n_pairs: 50, stride: 100, horizon: 0.01, ..RolloutOptions::default() };
    let (cancel, done) = (AtomicBool::new(false), AtomicUsize::new(0));
    let data = nop_core::system::rollouts::generate::<_, f64>(&unicycle, &config, &options, 1, &cancel, &done).unwrap();
    let (n, m, delay, points) = (3, 2, config.delay_steps(), 11);
    assert_eq!((data.measurement.len(), data.input_history.len(), data.horizon.len()), (50 * n, 50 * delay * m, 50 * points * n));
    assert_eq!(data.rollout.iter().max(), Some(&1), "two rollouts of 40 pairs");
    let mut flow = Flow::new(&unicycle, config.dt);
    for j in [0, 17, 49] {
        let mut line = DelayLine::new(delay, &[0.0, 0.0]);
        let mut sink = [0.0; 2];
        for i in 0..delay {
            line.push(&data.input_history[(j * delay + i) * m..(j * delay + i + 1) * m], &mut sink);
        }
        let mut p0 = [0.0; 3];
        SystemNumerical::with_steps(1).predict(&mut flow, &data.measurement[j * n..(j + 1) * n], &line, 0.0, &mut p0).unwrap();
        assert_eq!(&p0[..], &data.prediction[j * n..(j + 1) * n]);
        assert_eq!(&data.horizon[j * points * n..j * points * n + n], &p0[..], "the horizon starts at P(0)");
        let mut des = [0.0; 3];
        unicycle.desired(&mut (), data.time[j] + config.delay, &mut des);
        assert_eq!(&data.reference[j * points * n..j * points * n + n], &des[..]);
    }
    assert!(data.input_history.iter().any(|u| *u != 0.0));
    let robot_only = RolloutOptions { random_phases: true, ..options };
    let e = nop_core::system::rollouts::generate::<_, f64>(&unicycle, &config, &robot_only, 1, &cancel, &done);
    assert!(matches!(e, Err(NopError::Config { .. })));
}

#[test]
fn bad_unicycle_parameters_name_the_field() {
    let bad = Unicycle::new(nop_core::system::UnicycleParams { max_speed: -1.0, ..Default::default() });
    match bad.validate(&SimConfig::default()) {
        Err(NopError::Config { field, .. }) => assert_eq!(field, "unicycle.max_speed"),
        other => panic!("{other:?}"),
    }
    let e = Unicycle::default().validate(&SimConfig { delay: 0.0105, ..SimConfig::default() }).unwrap_err();
    assert!(e.to_string().contains("delay"), "{e}");
}
