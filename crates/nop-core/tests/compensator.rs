//! The compensator from the outside: driven step by step by nop's plant it
//! is `simulate`, bit for bit; late, stale, expired and lost measurements;
//! missed ticks; `reset`; predict-only mode; bad input changes nothing.

use nop_core::robot::bundled;
use nop_core::sim::predictor::registry::with_guard_default;
use nop_core::sim::rng::{normal, stream_rng, Stream};
use nop_core::sim::simulate::initial_state;
use nop_core::sim::{
    simulate, Compensator, CompensatorOptions, DelayEstimateOptions, DelayVariation, Dynamics, NoPrediction, NumericalPredictor,
    PicardPredictor, Predictor, Reference, Sampling, SimConfig,
};
use nop_core::{Model, NopError};

fn classical(name: &str, config: &SimConfig) -> Box<dyn Predictor + Send> {
    match name {
        "none" => Box::new(NoPrediction),
        "numerical" => Box::new(NumericalPredictor::from_config(config)),
        "picard" => Box::new(PicardPredictor::from_config(config)),
        other => panic!("{other}"),
    }
}

/// What a user's loop records: the plant's state, the compensator's Ẑ and command, per tick.
struct Trace {
    x: Vec<f64>,
    z: Vec<f64>,
    u: Vec<f64>,
}

/// nop's plant (RK4 at dt, measurement and torque noise from the run's
/// streams) driving a compensator through its public calls, with times in
/// seconds as a user's loop would pass them.
fn drive(
    model: &Model,
    config: &SimConfig,
    sampling: &Sampling,
    predictor: Box<dyn Predictor + Send>,
    seed: u64,
) -> Result<Trace, NopError> {
    let (n, dt, steps) = (model.nv(), config.dt, config.steps());
    let reference = Reference::from_config(config, model);
    let options = CompensatorOptions { time_calls: false, ..CompensatorOptions::default() };
    let mut c = Compensator::new(model, config, Some(reference), predictor, &options)?;
    let schedule = sampling.draw(dt, steps, &mut stream_rng(seed, 0, Stream::Sampling))?;
    let mut x = initial_state(config, model, seed, 0);
    let hold = c.holding_input(&x[..n])?;
    c.set_initial_input(&hold)?;
    let (mut noise, mut torque_noise) = (stream_rng(seed, 0, Stream::MeasurementNoise), stream_rng(seed, 0, Stream::TorqueNoise));
    let sigma: Vec<f64> = (0..2 * n).map(|i| if i < n { config.noise_std_q } else { config.noise_std_v }).collect();
    let mut plant = Dynamics::new(model, dt);
    let mut trace = Trace { x: vec![], z: vec![], u: vec![] };
    let mut samples = schedule.sample_steps.iter().peekable();
    let mut applied = vec![0.0; n];
    for k in 0..steps {
        let t = k as f64 * dt;
        trace.x.extend_from_slice(&x);
        if samples.peek() == Some(&&k) {
            samples.next();
            let meas: Vec<f64> = (0..2 * n).map(|i| x[i] + sigma[i] * normal(&mut noise)).collect();
            assert!(c.measure(t, &meas)?);
        }
        let u = c.command(t)?.to_vec();
        trace.z.extend_from_slice(c.predicted_state().unwrap());
        trace.u.extend_from_slice(&u);
        applied.copy_from_slice(c.applied());
        if config.torque_noise_std > 0.0 {
            for a in applied.iter_mut() {
                *a += config.torque_noise_std * normal(&mut torque_noise);
            }
        }
        plant.rk4_step(&mut x, &applied);
    }
    Ok(trace)
}

fn bits(v: &[f64]) -> Vec<u64> {
    v.iter().map(|x| x.to_bits()).collect()
}

