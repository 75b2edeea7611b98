//! Online adaptation in the closed loop: a payload, the dampings and scaled
//! links are estimated from the sparse, noisy measurements of the paper's
//! loop, and the estimate makes the loop track as the true model does; bad
//! options are typed errors; reset restores the nominal model.

use nop_core::robot::bundled;
use nop_core::sim::simulate::{run_loop, LoopSpec};
use nop_core::sim::{
    AdaptationOptions, Compensator, CompensatorOptions, DelayVariation, NumericalPredictor, Reference, Sampling, SimConfig,
};
use nop_core::{Model, NopError};

/// RMS of the tracking error after 1 s, and the trace, for `plant` controlled on `model`.
fn run(plant: &Model, model: &Model, config: &SimConfig, adaptation: Option<&AdaptationOptions>) -> (f64, nop_core::sim::SimResult) {
    let reference = Reference::from_config(config, model);
    let sampling = Sampling::paper();
    let spec = LoopSpec { plant, model, config, sampling: &sampling, reference: &reference, adaptation, delays: Default::default() };
    let mut predictor = NumericalPredictor::exact();
    let r = run_loop(&spec, &mut predictor, 0, 0, true, &mut |_, _, _| Ok(())).unwrap();
    let e = r.tracking_error();
    let skip = (1.0 / config.dt) as usize;
    let tail = &e[skip..];
    ((tail.iter().map(|x| x * x).sum::<f64>() / tail.len() as f64).sqrt(), r)
}

/// The estimate of `name` at the first measurement at or after `t`.
fn estimate_at(r: &nop_core::sim::SimResult, name: &str, t: f64) -> f64 {
    let trace = r.adaptation.as_ref().unwrap();
    let p = trace.names.len();
    let col = trace.names.iter().position(|n| n == name).unwrap_or_else(|| panic!("{name} in {:?}", trace.names));
    let row = trace.t.iter().position(|&s| s >= t).unwrap();
    trace.estimates[row * p + col]
}

#[test]
fn a_payload_is_estimated_within_one_percent_and_tracks_as_the_known_one() {
    let nominal = bundled::xarm6();
    let config = SimConfig { duration: 8.0, ..SimConfig::default() };
    for mass in [1.0, 3.0] {
        let plant = nominal.with_payload(mass, [0.0, 0.0, 0.05], [[0.0; 3]; 3], None).unwrap();
        let (known, _) = run(&plant, &plant, &config, None);
        let (wrong, _) = run(&plant, &nominal, &config, None);
        let (adapted, r) = run(&plant, &nominal, &config, Some(&AdaptationOptions::default()));
        let m = estimate_at(&r, "link6.payload.m", 5.0);
        let mcz = estimate_at(&r, "link6.payload.mcz", 5.0);
        assert!((m - mass).abs() < 0.01 * mass, "{mass} kg: estimated {m} kg at 5 s");
        assert!((mcz / m - 0.05).abs() < 0.003, "{mass} kg: centre of mass z {} m at 5 s", mcz / m);
        assert!(adapted < 1.1 * known && adapted < 0.8 * wrong, "{mass} kg: tracking {adapted} adapted, {known} known, {wrong} nominal");
        let trace = r.adaptation.as_ref().unwrap();
        assert_eq!(trace.t.len() * trace.names.len(), trace.estimates.len());
        assert_eq!(trace.stats.rejected, 0);
    }
}

#[test]
fn dampings_are_estimated_and_the_loop_no_longer_diverges() {
    let nominal = bundled::xarm6();
    let plant = nominal.with_joint_friction(&[2.0; 6], &[0.0; 6], 0.1).unwrap();
    let config = SimConfig { duration: 8.0, plant_substeps: plant.stable_substeps(0.001).unwrap(), ..SimConfig::default() };
    let options = AdaptationOptions { damping: true, ..AdaptationOptions::default() };
    let (known, _) = run(&plant, &plant, &config, None);
    let (adapted, r) = run(&plant, &nominal, &config, Some(&options));
    // Joints 1–5 within 10 % by 5 s; joint 6 (8e-5 kg·m² of inertia: its row says little
    // next to the payload's uncertainty) by the end (measured 1.62 at 5 s, 1.91 at 7.9 s).
    for (j, joint) in nominal.joint_names.iter().enumerate() {
        let t = if j < 5 { 5.0 } else { 7.9 };
        let b = estimate_at(&r, &format!("{joint}.damping"), t);
        assert!((b - 2.0).abs() < 0.2, "{joint}: damping {b} at {t} s");
    }
    assert!(adapted < 1.5 * known, "tracking {adapted} adapted, {known} known");
}

#[test]
fn without_information_the_estimate_stays_at_the_prior_and_the_loop_is_the_nominal_one() {
    // A prior too tight to move: the loop is the nominal one to round-off.
    let nominal = bundled::xarm6();
    let plant = nominal.with_payload(1.0, [0.0, 0.0, 0.05], [[0.0; 3]; 3], None).unwrap();
    let config = SimConfig { duration: 3.0, ..SimConfig::default() };
    let frozen = AdaptationOptions { prior_payload_mass_std: 1e-12, prior_payload_com_std: 1e-12, ..AdaptationOptions::default() };
    let (wrong, a) = run(&plant, &nominal, &config, None);
    let (adapted, b) = run(&plant, &nominal, &config, Some(&frozen));
    assert!((adapted - wrong).abs() < 1e-6 * wrong, "{adapted} vs {wrong}");
    assert_eq!(a.t.len(), b.t.len());
}

