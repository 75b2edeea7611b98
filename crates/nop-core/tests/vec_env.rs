//! The vectorised environment: an arm under zero corrections is nop's own
//! loop bit for bit, and results do not depend on the number of threads.

use std::sync::Arc;

use nop_core::sim::{simulate, EnvOptions, NumericalPredictor, Reference, Sampling, SimConfig, VecEnv};

fn run(env: &mut VecEnv, seed: u64, steps: usize, action: impl Fn(usize, usize) -> f64) -> (Vec<f64>, Vec<f64>, Vec<bool>) {
    let (num, n, d) = (env.num_envs(), env.nv(), env.obs_dim());
    let mut obs = vec![0.0; num * d];
    env.reset(seed, 0, &mut obs).unwrap();
    let (mut all_obs, mut all_rewards, mut all_flags) = (obs.clone(), vec![], vec![]);
    let (mut r, mut te, mut tr) = (vec![0.0; num], vec![false; num], vec![false; num]);
    let mut actions = vec![0.0; num * n];
    for k in 0..steps {
        for (i, a) in actions.iter_mut().enumerate() {
            *a = action(k, i);
        }
        env.step(&actions, &mut obs, &mut r, &mut te, &mut tr).unwrap();
        all_obs.extend_from_slice(&obs);
        all_rewards.extend_from_slice(&r);
        all_flags.extend(te.iter().chain(&tr));
    }
    (all_obs, all_rewards, all_flags)
}

#[test]
fn zero_corrections_reproduce_simulate_bit_for_bit() {
    let model = Arc::new(nop_core::robot::bundled::xarm6());
    let config = SimConfig { duration: 1.0, ..SimConfig::default() };
    let sampling = Sampling::paper();
    let options = EnvOptions { residual: true, observe_prediction: true, ..EnvOptions::default() };
    let mut env = VecEnv::new(model.clone(), None, &config, &sampling, None, &options, 3, 1, 0).unwrap();
    let (obs, rewards, flags) = run(&mut env, 9, 999, |_, _| 0.0);
    assert!(flags.iter().all(|f| !f));
    let d = env.obs_dim();
    let reference = Reference::from_config(&config, &model);
    for i in 0..3u64 {
        let r = simulate(&model, &config, &sampling, &reference, &mut NumericalPredictor::exact(), 9, i).unwrap();
        let errors = r.tracking_error();
        for k in 0..999 {
            assert_eq!(-rewards[k * 3 + i as usize], errors[k + 1], "env {i}, step {k}");
            let row = &obs[(k * 3 + i as usize) * d..(k * 3 + i as usize + 1) * d];
            assert_eq!(&row[d - 12..], &r.z[k * 12..(k + 1) * 12], "env {i}, Ẑ at step {k}");
            assert_eq!(&row[..12], &r.x_meas[k * 12..(k + 1) * 12], "env {i}, measurement at step {k}");
        }
    }
}

#[test]
fn z_flowed_in_lanes_is_simulate_bit_for_bit() {
    // Five arms (a group of four and one alone) under zero corrections: each is
    // simulate(numerical) of its index, Ẑ included. Measured on the same ticks (uniform
    // sampling) the group's predictions are computed in lanes; on the paper's schedule each arm's
    // own; the advances between measurements in lanes either way. The 20 ms predictor step and
    // the exact predictor.
    let model = Arc::new(nop_core::robot::bundled::xarm6());
    let options = EnvOptions { residual: true, observe_prediction: true, ..EnvOptions::default() };
    for (predictor_step, sampling) in
        [(0.02, Sampling::Uniform { h: 0.02 }), (0.0, Sampling::Uniform { h: 0.05 }), (0.02, Sampling::paper())]
    {
        let config = SimConfig { duration: 0.6, predictor_step, ..SimConfig::default() };
        let mut env = VecEnv::new(model.clone(), None, &config, &sampling, None, &options, 5, 2, 0).unwrap();
        let steps = 599;
        let (obs, rewards, flags) = run(&mut env, 9, steps, |_, _| 0.0);
        assert!(flags.iter().all(|f| !f));
        let counts = env.flow_counts();
        assert!(counts.advances_in_lanes > 4 * 400 && counts.advances_alone > 400, "{counts:?}");
        if matches!(sampling, Sampling::Uniform { .. }) {
            // After t = 0 (each arm's own first prediction): four in lanes, the fifth alone.
            let samples = (0.6 / sampling.max_gap().unwrap()).round() as u64 - 1;
            assert_eq!((counts.predictions_in_lanes, counts.predictions_alone), (4 * samples, samples), "{counts:?}");
        }
        let d = env.obs_dim();
        let reference = Reference::from_config(&config, &model);
        for i in 0..5u64 {
            let mut predictor = NumericalPredictor::from_config(&config);
            let r = simulate(&model, &config, &sampling, &reference, &mut predictor, 9, i).unwrap();
            let errors = r.tracking_error();
            for k in 0..steps {
                let row = &obs[(k * 5 + i as usize) * d..(k * 5 + i as usize + 1) * d];
                assert_eq!(-rewards[k * 5 + i as usize], errors[k + 1], "{predictor_step}, env {i}, step {k}");
                assert_eq!(&row[d - 12..], &r.z[k * 12..(k + 1) * 12], "{predictor_step}, env {i}, Ẑ at step {k}");
                assert_eq!(&row[..12], &r.x_meas[k * 12..(k + 1) * 12], "{predictor_step}, env {i}, measurement at step {k}");
            }
        }
    }
}