#[test]
fn driven_by_nops_plant_it_is_simulate_bit_for_bit() {
    let model = bundled::xarm6();
    let base = SimConfig { duration: 1.0, torque_noise_std: 0.01, ..SimConfig::default() };
    let schedules = [
        Sampling::paper(),
        Sampling::Uniform { h: 0.05 },
        Sampling::Dropout { base: Box::new(Sampling::paper()), p: 0.3 },
        Sampling::At { times: vec![0.2, 0.21, 0.9] },
    ];
    let configs = [
        base.clone(),
        SimConfig { predictor_step: 0.02, ..base.clone() },
        SimConfig { delay_variation: DelayVariation::Sinusoid { amplitude: 0.05, frequency: 3.0 }, ..base.clone() },
        SimConfig { delay_variation: DelayVariation::Piecewise { times: vec![0.4, 1.0], delays: vec![0.25, 0.1] }, ..base.clone() },
    ];
    let mut runs = 0;
    for (ci, config) in configs.iter().enumerate() {
        for sampling in &schedules {
            for name in ["none", "numerical", "picard"] {
                if name == "picard" && !config.delay_variation.is_constant() {
                    continue; // Picard follows a constant delay only (refused either way)
                }
                let reference = Reference::from_config(config, &model);
                let expected = simulate(&model, config, sampling, &reference, classical(name, config).as_mut(), 11, 0);
                let got = drive(&model, config, sampling, classical(name, config), 11);
                match (expected, got) {
                    (Ok(r), Ok(trace)) => {
                        assert_eq!(bits(&trace.x), bits(&r.x), "{name}, config {ci}, {sampling:?}: plant");
                        assert_eq!(bits(&trace.z), bits(&r.z), "{name}, config {ci}, {sampling:?}: Ẑ");
                        assert_eq!(bits(&trace.u), bits(&r.u_cmd), "{name}, config {ci}, {sampling:?}: commands");
                        runs += 1;
                    }
                    (Err(a), Err(b)) => assert_eq!(a.to_string(), b.to_string()),
                    (a, b) => panic!("{name}, config {ci}: simulate {:?}, compensator {:?}", a.err(), b.err()),
                }
            }
        }
    }
    assert!(runs >= 30, "{runs} runs compared");
}

/// The plant (the model itself, no noise) under a compensator that gets each
/// measurement `late` ticks after it was taken; returns the worst |Ẑ(t_k) −
/// X(t_k + D)| after the first measurement has arrived, and the stats.
fn late_run(late: usize, every: usize, max_age: f64) -> (f64, nop_core::sim::CompensatorStats) {
    let model = bundled::xarm6();
    let config = SimConfig { duration: 1.0, noise_std_q: 0.0, noise_std_v: 0.0, ..SimConfig::default() };
    let (n, dt, steps, d) = (model.nv(), config.dt, config.steps(), config.delay_steps());
    let options = CompensatorOptions { max_measurement_age: max_age, time_calls: true };
    let reference = Reference::from_config(&config, &model);
    let mut c = Compensator::new(&model, &config, Some(reference), NumericalPredictor::exact(), &options).unwrap();
    let mut x = initial_state(&config, &model, 3, 0);
    let hold = c.holding_input(&x[..n]).unwrap();
    c.set_initial_input(&hold).unwrap();
    let mut plant = Dynamics::new(&model, dt);
    let (mut xs, mut zs) = (vec![], vec![]);
    let mut pending: Vec<(usize, Vec<f64>)> = vec![];
    for k in 0..steps {
        xs.push(x.clone());
        if k % every == 0 {
            pending.push((k, x.clone()));
        }
        // Deliver what was taken `late` ticks ago (the first one on time, so that Ẑ exists).
        while let Some((taken, meas)) = pending.first().cloned() {
            if taken + late > k && taken != 0 {
                break;
            }
            pending.remove(0);
            c.measure(taken as f64 * dt, &meas).unwrap();
        }
        c.command(k as f64 * dt).unwrap();
        zs.push(c.predicted_state().unwrap().to_vec());
        plant.rk4_step(&mut x, c.applied());
    }
    let worst = (0..steps - d).map(|k| zs[k].iter().zip(&xs[k + d]).map(|(a, b)| (a - b).abs()).fold(0.0, f64::max)).fold(0.0, f64::max);
    (worst, *c.stats())
}

