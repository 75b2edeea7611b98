//! The coarse-step classical predictors: convergence order as the step
//! shrinks, and bit-identity with the exact predictor at step = dt.

use nop_core::sim::simulate::{run_loop, LoopSpec};
use nop_core::sim::{simulate, DelayLine, Dynamics, NumericalPredictor, PicardPredictor, Predictor, Reference, Sampling, SimConfig};

/// Plant states and delay lines of the paper's noisy loop (bounded sampling,
/// σ = 0.005) at a few times: inputs with the jumps that resets cause.
fn operating_points(config: &SimConfig) -> Vec<(Vec<f64>, DelayLine)> {
    let model = nop_core::robot::bundled::xarm6();
    let reference = Reference::from_config(config, &model);
    let mut points = vec![];
    let at = [1500usize, 4321, 9000];
    let mut observe = |k: usize, x: &[f64], line: &DelayLine| {
        if at.contains(&k) {
            points.push((x.to_vec(), line.clone()));
        }
        Ok(())
    };
    let sampling = Sampling::Bounded { h_min: 0.02, h_max: 0.1 };
    let spec = LoopSpec {
        plant: &model,
        model: &model,
        config,
        sampling: &sampling,
        reference: &reference,
        adaptation: None,
        delays: Default::default(),
    };
    run_loop(&spec, &mut NumericalPredictor::exact(), 0, 0, false, &mut observe).unwrap();
    points
}

fn predict(p: &mut dyn Predictor, config: &SimConfig, x: &[f64], line: &DelayLine) -> (Vec<f64>, u64) {
    let model = nop_core::robot::bundled::xarm6();
    let mut dynamics = Dynamics::new(&model, config.dt);
    p.prepare(&model, config, Some(&Reference::from_config(config, &model))).unwrap();
    let mut z = vec![0.0; x.len()];
    p.predict(&mut dynamics, x, line, 1.0, &mut z).unwrap();
    (z, dynamics.dynamics_calls)
}

fn distance(a: &[f64], b: &[f64]) -> f64 {
    a.iter().zip(b).map(|(x, y)| (x - y) * (x - y)).sum::<f64>().sqrt()
}

/// Observed order p over the whole range of steps: e(H_last)/e(H_first) = (H_last/H_first)^p.
fn order(steps: &[usize], errors: &[f64]) -> f64 {
    let last = steps.len() - 1;
    (errors[last] / errors[0]).ln() / (steps[last] as f64 / steps[0] as f64).ln()
}

/// Errors of a predictor family against the exact predictor at steps 5, 10, 20, 40 ms.
fn errors(config: &SimConfig, make: &dyn Fn(usize) -> Box<dyn Predictor>) -> Vec<(Vec<f64>, f64)> {
    let steps = [5usize, 10, 20, 40];
    operating_points(config)
        .into_iter()
        .map(|(x, line)| {
            let (exact, _) = predict(&mut NumericalPredictor::exact(), config, &x, &line);
            let errors: Vec<f64> = steps.iter().map(|&k| distance(&predict(make(k).as_mut(), config, &x, &line).0, &exact)).collect();
            let p = order(&steps, &errors);
            eprintln!("errors at {steps:?} ms: {errors:?}, observed order {p:.2}");
            (errors, p)
        })
        .collect()
}

/// Noise-free measurements: the exact predictor leaves no jumps in the inputs.
fn smooth() -> SimConfig {
    SimConfig { duration: 10.0, noise_std_q: 0.0, noise_std_v: 0.0, ..SimConfig::default() }
}

#[test]
fn coarse_rk4_converges_at_fourth_order_for_smooth_inputs() {
    for (errors, p) in errors(&smooth(), &|k| Box::new(NumericalPredictor::with_steps(k))) {
        // 3.4–4.3 measured over the three states.
        assert!(p > 3.2, "fourth-order convergence expected, observed {p} (errors {errors:?})");
    }
}