#[test]
fn bad_options_and_calls_are_typed_errors() {
    let model = bundled::xarm6();
    let config = SimConfig::default();
    let make = |config: &SimConfig| {
        let reference = Reference::from_config(config, &model);
        Compensator::new(&model, config, Some(reference), NumericalPredictor::exact(), &CompensatorOptions::default()).unwrap()
    };
    let field = |e: NopError| match e {
        NopError::Config { field, .. } => field,
        NopError::Input { what, .. } => what,
        other => panic!("{other:?}"),
    };
    let cases: Vec<(AdaptationOptions, &str)> = vec![
        (AdaptationOptions { links: vec!["no_such_link".into()], ..Default::default() }, "links"),
        (AdaptationOptions { payload_link: "nope".into(), ..Default::default() }, "payload_link"),
        (AdaptationOptions { payload: false, ..Default::default() }, "payload"),
        (AdaptationOptions { forgetting: 0.0, ..Default::default() }, "forgetting"),
        (AdaptationOptions { forgetting: 1.5, ..Default::default() }, "forgetting"),
        (AdaptationOptions { prior_payload_mass_std: f64::NAN, ..Default::default() }, "prior_payload_mass_std"),
        (AdaptationOptions { velocity_noise_std: -1.0, ..Default::default() }, "velocity_noise_std"),
        (AdaptationOptions { max_interval: 0.0, ..Default::default() }, "max_interval"),
    ];
    for (options, expected) in cases {
        let mut c = make(&config);
        assert_eq!(field(c.adapt(&options).unwrap_err()), expected);
    }
    // After the first call, and with a varying delay.
    let mut c = make(&config);
    c.measure(0.0, &[0.0; 12]).unwrap();
    assert_eq!(field(c.adapt(&AdaptationOptions::default()).unwrap_err()), "adapt");
    let varying = SimConfig { delay_variation: DelayVariation::Sinusoid { amplitude: 0.05, frequency: 2.0 }, ..SimConfig::default() };
    let mut c = make(&varying);
    assert_eq!(field(c.adapt(&AdaptationOptions::default()).unwrap_err()), "delay_variation");
}

#[test]
fn reset_restores_the_nominal_model_and_the_prior() {
    let nominal = bundled::xarm6();
    let plant = nominal.with_payload(2.0, [0.0, 0.0, 0.05], [[0.0; 3]; 3], None).unwrap();
    let config = SimConfig { duration: 2.0, ..SimConfig::default() };
    let reference = Reference::from_config(&config, &nominal);
    let mut c = Compensator::new(&nominal, &config, Some(reference), NumericalPredictor::exact(), &CompensatorOptions::default()).unwrap();
    c.adapt(&AdaptationOptions { damping: true, ..AdaptationOptions::default() }).unwrap();
    // Drive it with nop's plant for 1 s.
    let mut dynamics = nop_core::sim::Dynamics::new(&plant, config.dt);
    let mut x = nop_core::sim::simulate::initial_state(&config, &plant, 0, 0);
    for k in 0..1000usize {
        if k % 50 == 0 {
            c.measure_at_step(k, &x).unwrap();
        }
        c.command_at_step(k).unwrap();
        let u = c.applied().to_vec();
        dynamics.rk4_step(&mut x, &u);
    }
    let a = c.adaptation().unwrap();
    assert!(a.stats().updates >= 19 && a.estimate()[0] > 1.5, "{:?} {:?}", a.stats(), a.estimate());
    assert!(c.model().inertia[5] != nominal.inertia[5]);
    c.reset().unwrap();
    assert_eq!(c.model().inertia, nominal.inertia);
    assert_eq!(c.model().damping, nominal.damping);
    assert_eq!(c.model().apply_joint_friction, nominal.apply_joint_friction);
    let a = c.adaptation().unwrap();
    assert!(a.estimate().iter().all(|&x| x == 0.0) && a.stats().updates == 0);
    assert_eq!(a.standard_errors()[0], AdaptationOptions::default().prior_payload_mass_std);
}

#[test]
fn scaled_links_are_estimated_and_track_as_the_true_model() {
    let nominal = bundled::xarm6();
    let config = SimConfig { duration: 8.0, ..SimConfig::default() };
    let options = AdaptationOptions { scaled_links: vec!["*".into()], payload: false, ..AdaptationOptions::default() };
    for scale in [0.8, 1.2] {
        let plant = nominal.with_scaled_inertias(&[scale; 6]).unwrap();
        let (known, _) = run(&plant, &plant, &config, None);
        let (wrong, _) = run(&plant, &nominal, &config, None);
        let (adapted, r) = run(&plant, &nominal, &config, Some(&options));
        assert!(adapted < 1.1 * known && adapted < 0.5 * wrong, "×{scale}: tracking {adapted} adapted, {known} known, {wrong} nominal");
        // The links that carry the arm's gravity load are found to a few per cent.
        for link in ["link2", "link3"] {
            let s = estimate_at(&r, &format!("{link}.scale"), 5.0);
            assert!((s - scale).abs() < 0.05, "×{scale}: {link} scaled by {s} at 5 s");
        }
    }
}

#[test]
fn adapting_a_model_that_is_right_costs_almost_nothing() {
    // With no payload, q̇'s noise alone would put first moments on the flange that no
    // mass carries; they are held within the payload's reach (measured 0.2208 vs 0.2186).
    let model = bundled::xarm6();
    let config = SimConfig { duration: 8.0, ..SimConfig::default() };
    let (right, _) = run(&model, &model, &config, None);
    for options in [AdaptationOptions::default(), AdaptationOptions { damping: true, ..AdaptationOptions::default() }] {
        let (adapted, r) = run(&model, &model, &config, Some(&options));
        assert!(adapted < 1.1 * right, "{options:?}: tracking {adapted} adapted, {right} without");
        let m = estimate_at(&r, "link6.payload.m", 5.0);
        assert!(m.abs() < 0.02, "a payload of {m} kg found on the bare arm");
    }
}