#[test]
fn z_flowed_in_lanes_with_sub_steps_is_each_arm_alone() {
    // A model with stiff joint friction: Ẑ's flow sub-steps (Model::stable_substeps), in lanes as
    // in each arm's own compensator. Five arms measured on the same ticks against each alone, Ẑ
    // from the exact predictor (its steps are sub-stepped; a 20 ms step is one RK4 step, which
    // this friction makes diverge at the first measurement).
    let n = 6;
    let nominal = nop_core::robot::bundled::xarm6();
    let model = Arc::new(nominal.with_joint_friction(&[0.5; 6], &nominal.friction.clone(), 0.1).unwrap());
    assert!(model.stable_substeps(0.001).unwrap() > 1);
    let config =
        SimConfig { duration: 0.2, predictor_step: 0.0, plant_substeps: model.stable_substeps(0.001).unwrap(), ..SimConfig::default() };
    let options = EnvOptions { residual: true, observe_prediction: true, ..EnvOptions::default() };
    let sampling = Sampling::Uniform { h: 0.02 };
    let action = |k: usize, i: usize| 0.2 * ((k * 5 + i) as f64).cos();
    let mut env = VecEnv::new(model.clone(), None, &config, &sampling, None, &options, 5, 2, 0).unwrap();
    let (obs, rewards, flags) = run(&mut env, 4, 150, action);
    // Nothing ended: every step ticked (a reset would observe and reward nothing).
    assert!(flags.iter().all(|f| !f) && rewards.iter().all(|r| *r < 0.0) && env.episode(0) == 0);
    let counts = env.flow_counts();
    assert!(counts.advances_in_lanes > 0 && counts.predictions_in_lanes > 0, "{counts:?}");
    let d = env.obs_dim();
    for i in 0..5 {
        let mut one = VecEnv::new(model.clone(), None, &config, &sampling, None, &options, 1, 1, i as u64).unwrap();
        let (o1, r1, _) = run(&mut one, 4, 150, |k, j| action(k, i * n + j));
        for k in 0..=150 {
            assert_eq!(&obs[(k * 5 + i) * d..(k * 5 + i + 1) * d], &o1[k * d..(k + 1) * d], "arm {i}, obs {k}");
        }
        assert_eq!(r1, rewards.iter().skip(i).step_by(5).copied().collect::<Vec<_>>(), "arm {i}");
    }
}

#[test]
fn results_do_not_depend_on_threads_and_auto_reset_starts_the_next_episode() {
    let model = Arc::new(nop_core::robot::bundled::xarm6());
    let config = SimConfig { duration: 0.03, ..SimConfig::default() };
    let options = EnvOptions { observe_prediction: true, ..EnvOptions::default() };
    let action = |k: usize, i: usize| 0.3 * ((k * 7 + i * 3) as f64).sin();
    let mut runs = vec![];
    for threads in [1, 2, 4, 16] {
        let mut env = VecEnv::new(model.clone(), None, &config, &Sampling::paper(), None, &options, 8, threads, 0).unwrap();
        runs.push(run(&mut env, 4, 70, action));
        assert_eq!(env.episode(5), 2);
    }
    assert_eq!(runs[0], runs[1]);
    assert_eq!(runs[0], runs[2]);
    assert_eq!(runs[0], runs[3]);
    // Step 30 truncates every arm; step 31 resets it to episode 1, whose streams differ.
    let flags = &runs[0].2;
    assert!((0..8).all(|i| flags[29 * 16 + 8 + i]) && (0..8).all(|i| !flags[30 * 16 + 8 + i]));
    let d = (runs[0].0.len() / 71) / 8;
    assert_ne!(runs[0].0[..d], runs[0].0[31 * 8 * d..31 * 8 * d + d]);
}