#[test]
fn coarse_rk4_converges_with_the_jumps_of_noisy_resets() {
    // Noisy measurements reset Ẑ at every sample, so the inputs jump: the
    // order drops (2.6–3.9 measured here); the moments keep ∫s^p·u exact, p ≤ 2.
    let noisy = SimConfig { duration: 10.0, ..SimConfig::default() };
    for (errors, p) in errors(&noisy, &|k| Box::new(NumericalPredictor::with_steps(k))) {
        assert!(p > 2.3, "observed order {p} (errors {errors:?})");
        assert!(errors[2] < 2e-5, "20 ms step: error {} against the exact predictor", errors[2]);
    }
}

#[test]
fn coarse_rk4_counts_its_dynamics_calls() {
    let config = SimConfig { duration: 10.0, ..SimConfig::default() };
    for (x, line) in operating_points(&config) {
        let (exact, exact_calls) = predict(&mut NumericalPredictor::exact(), &config, &x, &line);
        assert_eq!(exact_calls, 800);
        let mut errors = vec![];
        for k in [5usize, 10, 20, 40, 30] {
            let (z, calls) = predict(&mut NumericalPredictor::with_steps(k), &config, &x, &line);
            assert_eq!(calls, 4 * 200usize.div_ceil(k) as u64, "RK4 calls at k = {k}");
            errors.push(distance(&z, &exact));
        }
        assert!(errors.iter().all(|e| e.is_finite() && *e > 0.0));
    }
}

#[test]
fn coarse_picard_converges_at_second_order_for_smooth_inputs() {
    let config = SimConfig { picard_tolerance: 1e-13, picard_max_iterations: 500, ..smooth() };
    let make = |k| -> Box<dyn Predictor> { Box::new(PicardPredictor::with_steps(k, 1, 1e-13, 500)) };
    for (errors, p) in errors(&config, &make) {
        // 1.8–2.0 measured over the three states.
        assert!(p > 1.7, "second-order convergence expected, observed {p} (errors {errors:?})");
    }
}

#[test]
fn step_dt_is_todays_predictor_bit_for_bit() {
    let model = nop_core::robot::bundled::xarm6();
    let base = SimConfig { duration: 2.0, ..SimConfig::default() };
    for (x, line) in operating_points(&SimConfig { duration: 10.0, ..SimConfig::default() }) {
        // Today's predictor, written out: N RK4 steps of dt under the held inputs.
        let mut dynamics = Dynamics::new(&model, base.dt);
        let mut today = x.clone();
        for i in 0..line.len() {
            dynamics.rk4_step(&mut today, line.get(i));
        }
        let explicit = SimConfig { predictor_step: base.dt, ..base.clone() };
        for config in [&base, &explicit] {
            assert_eq!(predict(&mut NumericalPredictor::from_config(config), config, &x, &line).0, today);
        }
    }
    // Whole loops, numerical and Picard: predictor_step = dt equals the default.
    let reference = Reference::from_config(&base, &model);
    let sampling = Sampling::Bounded { h_min: 0.02, h_max: 0.1 };
    let explicit = SimConfig { predictor_step: 0.001, ..base.clone() };
    let run = |c: &SimConfig, picard: bool| {
        let mut p: Box<dyn Predictor> =
            if picard { Box::new(PicardPredictor::from_config(c)) } else { Box::new(NumericalPredictor::from_config(c)) };
        simulate(&model, c, &sampling, &reference, p.as_mut(), 3, 0).unwrap()
    };
    for picard in [false, true] {
        let (a, b) = (run(&base, picard), run(&explicit, picard));
        assert_eq!(a.z, b.z);
        assert_eq!(a.x, b.x);
    }
    let mut old = PicardPredictor::new(1, base.picard_tolerance, base.picard_max_iterations);
    let new = run(&base, true);
    assert_eq!(simulate(&model, &base, &sampling, &reference, &mut old, 3, 0).unwrap().z, new.z);
}

#[test]
fn predictor_step_is_validated() {
    let model = nop_core::robot::bundled::xarm6();
    for bad in [0.0015, -0.01, 0.3, f64::NAN] {
        let c = SimConfig { predictor_step: bad, ..SimConfig::default() };
        let err = c.validate(&model).unwrap_err().to_string();
        assert!(err.contains("predictor_step"), "{bad}: {err}");
    }
    for good in [0.0, 0.001, 0.02, 0.2, 0.03] {
        SimConfig { predictor_step: good, ..SimConfig::default() }.validate(&model).unwrap();
    }
}
