//! The closed loop: exactness of the numerical predictor, the Picard
//! baseline, what the delay does without compensation, reproducibility.

use nop_core::robot::bundled;
use nop_core::sim::{simulate, NoPrediction, NumericalPredictor, PicardPredictor, Predictor, Reference, Sampling, SimConfig, SimResult};
use nop_core::Params;
use nop_core::{Model, NopError};

fn run(model: &Model, config: &SimConfig, sampling: &Sampling, predictor: &mut dyn Predictor, seed: u64) -> SimResult {
    simulate(model, config, sampling, &Reference::from_config(config, model), predictor, seed, 0).unwrap()
}

fn noise_free(duration: f64) -> SimConfig {
    SimConfig { duration, noise_std_q: 0.0, noise_std_v: 0.0, ..SimConfig::default() }
}

fn rms_after(xs: &[f64], skip: usize) -> f64 {
    nop_core::sim::simulate::rms(&xs[skip.min(xs.len())..])
}

#[test]
fn numerical_predictor_is_exact_for_exact_measurements_under_every_schedule() {
    let model = bundled::xarm6();
    let config = noise_free(3.0);
    let schedules = [
        Sampling::Uniform { h: 0.05 },
        Sampling::Bounded { h_min: 0.02, h_max: 0.1 },
        Sampling::Dropout { base: Box::new(Sampling::Bounded { h_min: 0.02, h_max: 0.1 }), p: 0.4 },
        Sampling::At { times: vec![0.5, 0.501, 1.7] },
    ];
    for sampling in &schedules {
        let r = run(&model, &config, sampling, &mut NumericalPredictor::exact(), 7);
        let err = r.state_prediction_error();
        let worst = err.iter().cloned().fold(0.0, f64::max);
        assert!(worst <= 1e-9, "{sampling:?}: max |z_k - x_(k+N)| = {worst:e}");
        assert!(r.x.iter().any(|v| v.abs() > 0.05), "the robot moved");
    }
}

#[test]
fn picard_agrees_with_numerical_to_its_tolerance_and_differs_when_loose() {
    let model = bundled::xarm6();
    let config = noise_free(0.6);
    let sampling = Sampling::Uniform { h: 0.05 };
    let exact = run(&model, &config, &sampling, &mut NumericalPredictor::exact(), 3);
    let compare = |substeps: usize, tol: f64| {
        let mut p = PicardPredictor::new(substeps, tol, 500);
        let r = run(&model, &config, &sampling, &mut p, 3);
        let n = 12;
        // Predictions at the sample instants (where the predictor ran).
        let worst = r
            .schedule
            .sample_steps
            .iter()
            .map(|&k| (0..n).map(|i| (r.z[k * n + i] - exact.z[k * n + i]).abs()).fold(0.0, f64::max))
            .fold(0.0, f64::max);
        (worst, p.iterations.mean())
    };
    // Tight tolerance and 4 trapezoid sub-steps: the fixed point is the trapezoid solution, whose
    // distance from RK4 at dt = 1 ms is the discretisation error, O((dt/M)²).
    let (tight, iters_tight) = compare(4, 1e-12);
    assert!(tight < 1e-6, "picard(M=4, tol=1e-12) vs numerical: {tight:e} after {iters_tight:.1} iterations");
    let (loose, iters_loose) = compare(4, 1e-1);
    assert!(loose > 10.0 * tight && loose > 1e-4, "a loose tolerance must show: {loose:e} vs {tight:e}");
    assert!(iters_loose < iters_tight);
    eprintln!(
        "picard vs numerical: tol 1e-12 → {tight:.2e} ({iters_tight:.1} iterations), tol 1e-1 → {loose:.2e} ({iters_loose:.1} iterations)"
    );
}

#[test]
fn without_compensation_the_delay_degrades_tracking() {
    let model = bundled::xarm6();
    let config = SimConfig::default();
    let sampling = Sampling::Bounded { h_min: 0.02, h_max: 0.1 };
    let numerical = run(&model, &config, &sampling, &mut NumericalPredictor::exact(), 0);
    let skip = 1000; // the first second
    let rms_num = rms_after(&numerical.tracking_error(), skip);
    let rms_pred = rms_after(&numerical.state_prediction_error(), skip);
    eprintln!(
        "numerical, noise 0.005, gaps in [0.02, 0.1] s: RMS tracking error after 1 s {rms_num:.4}, RMS prediction error {rms_pred:.4}"
    );
    // The paper's figure: RMS tracking error of the same order, 0.1–0.3, after the first second.
    assert!((0.1..=0.3).contains(&rms_num), "numerical RMS tracking error {rms_num}");
    // Measured: without compensation the loop diverges at D = 0.2 s (at 1.37 s, seed 0) ...
    let none = simulate(&model, &config, &sampling, &Reference::from_config(&config, &model), &mut NoPrediction, 0, 0);
    assert!(
        matches!(none, Err(NopError::Divergence { .. })),
        "none at D = 0.2 s: {:?}",
        none.map(|r| rms_after(&r.tracking_error(), skip))
    );
    // ... and at D = 0.05 s it still tracks, about 2.3 times worse than with the numerical predictor.
    let short = SimConfig { delay: 0.05, ..config };
    let num = rms_after(&run(&model, &short, &sampling, &mut NumericalPredictor::exact(), 0).tracking_error(), skip);
    let none = rms_after(&run(&model, &short, &sampling, &mut NoPrediction, 0).tracking_error(), skip);
    eprintln!("D = 0.05 s: RMS tracking error after 1 s none {none:.4}, numerical {num:.4}, ratio {:.2}", none / num);
    assert!(none > 2.0 * num, "none {none} vs numerical {num}");
}

