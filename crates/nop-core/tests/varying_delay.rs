//! A time-varying input delay D(t): the exact predictor stays exact, a
//! constant profile is the fixed-delay loop bit for bit, bad profiles and
//! predictors that cannot follow them are refused.

use nop_core::sim::{simulate, DelayVariation, NumericalPredictor, PicardPredictor, Predictor, Reference, Sampling, SimConfig, SimResult};
use nop_core::{robots, Model, NopError};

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
    let model = robots::xarm6();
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
            let w = 2 * r.nv;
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
    let model = robots::xarm6();
    let config = SimConfig { predictor_step: 0.01, ..noise_free(profiles().remove(0)) };
    let r = run(&model, &config, &Sampling::Bounded { h_min: 0.02, h_max: 0.1 }, &mut NumericalPredictor::from_config(&config)).unwrap();
    let worst = r.state_prediction_error().iter().cloned().fold(0.0, f64::max);
    assert!(worst > 0.0 && worst < 1e-4, "10 ms steps: {worst:e}");
}

#[test]
fn a_constant_profile_is_the_fixed_delay_loop_bit_for_bit() {
    let model = robots::xarm6();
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
    let model = robots::xarm6();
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
    let opts = nop_core::rollouts::RolloutOptions::default();
    assert!(matches!(opts.validate(&config, 6), Err(NopError::Config { field, .. }) if field == "delay_variation"));
}