#[test]
fn bad_parts_and_actions_are_typed_errors() {
    let model = Arc::new(nop_core::robot::bundled::xarm6());
    let config = SimConfig { duration: 0.1, ..SimConfig::default() };
    let sampling = Sampling::paper();
    let bad = |options: EnvOptions, num: usize, threads: usize| {
        let made = VecEnv::new(model.clone(), None, &config, &sampling, None, &options, num, threads, 0);
        match made {
            Err(nop_core::NopError::Config { field, .. }) => field,
            other => panic!("{other:?}"),
        }
    };
    assert_eq!(bad(EnvOptions { action_repeat: 0, ..EnvOptions::default() }, 1, 1), "action_repeat");
    assert_eq!(bad(EnvOptions { termination_cost: f64::NAN, ..EnvOptions::default() }, 1, 1), "termination_cost");
    assert_eq!(bad(EnvOptions::default(), 0, 1), "num_envs");
    assert_eq!(bad(EnvOptions::default(), 1, 0), "threads");
    let mut env = VecEnv::new(model.clone(), None, &config, &Sampling::paper(), None, &EnvOptions::default(), 2, 1, 0).unwrap();
    let d = env.obs_dim();
    let mut obs = vec![0.0; 2 * d];
    env.reset(0, 0, &mut obs).unwrap();
    let (mut r, mut te, mut tr) = ([0.0; 2], [false; 2], [false; 2]);
    let mut actions = [0.0; 12];
    actions[7] = f64::NAN;
    assert!(matches!(env.step(&actions, &mut obs, &mut r, &mut te, &mut tr), Err(nop_core::NopError::Input { .. })));
    assert!(matches!(env.step(&actions[..6], &mut obs, &mut r, &mut te, &mut tr), Err(nop_core::NopError::Shape { .. })));
}

/// Each of `num` arms alone in an environment of one (its own first index).
fn alone(
    model: &Arc<nop_core::Model>,
    config: &SimConfig,
    options: &EnvOptions,
    num: usize,
    steps: usize,
    action: impl Fn(usize, usize) -> f64 + Copy,
) -> Vec<(Vec<f64>, Vec<f64>, Vec<bool>)> {
    let n = model.nv();
    (0..num)
        .map(|i| {
            let mut env = VecEnv::new(model.clone(), None, config, &Sampling::paper(), None, options, 1, 1, i as u64).unwrap();
            run(&mut env, 2, steps, |k, j| action(k, i * n + j))
        })
        .collect()
}

#[test]
fn arms_stepped_together_are_the_arms_stepped_alone() {
    // Six arms (a full batch of four and a partial one), three ticks per step, small torque
    // corrections on nop's computed torque; arms 1 and 4 push so hard (clipped at the torque
    // limits) that their episodes end within the first step's ticks, over and over, while
    // the others tick on to truncation.
    let model = Arc::new(nop_core::robot::bundled::xarm6());
    let config = SimConfig { duration: 0.15, max_velocity: 20.0, ..SimConfig::default() };
    let options = EnvOptions { residual: true, action_repeat: 3, observe_prediction: true, ..EnvOptions::default() };
    let n = model.nv();
    let action = move |k: usize, i: usize| {
        let arm = i / n;
        let scale = if arm == 1 || arm == 4 { 1e3 } else { 0.2 };
        scale * ((k * 5 + i) as f64).cos()
    };
    let mut env = VecEnv::new(model.clone(), None, &config, &Sampling::paper(), None, &options, 6, 2, 0).unwrap();
    let (obs, rewards, flags) = run(&mut env, 2, 90, action);
    let d = env.obs_dim();
    let single = alone(&model, &config, &options, 6, 90, action);
    let mut ended_early = 0;
    for (i, (o1, r1, f1)) in single.iter().enumerate() {
        for k in 0..=90 {
            assert_eq!(&obs[(k * 6 + i) * d..(k * 6 + i + 1) * d], &o1[k * d..(k + 1) * d], "arm {i}, obs {k}");
        }
        for k in 0..90 {
            assert_eq!(rewards[k * 6 + i], r1[k], "arm {i}, reward {k}");
            assert_eq!((flags[k * 12 + i], flags[k * 12 + 6 + i]), (f1[2 * k], f1[2 * k + 1]), "arm {i}, flags {k}");
        }
        // Terminated before the episode's 50 steps would truncate it.
        ended_early += usize::from((0..49).any(|k| f1[2 * k]));
    }
    assert_eq!(ended_early, 2, "arms 1 and 4 terminate early");
}