#[test]
fn same_seed_same_result_other_seed_differs() {
    let model = bundled::xarm6();
    let config = SimConfig { duration: 1.0, ..SimConfig::default() };
    let sampling = Sampling::Bounded { h_min: 0.02, h_max: 0.1 };
    let a = run(&model, &config, &sampling, &mut NumericalPredictor::exact(), 11);
    let b = run(&model, &config, &sampling, &mut NumericalPredictor::exact(), 11);
    let c = run(&model, &config, &sampling, &mut NumericalPredictor::exact(), 12);
    assert_eq!(a.x, b.x);
    assert_eq!(a.z, b.z);
    assert_eq!(a.schedule, b.schedule);
    assert_ne!(a.x, c.x);
    assert_ne!(a.schedule, c.schedule);
}

#[test]
fn divergence_is_reported_with_time_and_joint() {
    let model = bundled::xarm6();
    // Huge gains and no clip make the delayed loop explode.
    let config = SimConfig { kp: 4e4, kd: 0.0, torque_limit: 1e9, max_velocity: 50.0, duration: 5.0, ..SimConfig::default() };
    let err = simulate(&model, &config, &Sampling::Uniform { h: 0.05 }, &Reference::from_config(&config, &model), &mut NoPrediction, 0, 0)
        .unwrap_err();
    match err {
        NopError::Divergence { time, message, .. } => {
            assert!(time > 0.0 && time < 5.0);
            assert!(message.contains("joint"), "{message}");
        }
        other => panic!("{other:?}"),
    }
}

#[test]
fn bad_configs_name_the_field() {
    let model = bundled::xarm6();
    let field = |c: SimConfig| match c.validate(&model) {
        Err(NopError::Config { field, .. }) => field,
        other => panic!("{other:?}"),
    };
    assert_eq!(field(SimConfig { delay: 0.2005, ..SimConfig::default() }), "delay");
    assert_eq!(field(SimConfig { noise_std_q: -1.0, ..SimConfig::default() }), "noise_std_q");
    assert_eq!(field(SimConfig { dt: f64::NAN, ..SimConfig::default() }), "dt");
    assert_eq!(field(SimConfig { kp: f64::INFINITY, ..SimConfig::default() }), "kp");
    assert_eq!(field(SimConfig { reference_phases: vec![0.0; 3], ..SimConfig::default() }), "reference_phases");
    assert_eq!(field(SimConfig { duration: 0.0, ..SimConfig::default() }), "duration");
    assert!(matches!(SimConfig::from_json(r#"{"dtt": 1}"#), Err(NopError::Config { .. })));
    let c = SimConfig::from_json(&SimConfig::default().to_json()).unwrap();
    assert_eq!(c, SimConfig::default());
}

#[test]
fn an_episode_stepped_by_hand_and_reset_in_place_is_simulate_bit_for_bit() {
    use nop_core::sim::simulate::initial_state;
    use nop_core::sim::{Compensator, CompensatorOptions, Dynamics, Episode, EpisodeStart};
    let model = bundled::xarm6();
    // The paper's noise and random sampling, and input noise: every stream of the episode is drawn.
    let config = SimConfig { duration: 0.6, torque_noise_std: 0.05, ..SimConfig::default() };
    let sampling = Sampling::paper();
    let reference = Reference::from_config(&config, &model);
    let seed = 7;
    let want: Vec<SimResult> = (0..2)
        .map(|index| simulate(&model, &config, &sampling, &reference, &mut NumericalPredictor::from_config(&config), seed, index).unwrap())
        .collect();
    let n = model.nv();
    let options = CompensatorOptions { max_measurement_age: 0.0, time_calls: false };
    let compensator =
        Compensator::new(&model, &config, Some(reference.clone()), NumericalPredictor::from_config(&config), &options).unwrap();
    let sigma = (0..2 * n).map(|i| if i < n { config.noise_std_q } else { config.noise_std_v }).collect();
    let start = EpisodeStart { x: initial_state(&config, &model, seed, 0), sigma, position_dim: n };
    let mut episode = Episode::new(compensator, start, &config, &sampling, None, seed, 0).unwrap();
    let mut plant = Dynamics::new(&model, config.dt);
    let mut run = |episode: &mut Episode<'_, NumericalPredictor, Model>| {
        let (mut xs, mut applied) = (vec![], vec![]);
        for _ in 0..config.steps() {
            xs.extend_from_slice(episode.state());
            episode.sense().unwrap();
            episode.act().unwrap();
            applied.extend_from_slice(episode.applied());
            let (x, u) = episode.plant_io();
            plant.rk4_step(x, u);
            episode.advance();
        }
        (xs, applied)
    };
    // Episode 0, then 1 and 0 again in the same episode, reset in place.
    for index in [0, 1, 0] {
        if index != 0 || episode.tick() != 0 {
            episode.reset(seed, index as u64, &initial_state(&config, &model, seed, index as u64)).unwrap();
        }
        let (xs, applied) = run(&mut episode);
        assert_eq!(xs, want[index].x, "episode {index}: the states");
        assert_eq!(applied, want[index].u_applied, "episode {index}: the inputs the plant received");
    }
}
