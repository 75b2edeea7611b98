//! The delay the compensator is not told: estimated online within a range
//! (one for all inputs, per input, between ticks), the plant given its own
//! delay, and the estimation's typed errors.

use nop_core::sim::simulate::{run_loop, LoopDelays, LoopSpec};
use nop_core::sim::{
    Compensator, CompensatorOptions, DelayEstimateOptions, NumericalPredictor, PlantDelay, Reference, Sampling, SimConfig, SimResult,
};
use nop_core::{Model, NopError};

/// The paper's loop (its noise and random sampling), told 0.2 s, on a plant of `plant` delay.
fn run(plant: &PlantDelay, told: f64, estimate: Option<&DelayEstimateOptions>, duration: f64, seed: u64) -> nop_core::Result<SimResult> {
    let model = nop_core::robot::bundled::xarm6();
    let config = SimConfig { duration, delay: told, ..SimConfig::default() };
    let reference = Reference::from_config(&config, &model);
    let sampling = Sampling::paper();
    let spec = LoopSpec {
        plant: &model,
        model: &model,
        config: &config,
        sampling: &sampling,
        reference: &reference,
        adaptation: None,
        delays: LoopDelays { plant: Some(plant), estimate },
    };
    run_loop(&spec, &mut NumericalPredictor::with_steps(20), seed, 0, true, &mut |_, _, _| Ok(()))
}

fn range() -> DelayEstimateOptions {
    DelayEstimateOptions { min_delay: 0.05, max_delay: 0.5, ..DelayEstimateOptions::default() }
}

/// The last estimate of group g, s.
fn last_estimate(r: &SimResult, g: usize) -> f64 {
    let trace = r.delay_estimate.as_ref().expect("an estimating loop records its trace");
    trace.estimates[(trace.t.len() - 1) * trace.groups + g]
}

#[test]
fn an_unknown_delay_is_found_and_the_loop_tracks_as_if_told() {
    let truth = 0.26;
    let plant = PlantDelay::constant(truth);
    // Told 0.2 s and not estimating: the paper's gains do not survive a 30 % error.
    let wrong = run(&plant, 0.2, None, 6.0, 0);
    assert!(
        matches!(wrong, Err(NopError::Divergence { .. })),
        "told 0.2 s of a 0.26 s delay: {:?}",
        wrong.as_ref().map(|r| r.rms_tracking_error(1.0))
    );
    let known = run(&plant, truth, None, 6.0, 0).unwrap();
    let estimated = run(&plant, 0.2, Some(&range()), 6.0, 0).unwrap();
    let e = last_estimate(&estimated, 0);
    assert!((e - truth).abs() < 0.002, "estimate {e} s of {truth} s");
    let (k, s) = (known.rms_tracking_error(3.0), estimated.rms_tracking_error(3.0));
    assert!(s < 1.05 * k, "tracking over 3–6 s: estimated {s}, known {k}");
    let trace = estimated.delay_estimate.as_ref().unwrap();
    assert!(trace.stats.updates > 50 && trace.truth.iter().all(|&d| d == truth), "{:?}", trace.stats);
    // The standard error shrinks as the measurements come in.
    let se_end = trace.standard_errors[trace.t.len() - 1];
    assert!(se_end < 0.002 && se_end < trace.standard_errors[0], "standard error at the end {se_end}");
}

#[test]
fn a_delay_between_ticks_is_followed() {
    let truth = 0.2305;
    let estimated = run(&PlantDelay::constant(truth), 0.2, Some(&range()), 6.0, 1).unwrap();
    let e = last_estimate(&estimated, 0);
    assert!((e - truth).abs() < 0.0015, "estimate {e} s of {truth} s");
}

#[test]
fn per_input_delays_are_found_each_on_its_own() {
    let truths = [0.15, 0.17, 0.19, 0.21, 0.23, 0.25];
    let plant = PlantDelay::Constant { delays: truths.to_vec() };
    let options = DelayEstimateOptions { per_input: true, ..range() };
    let estimated = run(&plant, 0.2, Some(&options), 8.0, 0).unwrap();
    for (g, truth) in truths.iter().enumerate() {
        let e = last_estimate(&estimated, g);
        assert!((e - truth).abs() < 0.006, "input {g}: estimate {e} s of {truth} s");
    }
    // The loop that is told the six delays (compensated the same way, not estimated).
    let told = DelayEstimateOptions { per_input: true, estimate: false, first_guess: truths.to_vec(), ..range() };
    let known = run(&plant, 0.2, Some(&told), 8.0, 0).unwrap();
    let (k, s) = (known.rms_tracking_error(5.0), estimated.rms_tracking_error(5.0));
    assert!(s < 1.1 * k, "tracking over 5–8 s: estimated {s}, told {k}");
    // One delay for all of them, told 0.2 s, diverges.
    assert!(matches!(run(&plant, 0.2, None, 8.0, 0), Err(NopError::Divergence { .. })));
}

#[test]
fn without_excitation_the_estimate_holds_its_prior_and_says_so() {
    // A robot held still at its gravity torque: every candidate delay explains the measurements alike.
    let model = nop_core::robot::bundled::xarm6();
    let config = SimConfig::default();
    let mut c = Compensator::new(&model, &config, None, NumericalPredictor::with_steps(20), &CompensatorOptions::default()).unwrap();
    c.estimate_delay(&range()).unwrap();
    let x = vec![0.0; 12];
    let desired = vec![0.0; 18];
    for k in 0..3000usize {
        let t = k as f64 * config.dt;
        if k % 50 == 0 {
            c.measure(t, &x).unwrap();
        }
        c.command_to(t, &desired).unwrap();
    }
    let e = c.delay_estimator().unwrap();
    let estimate: Vec<f64> = e.estimate_seconds().collect();
    assert!((estimate[0] - 0.2).abs() < 1e-9, "{estimate:?}");
    assert_eq!(e.determined().collect::<Vec<_>>(), vec![false]);
    assert!(e.stats().updates > 50);
}