#[test]
fn a_late_measurement_is_replayed_and_the_prediction_stays_exact() {
    // Exact measurements, exact model: the numerical predictor is exact, and
    // a measurement 30 ticks late, replayed, keeps it exact.
    let (on_time, s0) = late_run(0, 50, 0.25);
    let (late, s1) = late_run(30, 50, 0.25);
    assert!(on_time < 1e-9, "on time: {on_time}");
    assert!(late < 1e-9, "30 ms late: {late}");
    assert_eq!((s0.measurements, s0.late_measurements), (20, 0));
    assert_eq!((s1.measurements, s1.late_measurements, s1.expired_measurements), (20, 19, 0));
    assert_eq!(s1.measure_time.calls, 20);
    assert_eq!(s1.command_time.calls, 1000);
    // Beyond max_measurement_age a late measurement is ignored and counted:
    // Ẑ then flows from the first one only, and drifts (still the model, so little).
    let (_, s2) = late_run(30, 50, 0.02);
    assert_eq!((s2.measurements, s2.expired_measurements), (1, 19));
}

#[test]
fn stale_lost_and_missed() {
    let model = bundled::xarm6();
    let config = SimConfig { duration: 1.0, ..SimConfig::default() };
    let reference = Reference::from_config(&config, &model);
    let options = CompensatorOptions::default();
    let mut c = Compensator::new(&model, &config, Some(reference), NumericalPredictor::exact(), &options).unwrap();
    let x = initial_state(&config, &model, 0, 0);
    assert!(c.measure(0.0, &x).unwrap());
    for k in 0..10 {
        c.command(k as f64 * 0.001).unwrap();
    }
    assert!(c.measure(0.005, &x).unwrap(), "late, within max_measurement_age");
    assert!(!c.measure(0.004, &x).unwrap(), "older than the newest used: stale");
    assert!(!c.measure(0.005, &x).unwrap(), "the same one twice: stale");
    // Missed ticks: the tick after 9 is 10; a command at 13 holds the input of tick 9 over 10, 11, 12.
    let before = c.last_command().to_vec();
    c.command(0.013).unwrap();
    let line = c.delay_line();
    let n = line.len();
    for back in 2..=4 {
        assert_eq!(line.get(n - back), &before[..], "held input {back} from the end");
    }
    let s = *c.stats();
    assert_eq!((s.measurements, s.late_measurements, s.stale_measurements, s.held_ticks, s.commands), (2, 1, 2, 3, 11));
    assert_eq!(c.next_step(), 14);
    // Times go on the nearest tick: 13.6 ms is tick 14.
    c.command(0.0136).unwrap();
    assert_eq!(c.next_step(), 15);
}

/// Outputs of a fixed sequence of calls, for comparing two compensators.
fn script(c: &mut Compensator<'_, NumericalPredictor>, x: &[f64]) -> Vec<u64> {
    let mut out = vec![];
    c.measure(0.0, x).unwrap();
    for k in 0..120 {
        if k == 60 {
            c.measure(0.055, x).unwrap();
        }
        out.extend(bits(c.command(k as f64 * 0.001).unwrap()));
    }
    out.extend(bits(c.predicted_state().unwrap()));
    out
}