#[test]
fn randomised_delays_differ_per_arm_and_episode_are_estimated_and_do_not_depend_on_the_batch() {
    let model = Arc::new(nop_core::robot::bundled::xarm6());
    let config = SimConfig { duration: 3.0, ..SimConfig::default() };
    let sampling = Sampling::paper();
    let options = EnvOptions { residual: true, observe_prediction: true, min_delay: 0.15, max_delay: 0.25, ..EnvOptions::default() };
    let mut env = VecEnv::new(model.clone(), None, &config, &sampling, None, &options, 6, 2, 0).unwrap();
    let (obs, rewards, flags) = run(&mut env, 3, 2999, |_, _| 0.0);
    // Every arm tracks under its own unknown delay with zero corrections: nothing terminates.
    assert!(flags.iter().all(|f| !f), "an arm ended early");
    assert!(rewards.iter().all(|r| r.is_finite()));
    let delays: Vec<f64> = (0..6).map(|i| env.plant_delay(i)).collect();
    assert!(delays.iter().all(|d| (0.15..=0.25).contains(d)), "{delays:?}");
    assert!(delays.windows(2).any(|w| w[0] != w[1]), "the arms drew one delay: {delays:?}");
    for (i, d) in delays.iter().enumerate() {
        let e = env.delay_estimate(i).unwrap();
        assert!((e - d).abs() < 0.006, "arm {i}: estimate {e} of {d}");
    }
    // Arm 4 alone (a single env of first_index 4) is bit for bit arm 4 of the batch.
    let mut one = VecEnv::new(model.clone(), None, &config, &sampling, None, &options, 1, 1, 4).unwrap();
    let (obs_one, rewards_one, _) = run(&mut one, 3, 2999, |_, _| 0.0);
    let d = env.obs_dim();
    for k in 0..3000 {
        assert_eq!(&obs_one[k * d..(k + 1) * d], &obs[(k * 6 + 4) * d..(k * 6 + 5) * d], "step {k}");
    }
    assert_eq!(rewards_one, rewards.iter().skip(4).step_by(6).copied().collect::<Vec<_>>());
    assert_eq!(one.plant_delay(0), delays[4]);
    // The next episode draws again, and a bad range names delay_range.
    let mut obs = vec![0.0; 6 * d];
    env.reset(3, 1, &mut obs).unwrap();
    let again: Vec<f64> = (0..6).map(|i| env.plant_delay(i)).collect();
    assert_ne!(again, delays);
    let bad = EnvOptions { min_delay: 0.3, max_delay: 0.1, ..options.clone() };
    match VecEnv::new(model, None, &config, &sampling, None, &bad, 2, 1, 0) {
        Err(nop_core::NopError::Config { field, .. }) => assert_eq!(field, "delay_range"),
        other => panic!("{other:?}"),
    }
}

#[test]
fn num_envs_is_checked_against_memory_and_close_joins_the_threads() {
    let model = Arc::new(nop_core::robot::bundled::xarm6());
    let config = SimConfig::default();
    // 10⁷ arms of the paper's loop (within num_envs' range) would need about a terabyte: refused before allocation.
    let made = VecEnv::new(model.clone(), None, &config, &Sampling::paper(), None, &EnvOptions::default(), 10_000_000, 1, 0);
    match made {
        Err(nop_core::NopError::Config { field, expected, .. }) => {
            assert_eq!(field, "num_envs");
            assert!(expected.contains("KiB") && expected.contains("MAX_ENV_BYTES"), "{expected}");
        }
        other => panic!("{other:?}"),
    }
    let mut env = VecEnv::new(model, None, &config, &Sampling::paper(), None, &EnvOptions::default(), 4, 3, 0).unwrap();
    assert_eq!(env.threads(), 3);
    env.close().unwrap();
    assert_eq!(env.threads(), 1);
}