#[test]
fn bad_ranges_are_typed_errors_that_change_nothing() {
    let model = nop_core::robot::bundled::xarm6();
    let config = SimConfig::default();
    let reference = Reference::from_config(&config, &model);
    let mut c = Compensator::new(&model, &config, Some(reference), NumericalPredictor::exact(), &CompensatorOptions::default()).unwrap();
    let field_of = |r: nop_core::Result<()>| match r {
        Err(NopError::Config { field, .. }) => field,
        other => panic!("expected a config error, got {other:?}"),
    };
    let cases = [
        (DelayEstimateOptions { min_delay: 0.3, max_delay: 0.1, ..range() }, "delay_range"),
        (DelayEstimateOptions { min_delay: -0.1, ..range() }, "delay_range"),
        (DelayEstimateOptions { max_delay: f64::NAN, ..range() }, "delay_range"),
        (DelayEstimateOptions { max_delay: 2000.0, ..range() }, "delay_range"),
        (DelayEstimateOptions { min_delay: 0.3, max_delay: 0.4, ..range() }, "delay"),
        (DelayEstimateOptions { memory: 0.0, ..range() }, "memory"),
        (DelayEstimateOptions { restart_memory: f64::NAN, ..range() }, "restart_memory"),
        (DelayEstimateOptions { step: 0.0105, ..range() }, "step"),
        (DelayEstimateOptions { per_input: true, first_guess: vec![0.2; 2], ..range() }, "first_guess"),
    ];
    for (options, field) in cases {
        assert_eq!(field_of(c.estimate_delay(&options)), field, "{options:?}");
    }
    assert!(c.delay_estimator().is_none(), "a refused range installs nothing");
    // One input: nothing to estimate per input.
    let pendulum = Model::from_urdf_str(
        r#"<robot name="p"><link name="base"/><link name="arm"><inertial><mass value="1"/><origin xyz="0 0 -0.5"/>
        <inertia ixx="0.01" iyy="0.01" izz="0.01" ixy="0" ixz="0" iyz="0"/></inertial></link>
        <joint name="j" type="revolute"><parent link="base"/><child link="arm"/><axis xyz="0 1 0"/>
        <limit effort="50" velocity="5" lower="-3" upper="3"/></joint></robot>"#,
    )
    .unwrap();
    let reference = Reference::from_config(&config, &pendulum);
    let mut one =
        Compensator::new(&pendulum, &config, Some(reference), NumericalPredictor::exact(), &CompensatorOptions::default()).unwrap();
    assert_eq!(field_of(one.estimate_delay(&DelayEstimateOptions { per_input: true, ..range() })), "per_input");
    // After the first call it is too late.
    c.measure(0.0, &[0.0; 12]).unwrap();
    assert!(matches!(c.estimate_delay(&range()), Err(NopError::Input { .. })));
}

#[test]
fn a_delay_that_jumps_is_followed_within_a_second() {
    // 0.2 s, then 0.24 s from t = 4 s (a network's route change).
    let plant = PlantDelay::Trace { times: vec![0.0, 3.999, 4.0], delays: vec![0.2, 0.2, 0.24] };
    let r = run(&plant, 0.2, Some(&range()), 7.0, 0).unwrap();
    let trace = r.delay_estimate.as_ref().unwrap();
    let at = |t: f64| trace.estimates[trace.t.iter().position(|&s| s >= t).unwrap()];
    assert!((at(3.9) - 0.2).abs() < 0.002, "before the jump {}", at(3.9));
    assert!((at(5.0) - 0.24).abs() < 0.003, "a second after the jump {}", at(5.0));
    assert!(trace.stats.restarts >= 1, "{:?}", trace.stats);
    // Without the jump detectors (the fast bank's lead, the CUSUM), the fading memory alone is
    // still far off a second later.
    let slow = DelayEstimateOptions { change_threshold: 0.0, cusum_threshold: 0.0, ..range() };
    let fast_error = (at(5.0) - 0.24).abs();
    if let Ok(r) = run(&plant, 0.2, Some(&slow), 5.0, 0) {
        let trace = r.delay_estimate.as_ref().unwrap();
        let slow_error = (trace.estimates[trace.t.len() - 1] - 0.24).abs();
        assert!(trace.stats.restarts == 0 && slow_error > fast_error, "slow {slow_error}, fast {fast_error}");
    }
}

#[test]
fn the_prediction_error_is_taken_at_the_estimated_horizon() {
    let truth = 0.24;
    let r = run(&PlantDelay::constant(truth), 0.2, Some(&range()), 4.0, 0).unwrap();
    assert_eq!(r.horizon_steps.len(), r.t.len());
    assert_eq!(r.horizon_steps[0], 200, "the first guess");
    let late = &r.horizon_steps[3000..];
    assert!(late.iter().all(|&h| (h as f64 - 240.0).abs() <= 2.0), "{:?}", &late[..5]);
    // Against the state at the estimated horizon, Ẑ's error after the first second is the known loop's size.
    let known = run(&PlantDelay::constant(truth), truth, None, 4.0, 0).unwrap();
    let rms = |e: Vec<f64>| (e[1000..].iter().map(|x| x * x).sum::<f64>() / (e.len() - 1000) as f64).sqrt();
    let (est, k) = (rms(r.position_prediction_error()), rms(known.position_prediction_error()));
    assert!(est < 1.5 * k, "prediction error {est} against the known loop's {k}");
}