#[test]
fn reset_and_bad_input_leave_a_clean_state() {
    let model = bundled::xarm6();
    let config = SimConfig { duration: 1.0, ..SimConfig::default() };
    let reference = Reference::from_config(&config, &model);
    let options = CompensatorOptions::default();
    let new = || Compensator::new(&model, &config, Some(reference.clone()), NumericalPredictor::with_steps(20), &options).unwrap();
    let x = initial_state(&config, &model, 1, 0);
    let fresh = script(&mut new(), &x);

    // reset() after a run: the same outputs as a fresh compensator.
    let mut c = new();
    script(&mut c, &x);
    c.reset().unwrap();
    assert_eq!(c.stats().commands, 0);
    assert!(c.predicted_state().is_none());
    assert_eq!(script(&mut c, &x), fresh);

    // Errors before and between the calls change nothing.
    let mut c = new();
    let err = c.command(0.0).unwrap_err();
    assert!(matches!(err, NopError::Input { ref what, .. } if what == "predict"), "{err}");
    assert!(matches!(c.measure(0.0, &x[..5]), Err(NopError::Shape { ref what, expected: 12, got: 5 }) if what == "measurement"));
    let mut nan = x.clone();
    nan[3] = f64::NAN;
    assert!(
        matches!(c.measure(0.0, &nan), Err(NopError::Input { ref what, ref message }) if what == "measurement" && message.contains("index 3"))
    );
    assert!(matches!(c.measure(-1.0, &x), Err(NopError::Input { ref what, .. }) if what == "t"));
    assert!(matches!(c.measure(f64::NAN, &x), Err(NopError::Input { ref what, .. }) if what == "t"));
    c.measure(0.0, &x).unwrap();
    c.command(0.0).unwrap();
    let two = c.command(0.0).unwrap_err();
    assert!(two.to_string().contains("two commands in one tick"), "{two}");
    c.command(0.001).unwrap();
    let back = c.command(0.0).unwrap_err();
    assert!(back.to_string().contains("time going backwards"), "{back}");
    assert!(matches!(c.record(0.002, &[1.0; 5]), Err(NopError::Shape { .. })));
    assert!(matches!(c.record(0.002, &[f64::INFINITY; 6]), Err(NopError::Input { .. })));
    assert!(matches!(c.command_to(0.002, &[0.0; 6]), Err(NopError::Shape { ref what, .. }) if what == "desired"));
    // The errors left it where it was: tick 2 is next, and the rest of the script matches.
    c.reset().unwrap();
    assert_eq!(script(&mut c, &x), fresh);
}

#[test]
fn predict_only_mode_with_your_own_controller() {
    let model = bundled::xarm6();
    let config = SimConfig { duration: 1.0, ..SimConfig::default() };
    let reference = Reference::from_config(&config, &model);
    let options = CompensatorOptions::default();
    let x = initial_state(&config, &model, 2, 0);
    let mut a = Compensator::new(&model, &config, Some(reference.clone()), NumericalPredictor::exact(), &options).unwrap();
    // Predict-only: no reference at all.
    let mut b = Compensator::new(&model, &config, None, NumericalPredictor::exact(), &options).unwrap();
    let (mut qd, mut vd, mut ad) = (vec![0.0; 6], vec![0.0; 6], vec![0.0; 6]);
    a.measure(0.0, &x).unwrap();
    b.measure(0.0, &x).unwrap();
    let mut c = Compensator::new(&model, &config, None, NumericalPredictor::exact(), &options).unwrap();
    c.measure(0.0, &x).unwrap();
    assert!(matches!(c.command(0.0), Err(NopError::Config { ref field, .. }) if field == "reference"));
    for k in 0..100 {
        let t = k as f64 * 0.001;
        let u = a.command(t).unwrap().to_vec();
        // The user's loop: its own controller (here the same law, from setpoints) on Ẑ.
        let z = b.predict(t).unwrap().to_vec();
        assert_eq!(bits(&z), bits(a.predicted_state().unwrap()));
        reference.eval(t + config.delay, &mut qd, &mut vd, &mut ad);
        let desired = [qd.clone(), vd.clone(), ad.clone()].concat();
        let own = c.command_to(t, &desired).unwrap().to_vec();
        b.record(t, &own).unwrap();
        assert_eq!(bits(&own), bits(&u), "command_to against the reference's row is command()");
    }
}

#[test]
fn the_guard_is_the_default_for_neural_predictors() {
    assert_eq!(with_guard_default("case2", None).unwrap(), "case2+guard");
    assert_eq!(with_guard_default("case1", Some(true)).unwrap(), "case1+guard");
    assert_eq!(with_guard_default("case2", Some(false)).unwrap(), "case2");
    assert_eq!(with_guard_default("case2+guard", None).unwrap(), "case2+guard");
    assert_eq!(with_guard_default("numerical", None).unwrap(), "numerical");
    assert!(matches!(with_guard_default("numerical", Some(true)), Err(NopError::Config { ref field, .. }) if field == "guard"));
    assert!(matches!(with_guard_default("case2+guard", Some(false)), Err(NopError::Config { ref field, .. }) if field == "guard"));
}

#[test]
fn refused_at_construction() {
    let model = bundled::xarm6();
    let options = CompensatorOptions::default();
    let varying = SimConfig { delay_variation: DelayVariation::Sinusoid { amplitude: 0.05, frequency: 1.0 }, ..SimConfig::default() };
    let e = Compensator::new(&model, &varying, None, PicardPredictor::from_config(&varying), &options).unwrap_err();
    assert!(matches!(e, NopError::Config { ref field, .. } if field == "delay_variation"), "{e}");
    let five = Reference::Sinusoid { offset: vec![0.0; 5], amplitude: 0.2, frequency: 0.6, phases: vec![0.0; 5] };
    let e = Compensator::new(&model, &SimConfig::default(), Some(five), NoPrediction, &options).unwrap_err();
    assert!(matches!(e, NopError::Shape { ref what, expected: 6, got: 5 } if what == "reference joints"), "{e}");
    let bad = CompensatorOptions { max_measurement_age: -1.0, ..options.clone() };
    let e = Compensator::new(&model, &SimConfig::default(), None, NoPrediction, &bad).unwrap_err();
    assert!(matches!(e, NopError::Config { ref field, .. } if field == "max_measurement_age"), "{e}");
    // A varying delay's schedule covers config.duration.
    let short = SimConfig { duration: 0.5, ..varying };
    let mut c = Compensator::new(&model, &short, None, NumericalPredictor::exact(), &options).unwrap();
    let x = initial_state(&short, &model, 0, 0);
    c.measure(0.0, &x).unwrap();
    let e = c.predict(0.6).unwrap_err();
    assert!(matches!(e, NopError::Config { ref field, .. } if field == "duration"), "{e}");
}

#[test]
fn it_can_live_in_another_thread() {
    fn send<T: Send>(_: &T) {}
    let model = std::sync::Arc::new(bundled::xarm6());
    let config = SimConfig::default();
    let p: Box<dyn Predictor + Send> = Box::new(NumericalPredictor::exact());
    let c = Compensator::shared(model, &config, None, p, &CompensatorOptions::default()).unwrap();
    send(&c);
    let x = initial_state(&config, &bundled::xarm6(), 0, 0);
    let z = std::thread::spawn(move || {
        let mut c = c;
        c.measure(0.0, &x).unwrap();
        c.predict(0.0).unwrap().to_vec()
    })
    .join()
    .unwrap();
    assert_eq!(z.len(), 12);
}

#[test]
fn a_model_with_stiff_joint_friction_is_predicted_as_stably_as_the_plant() {
    // The plant and the model both apply 0.5 N·m·s/rad of damping: at dt the
    // RK4 of the model went non-finite in the first prediction (issue 26); the
    // compensator sub-steps its model as the plant is sub-stepped.
    // (with the URDF's Coulomb friction, smoothed over 0.1 rad/s, as Robot.with_joint_friction(damping=0.5) does).
    let nominal = bundled::xarm6();
    let model = nominal.with_joint_friction(&[0.5; 6], &nominal.friction.clone(), 0.1).unwrap();
    let substeps = model.stable_substeps(0.001).unwrap();
    for bad in [0.0, -0.001, f64::NAN, f64::INFINITY, 10.0] {
        assert!(matches!(model.stable_substeps(bad), Err(NopError::Config { ref field, .. }) if field == "dt"), "{bad}");
    }
    assert!(substeps > 10, "{substeps}");
    let config = SimConfig { duration: 0.6, plant_substeps: substeps, ..SimConfig::default() };
    let reference = Reference::from_config(&config, &model);
    let known = simulate(&model, &config, &Sampling::paper(), &reference, &mut NumericalPredictor::exact(), 0, 0).unwrap();
    let e = known.tracking_error();
    assert!(e.iter().all(|x| x.is_finite()));
    // Exact model, exact measurements but for noise: the prediction error stays at the noise's level.
    let pred = known.position_prediction_error();
    assert!(pred.iter().copied().fold(0.0, f64::max) < 0.1, "{}", pred.iter().copied().fold(0.0, f64::max));
}

/// A compensator of the xArm6 with the exact numerical predictor and the paper's reference.
fn xarm6_compensator(model: &Model, config: &SimConfig) -> Compensator<'static, NumericalPredictor> {
    let reference = Reference::from_config(config, model);
    let model: &'static Model = Box::leak(Box::new(model.clone()));
    Compensator::new(model, config, Some(reference), NumericalPredictor::exact(), &CompensatorOptions::default()).unwrap()
}

#[test]
fn a_measurement_from_the_future_does_not_wedge_the_loop() {
    let model = bundled::xarm6();
    let config = SimConfig { duration: 1.0, ..SimConfig::default() };
    let x = initial_state(&config, &model, 0, 0);
    let mut c = xarm6_compensator(&model, &config);
    assert!(c.measure(0.0, &x).unwrap());
    c.command(0.0).unwrap();
    // 5 s ahead of the loop (a clock skew): refused by name, nothing changes.
    let counts = |c: &Compensator<'_, NumericalPredictor>| {
        let s = c.stats();
        (s.measurements, s.stale_measurements, s.early_measurements, s.commands, s.held_ticks, c.next_step())
    };
    let before = counts(&c);
    let err = c.measure(5.0, &x).unwrap_err();
    let text = err.to_string();
    assert!(matches!(err, NopError::Input { .. }), "{text}");
    assert!(text.contains("t = 5 s") && text.contains("current tick 1"), "{text}");
    assert_eq!(counts(&c), before);
    assert_eq!(c.next_step(), 1);
    c.command(0.001).unwrap(); // the loop goes on
                               // Early by 3 ticks (within max_measurement_age): kept for its tick, the clock does not move.
    assert!(c.measure(0.005, &x).unwrap());
    assert_eq!((c.next_step(), c.stats().early_measurements, c.stats().measurements), (2, 1, 1));
    c.command(0.002).unwrap();
    // Used when the loop reaches its tick: exactly as holding the missed ticks, then measuring on time.
    let mut d = xarm6_compensator(&model, &config);
    d.measure(0.0, &x).unwrap();
    for k in 0..3 {
        d.command(k as f64 * 0.001).unwrap();
    }
    d.predict(0.005).unwrap();
    assert!(d.measure(0.005, &x).unwrap());
    let (u, v) = (c.command(0.005).unwrap().to_vec(), d.command(0.005).unwrap().to_vec());
    assert_eq!(bits(&u), bits(&v));
    assert_eq!((c.stats().measurements, c.stats().held_ticks), (2, 2));
    assert_eq!(bits(c.predicted_state().unwrap()), bits(d.predicted_state().unwrap()));
    // A newer early one replaces an older one (counted stale); an older one is stale.
    assert!(c.measure(0.008, &x).unwrap());
    assert!(c.measure(0.009, &x).unwrap());
    assert!(!c.measure(0.007, &x).unwrap());
    assert_eq!(c.stats().stale_measurements, 2);
    c.reset().unwrap();
    assert_eq!(c.stats().early_measurements, 0);
}

#[test]
fn the_work_does_not_grow_with_t() {
    let model = bundled::xarm6();
    let config = SimConfig { duration: 1.0, ..SimConfig::default() };
    let x = initial_state(&config, &model, 0, 0);
    let start = std::time::Instant::now();
    // A loop that starts at a large t: no phantom held ticks.
    let mut c = xarm6_compensator(&model, &config);
    assert!(c.measure(1e5, &x).unwrap());
    assert_eq!((c.next_step(), c.stats().held_ticks), (100_000_000, 0));
    let u = c.command(1e5).unwrap().to_vec();
    assert!(u.iter().all(|v| v.is_finite()));
    // A gap of 4·10⁹ ticks after a command: the held input fills the line once, Ẑ is dropped.
    let mut c = xarm6_compensator(&model, &config);
    c.measure(0.0, &x).unwrap();
    let held = c.command(0.0).unwrap().to_vec();
    let err = c.command(4e6).unwrap_err().to_string();
    assert!(err.contains("a measurement at t = 4000000 s first"), "{err}");
    assert_eq!(c.stats().held_ticks, 4_000_000_000 - 1);
    let line = c.delay_line();
    assert!((0..line.len()).all(|i| line.get(i) == &held[..]));
    assert!(c.measure(4e6, &x).unwrap());
    assert!(c.command(4e6).unwrap().iter().all(|v| v.is_finite()));
    assert!(c.measure(4e6 - 0.01, &x).is_ok(), "a late measurement after the gap");
    assert!(start.elapsed().as_secs_f64() < 5.0, "{:?}", start.elapsed());
}

/// A gap longer than `MAX_FLOWED_GAP_STEPS` with an estimated (one delay or
/// per input) or a varying delay is held at once, and the loop after it is
/// the loop that held the gap tick by tick (`b`, through a `predict` at every
/// tick): the same commands, Ẑ and delay estimate, up to the rounding of the
/// estimator's running sum taken in closed form.
#[test]
fn a_long_gap_with_an_estimated_or_varying_delay_is_held_at_once() {
    let model = bundled::xarm6();
    let (n, gap) = (model.nv(), 12_000);
    assert!(gap > nop_core::limits::MAX_FLOWED_GAP_STEPS);
    // b's Ẑ flows 12 s under the held input, far beyond the divergence guard's speed.
    let base = SimConfig { duration: 15.0, noise_std_q: 0.0, noise_std_v: 0.0, max_velocity: 1e12, ..SimConfig::default() };
    let range = DelayEstimateOptions { min_delay: 0.05, max_delay: 0.5, ..DelayEstimateOptions::default() };
    let cases = [
        ("estimated", base.clone(), Some(range.clone())),
        ("estimated per input", base.clone(), Some(DelayEstimateOptions { per_input: true, ..range.clone() })),
        ("varying", SimConfig { delay_variation: DelayVariation::Sinusoid { amplitude: 0.05, frequency: 1.0 }, ..base.clone() }, None),
    ];
    for (name, config, estimate) in cases {
        let dt = config.dt;
        let make = || {
            let mut c = xarm6_compensator(&model, &config);
            if let Some(o) = &estimate {
                c.estimate_delay(o).unwrap();
            }
            c
        };
        let (mut a, mut b) = (make(), make());
        // Both run the same loop (a's plant, its measurements every 20 ticks) around the gap.
        let mut plant = Dynamics::new(&model, dt);
        let mut x = initial_state(&config, &model, 5, 0);
        let mut run = |a: &mut Compensator<'static, NumericalPredictor>,
                       b: &mut Compensator<'static, NumericalPredictor>,
                       from: usize,
                       to: usize,
                       x: &mut Vec<f64>| {
            for k in from..to {
                if (k - from).is_multiple_of(20) {
                    assert_eq!(a.measure_at_step(k, x).unwrap(), b.measure_at_step(k, x).unwrap());
                }
                let ua = a.command_at_step(k).unwrap().to_vec();
                let ub = b.command_at_step(k).unwrap().to_vec();
                let worst = ua.iter().zip(&ub).map(|(p, q)| (p - q).abs() / (1.0 + p.abs())).fold(0.0, f64::max);
                assert!(worst < 1e-9, "{name}, tick {k}: commands differ by {worst:e}");
                assert_eq!(bits(a.applied()), bits(b.applied()), "{name}, tick {k}: applied");
                plant.rk4_step(x, &a.applied()[..n]);
            }
        };
        run(&mut a, &mut b, 0, 600, &mut x);
        let err = a.command_at_step(600 + gap).unwrap_err().to_string();
        assert!(err.contains("a measurement at"), "{name}: {err}");
        for k in 600..600 + gap {
            b.predict_at_step(k).unwrap();
        }
        b.predict_at_step(600 + gap).unwrap();
        assert_eq!(a.stats().held_ticks, b.stats().held_ticks, "{name}");
        assert_eq!(a.next_step(), b.next_step(), "{name}");
        let (la, lb) = (a.delay_line(), b.delay_line());
        assert_eq!(la.len(), lb.len(), "{name}");
        assert!((0..la.len()).all(|i| la.get(i) == lb.get(i)), "{name}: the delay lines differ");
        run(&mut a, &mut b, 600 + gap, 600 + gap + 1500, &mut x);
        if let (Some(ea), Some(eb)) = (a.delay_estimator(), b.delay_estimator()) {
            let both = |f: fn(&nop_core::sim::DelayEstimator) -> Vec<f64>| (f(ea), f(eb));
            for (what, (pa, pb)) in
                [("estimate", both(|e| e.estimate_seconds().collect())), ("standard error", both(|e| e.standard_error_seconds().collect()))]
            {
                assert!(pa.iter().zip(&pb).all(|(p, q)| (p - q).abs() <= 1e-9 * p.abs().max(1e-3)), "{name}: {what} {pa:?} against {pb:?}");
            }
            assert!(eb.stats().updates > 50, "{name}: {:?}", eb.stats());
        }
    }
    // With an estimated delay a gap of 4·10⁹ ticks costs what a constant delay's does.
    let mut c = xarm6_compensator(&model, &base);
    c.estimate_delay(&DelayEstimateOptions { per_input: true, ..range }).unwrap();
    let x = initial_state(&base, &model, 0, 0);
    c.measure(0.0, &x).unwrap();
    c.command(0.0).unwrap();
    let start = std::time::Instant::now();
    assert!(c.command(4e6).unwrap_err().to_string().contains("a measurement at t = 4000000 s first"));
    assert_eq!(c.stats().held_ticks, 4_000_000_000 - 1);
    assert!(c.measure(4e6, &x).unwrap());
    assert!(c.command(4e6).unwrap().iter().all(|v| v.is_finite()));
    assert!(start.elapsed().as_secs_f64() < 5.0, "{:?}", start.elapsed());
}

#[test]
fn a_table_reference_must_cover_t_plus_d() {
    let model = bundled::xarm6();
    let n = model.nv();
    let config = SimConfig { duration: 0.05, delay: 0.05, ..SimConfig::default() };
    let rows = 100; // t = 0 .. 0.099 s
    let table = Reference::table(config.dt, vec![0.1; rows * n], vec![0.0; rows * n], vec![0.0; rows * n], n).unwrap();
    let x = initial_state(&config, &model, 0, 0);
    let mut c = Compensator::new(&model, &config, Some(table), NumericalPredictor::exact(), &CompensatorOptions::default()).unwrap();
    c.measure(0.0, &x).unwrap();
    for k in 0..50 {
        c.command(k as f64 * 0.001).unwrap(); // t + D up to 0.099 s: the last row
    }
    let err = c.command(0.05).unwrap_err();
    let text = err.to_string();
    assert!(matches!(err, NopError::Input { .. }), "{text}");
    assert!(text.contains("t = 0.1 s") && text.contains("last row 99 (t = 0.099 s)"), "{text}");
    assert_eq!(c.next_step(), 50, "nothing changed");
}
