//! The hot paths allocate nothing on a warmed `Data`: a counting global
//! allocator proves it. (One test in this binary so no other test allocates
//! concurrently.)

use std::alloc::{GlobalAlloc, Layout, System};
use std::sync::atomic::{AtomicUsize, Ordering};

struct Counting;

static ALLOCATIONS: AtomicUsize = AtomicUsize::new(0);

std::thread_local! {
    // Only the test's own thread is counted: the harness's threads may allocate meanwhile
    // (seen once under heavy load). A const-initialised Cell needs no allocation to read.
    static COUNTED: std::cell::Cell<bool> = const { std::cell::Cell::new(false) };
}

fn count() {
    if COUNTED.with(|c| c.get()) {
        ALLOCATIONS.fetch_add(1, Ordering::SeqCst);
    }
}

unsafe impl GlobalAlloc for Counting {
    unsafe fn alloc(&self, layout: Layout) -> *mut u8 {
        count();
        unsafe { System.alloc(layout) }
    }
    unsafe fn dealloc(&self, ptr: *mut u8, layout: Layout) {
        unsafe { System.dealloc(ptr, layout) }
    }
    unsafe fn realloc(&self, ptr: *mut u8, layout: Layout, new_size: usize) -> *mut u8 {
        count();
        unsafe { System.realloc(ptr, layout, new_size) }
    }
}

#[global_allocator]
static GLOBAL: Counting = Counting;

#[test]
fn dynamics_allocate_nothing_on_a_warm_data() {
    COUNTED.with(|c| c.set(true));
    let model = nop_core::robot::bundled::xarm6();
    let mut data = nop_core::Data::new(&model);
    let (q, v, a) = ([0.1, -0.4, 0.3, 0.8, -0.2, 0.5], [0.5, 0.1, -0.3, 0.2, 0.9, -1.0], [1.0, 2.0, -1.0, 0.5, 0.0, 3.0]);
    // Warm up, then count.
    nop_core::rnea(&model, &mut data, &q, &v, &a).unwrap();
    let before = ALLOCATIONS.load(Ordering::SeqCst);
    let mut checksum = 0.0;
    for _ in 0..100 {
        checksum += nop_core::rnea(&model, &mut data, &q, &v, &a).unwrap()[0];
        checksum += nop_core::aba(&model, &mut data, &q, &v, &a).unwrap()[0];
        checksum += nop_core::crba(&model, &mut data, &q).unwrap()[0];
        checksum += nop_core::nonlinear_effects(&model, &mut data, &q, &v).unwrap()[0];
        checksum += nop_core::gravity(&model, &mut data, &q).unwrap()[0];
        checksum += nop_core::joint_torque_regressor(&model, &mut data, &q, &v, &a).unwrap()[0];
    }
    let after = ALLOCATIONS.load(Ordering::SeqCst);
    assert!(checksum.is_finite());
    assert_eq!(after - before, 0, "the dynamics allocated {} times in 600 calls", after - before);

    // The same on a robot with a mimic joint (its tree's workspace is in Data): the xArm6 with
    // a gripper whose second finger follows the first, and forward dynamics in the integrators'
    // factor-then-solve form through the closed loop below.
    {
        let text = nop_core::robot::bundled::XARM6_URDF.replacen(
            "</robot>",
            r#"<link name="f1"><inertial><mass value="0.1"/><inertia ixx="1e-4" ixy="0" ixz="0" iyy="1e-4" iyz="0" izz="1e-4"/></inertial></link>
               <link name="f2"><inertial><mass value="0.1"/><inertia ixx="1e-4" ixy="0" ixz="0" iyy="1e-4" iyz="0" izz="1e-4"/></inertial></link>
               <joint name="finger1" type="prismatic"><parent link="link6"/><child link="f1"/><axis xyz="0 1 0"/><limit lower="0" upper="0.04" effort="20" velocity="0.2"/></joint>
               <joint name="finger2" type="prismatic"><parent link="link6"/><child link="f2"/><axis xyz="0 -1 0"/><limit lower="0" upper="0.04" effort="20" velocity="0.2"/><mimic joint="finger1" multiplier="0.9"/></joint>
               </robot>"#,
            1,
        );
        let mimic = nop_core::Model::from_urdf_str(&text).unwrap();
        assert!(mimic.has_mimic() && mimic.nv() == 7);
        let mut data = nop_core::Data::new(&mimic);
        let (q, v, a) =
            ([0.1, -0.4, 0.3, 0.8, -0.2, 0.5, 0.01], [0.5, 0.1, -0.3, 0.2, 0.9, -1.0, 0.1], [1.0, 2.0, -1.0, 0.5, 0.0, 3.0, 0.2]);
        nop_core::rnea(&mimic, &mut data, &q, &v, &a).unwrap();
        nop_core::aba(&mimic, &mut data, &q, &v, &a).unwrap();
        let before = ALLOCATIONS.load(Ordering::SeqCst);
        let mut checksum = 0.0;
        for _ in 0..100 {
            checksum += nop_core::rnea(&mimic, &mut data, &q, &v, &a).unwrap()[0];
            checksum += nop_core::aba(&mimic, &mut data, &q, &v, &a).unwrap()[0];
            checksum += nop_core::crba(&mimic, &mut data, &q).unwrap()[0];
            checksum += nop_core::nonlinear_effects(&mimic, &mut data, &q, &v).unwrap()[0];
            checksum += nop_core::gravity(&mimic, &mut data, &q).unwrap()[0];
            checksum += nop_core::joint_torque_regressor(&mimic, &mut data, &q, &v, &a).unwrap()[0];
            checksum += nop_core::kinetic_energy(&mimic, &mut data, &q, &v).unwrap();
        }
        let after = ALLOCATIONS.load(Ordering::SeqCst);
        assert!(checksum.is_finite());
        assert_eq!(after - before, 0, "the dynamics of a mimic model allocated {} times in 700 calls", after - before);
        use nop_core::sim::{Compensator, CompensatorOptions, NumericalPredictor, Reference, SimConfig};
        let config = SimConfig::default();
        let reference = Reference::from_config(&config, &mimic);
        let mut c =
            Compensator::new(&mimic, &config, Some(reference), NumericalPredictor::with_steps(4), &CompensatorOptions::default()).unwrap();
        let x = [0.01; 14];
        c.measure(0.0, &x).unwrap();
        c.command(0.0).unwrap();
        let before = ALLOCATIONS.load(Ordering::SeqCst);
        let mut sum = 0.0;
        for k in 1..500usize {
            let t = k as f64 * config.dt;
            if k % 10 == 0 {
                c.measure(t, &x).unwrap();
            }
            sum += c.command(t).unwrap()[0];
        }
        let after = ALLOCATIONS.load(Ordering::SeqCst);
        assert!(sum.is_finite());
        assert_eq!(after - before, 0, "the compensator of a mimic model allocated {} times in 500 ticks", after - before);
    }

    // The compensator's ticks: measure (on time and late), command, missed
    // ticks, predict-only calls; with the exact and the coarse numerical
    // predictor, constant and varying delay; the robot's compensator and the
    // generic one of a system (the unicycle, the robot as a system).
    use nop_core::sim::{Compensator, CompensatorOptions, DelayVariation, NumericalPredictor, Reference, SimConfig};
    {
        use nop_core::system::{RigidBody, Unicycle};
        /// The ticks, after a warm-up of one call of each kind: their sum and the allocations they made.
        fn ticks<P: nop_core::sim::Predictor<S>, S: nop_core::sim::Controlled>(
            c: &mut Compensator<'_, P, S>,
            x: &[f64],
            dt: f64,
        ) -> (f64, usize) {
            let mut own = vec![0.0; c.input_len()];
            c.measure(0.0, x).unwrap();
            c.command(0.0).unwrap();
            c.measure(0.001, x).unwrap();
            c.command(0.001).unwrap();
            let before = ALLOCATIONS.load(Ordering::SeqCst);
            let mut sum = 0.0;
            for k in 2..1000usize {
                let t = k as f64 * dt;
                if k % 50 == 0 {
                    c.measure(t, x).unwrap();
                }
                if k % 50 == 20 {
                    c.measure(t - 0.015, x).unwrap(); // 15 ms late
                }
                if k % 97 == 0 {
                    continue; // a missed tick, held at the next command
                }
                if k % 3 == 0 {
                    // Your own controller: here the last command again.
                    sum += c.predict(t).unwrap()[0];
                    own.copy_from_slice(c.last_command());
                    c.record(t, &own).unwrap();
                } else {
                    sum += c.command(t).unwrap()[0];
                }
            }
            assert!(c.stats().late_measurements > 15 && c.stats().held_ticks > 5, "{:?}", c.stats());
            (sum, ALLOCATIONS.load(Ordering::SeqCst) - before)
        }
        let varying = SimConfig { delay_variation: DelayVariation::Sinusoid { amplitude: 0.05, frequency: 2.0 }, ..SimConfig::default() };
        let unicycle = Unicycle::default();
        let x = [0.01, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0];
        for (config, steps) in [(SimConfig::default(), 1), (SimConfig::default(), 20), (varying, 1)] {
            let options = CompensatorOptions::default();
            let reference = Reference::from_config(&config, &model);
            let mut c = Compensator::new(&model, &config, Some(reference), NumericalPredictor::with_steps(steps), &options).unwrap();
            let (sum, allocations) = ticks(&mut c, &x, config.dt);
            assert!(sum.is_finite());
            assert_eq!(allocations, 0, "the compensator allocated {allocations} times in 1000 ticks ({steps}-step predictor)");
            let mut c = Compensator::for_system(&unicycle, &config, NumericalPredictor::with_steps(steps), &options).unwrap();
            let (sum, allocations) = ticks(&mut c, &[0.01, 0.0, 0.1], config.dt);
            assert!(sum.is_finite());
            assert_eq!(allocations, 0, "the unicycle's compensator allocated {allocations} times in 1000 ticks ({steps}-step predictor)");
            let body = RigidBody::from_config(&model, &config);
            let mut c = Compensator::for_system(&body, &config, NumericalPredictor::with_steps(steps), &options).unwrap();
            let (sum, allocations) = ticks(&mut c, &x, config.dt);
            assert!(sum.is_finite());
            assert_eq!(allocations, 0, "the RigidBody compensator allocated {allocations} times in 1000 ticks ({steps}-step predictor)");
        }
        // Picard keeps counts of its iterations, not a list: its ticks allocate nothing either.
        {
            let config = SimConfig::default();
            let reference = Reference::from_config(&config, &model);
            let picard = nop_core::sim::predictor::PicardPredictor::from_config(&config);
            let mut c = Compensator::new(&model, &config, Some(reference), picard, &CompensatorOptions::default()).unwrap();
            let (sum, allocations) = ticks(&mut c, &x, config.dt);
            assert!(sum.is_finite());
            assert_eq!(allocations, 0, "the Picard compensator allocated {allocations} times in 1000 ticks");
        }
        // Estimating the delay: one for all inputs (every kind of call), and one per input
        // against a plant whose inputs arrive 0.15–0.25 s late, so that the estimates and the line change.
        use nop_core::sim::{DelayEstimateOptions, Dynamics, PlantChannel, PlantDelay};
        let config = SimConfig { noise_std_q: 0.0, noise_std_v: 0.0, ..SimConfig::default() };
        let options = CompensatorOptions::default();
        for per_input in [false, true] {
            let estimate = DelayEstimateOptions { min_delay: 0.1, max_delay: 0.4, per_input, ..Default::default() };
            let reference = Reference::from_config(&config, &model);
            let mut c = Compensator::new(&model, &config, Some(reference), NumericalPredictor::with_steps(20), &options).unwrap();
            c.estimate_delay(&estimate).unwrap();
            let (sum, allocations) = if per_input {
                let mut plant = Dynamics::new(&model, config.dt);
                let mut state = x;
                let hold = c.holding_input_at(&state).unwrap();
                let truths = PlantDelay::Constant { delays: vec![0.15, 0.17, 0.19, 0.21, 0.23, 0.25] };
                let mut channel = PlantChannel::new(&truths, 6, config.dt, &hold).unwrap();
                let mut applied = vec![0.0; 6];
                c.measure(0.0, &state).unwrap();
                let before = ALLOCATIONS.load(Ordering::SeqCst);
                let mut sum = 0.0;
                for k in 0..3000usize {
                    let t = k as f64 * config.dt;
                    if k % 40 == 0 && k > 0 {
                        c.measure(t, &state).unwrap();
                    }
                    sum += c.command(t).unwrap()[0];
                    channel.step(k, c.sent(), &mut applied);
                    plant.rk4_step(&mut state, &applied);
                }
                assert!(c.delay_estimator().unwrap().stats().changes > 0, "{:?}", c.delay_estimator().unwrap().stats());
                (sum, ALLOCATIONS.load(Ordering::SeqCst) - before)
            } else {
                ticks(&mut c, &x, config.dt)
            };
            assert!(sum.is_finite());
            assert_eq!(allocations, 0, "the delay-estimating compensator (per_input {per_input}) allocated {allocations} times");
        }
        let mut c = Compensator::for_system(&unicycle, &config, NumericalPredictor::with_steps(1), &options).unwrap();
        c.estimate_delay(&DelayEstimateOptions { min_delay: 0.1, max_delay: 0.4, ..Default::default() }).unwrap();
        let (sum, allocations) = ticks(&mut c, &[0.01, 0.0, 0.1], config.dt);
        assert!(sum.is_finite());
        assert_eq!(allocations, 0, "the unicycle's delay-estimating compensator allocated {allocations} times");
    }
    // An adapting compensator: payload, a link's ten parameters and the dampings,
    // updated at every measurement (on time and late).
    {
        use nop_core::sim::AdaptationOptions;
        let config = SimConfig::default();
        let reference = Reference::from_config(&config, &model);
        let mut c =
            Compensator::new(&model, &config, Some(reference), NumericalPredictor::with_steps(1), &CompensatorOptions::default()).unwrap();
        let options = AdaptationOptions { links: vec!["link5".into()], damping: true, ..AdaptationOptions::default() };
        c.adapt(&options).unwrap();
        let x = [0.01, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0];
        c.measure(0.0, &x).unwrap();
        c.command(0.0).unwrap();
        c.measure(0.001, &x).unwrap();
        c.command(0.001).unwrap();
        let before = ALLOCATIONS.load(Ordering::SeqCst);
        let mut sum = 0.0;
        for k in 2..1000usize {
            let t = k as f64 * config.dt;
            if k % 40 == 0 {
                c.measure(t, &x).unwrap();
            }
            if k % 40 == 25 {
                c.measure(t - 0.01, &x).unwrap(); // 10 ms late
            }
            sum += c.command(t).unwrap()[0];
        }
        let after = ALLOCATIONS.load(Ordering::SeqCst);
        assert!(sum.is_finite());
        assert!(c.adaptation().unwrap().stats().updates > 40, "{:?}", c.adaptation().unwrap().stats());
        assert_eq!(after - before, 0, "the adapting compensator allocated {} times in 1000 ticks", after - before);
    }
    // The vectorised environment's steps, with Ẑ and a correction policy, and without a
    // compensator; across episodes, through the auto-resets (a 1 s episode is 500 or 1000
    // steps). On 1 thread everything runs here; on 2 this thread steps its share and hands the
    // other to the team's worker (whose own allocations the counter does not see).
    use nop_core::sim::{EnvOptions, Sampling, VecEnv};
    let model = std::sync::Arc::new(model);
    let config = SimConfig { duration: 1.0, torque_noise_std: 0.1, ..SimConfig::default() };
    let with_prediction = EnvOptions { residual: true, observe_prediction: true, action_repeat: 2, ..EnvOptions::default() };
    const ARMS: usize = 9;
    // Randomised delays: each episode's draw, the estimating compensator, the padded window.
    let randomised = EnvOptions { min_delay: 0.15, max_delay: 0.25, ..with_prediction.clone() };
    // Every arm measured on the same ticks, Ẑ at 20 ms steps: the predictions in lanes.
    let uniform = Sampling::Uniform { h: 0.02 };
    let coarse = SimConfig { predictor_step: 0.02, ..config.clone() };
    for (options, threads, config, sampling) in [
        (with_prediction.clone(), 1, &config, &Sampling::paper()),
        (EnvOptions::default(), 1, &config, &Sampling::paper()),
        (with_prediction.clone(), 2, &config, &Sampling::paper()),
        (EnvOptions::default(), 2, &config, &Sampling::paper()),
        (randomised, 2, &config, &Sampling::paper()),
        (with_prediction.clone(), 1, &coarse, &uniform),
        (with_prediction, 2, &config, &uniform),
    ] {
        let mut env = VecEnv::new(model.clone(), None, config, sampling, None, &options, ARMS, threads, 0).unwrap();
        let (d, n) = (env.obs_dim(), env.nv());
        let mut obs = vec![0.0; ARMS * d];
        let (mut r, mut te, mut tr) = ([0.0; ARMS], [false; ARMS], [false; ARMS]);
        let mut actions = vec![0.0; ARMS * n];
        env.reset(0, 0, &mut obs).unwrap();
        env.step(&actions, &mut obs, &mut r, &mut te, &mut tr).unwrap();
        let before = ALLOCATIONS.load(Ordering::SeqCst);
        let mut ended = 0;
        for k in 0..2200 {
            actions.iter_mut().enumerate().for_each(|(i, a)| *a = 0.01 * ((k + i) as f64).sin());
            env.step(&actions, &mut obs, &mut r, &mut te, &mut tr).unwrap();
            ended += te.iter().chain(&tr).filter(|f| **f).count();
        }
        let after = ALLOCATIONS.load(Ordering::SeqCst);
        assert!(ended >= 2 * ARMS, "{ended} episodes ended in 2200 steps ({options:?}, {threads} threads)");
        if options.observe_prediction && options.max_delay == 0.0 {
            let counts = env.flow_counts();
            assert!(counts.advances_in_lanes > 0, "{counts:?}");
            if !matches!(sampling, Sampling::Bounded { .. }) {
                assert!(counts.predictions_in_lanes > 0, "{counts:?}");
            }
        }
        assert_eq!(
            after - before,
            0,
            "the vectorised environment allocated {} times in 2200 steps ({options:?}, {threads} threads)",
            after - before
        );
    }
    // The native inference path: every shipped model's evaluation (as the predictors call it,
    // the f32 staging included), and the residual predictor's whole prediction (its coarse RK4
    // step plus the correction), allocate nothing once loaded. Needs no ONNX Runtime.
    {
        use nop_core::neural::{Inference, Operator, OperatorOptions};
        use nop_core::sim::{DelayLine, Dynamics, Predictor, ResidualPredictor};
        let models = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("../../python/nop/models");
        let options = |stem: &str| OperatorOptions {
            inference: Some(Inference::Native),
            ..OperatorOptions::new(models.join(format!("{stem}.onnx")))
        };
        for stem in ["xarm6_residual", "xarm6_case2", "xarm6_case1", "xarm6_case2_envelope", "xarm6_case1_envelope"] {
            let mut op = Operator::load(&options(stem)).unwrap();
            let c = op.card.clone();
            let (m, h, e) = (vec![0.01; c.state_dim], vec![0.5; c.delay_steps * c.input_dim], vec![0.02; c.extra_len()]);
            let mut out = vec![0.0; if c.case == 1 { c.horizon_points * c.state_dim } else { c.state_dim }];
            op.evaluate(&m, &h, &e, &mut out).unwrap();
            let before = ALLOCATIONS.load(Ordering::SeqCst);
            for _ in 0..20 {
                op.evaluate(&m, &h, &e, &mut out).unwrap();
            }
            let allocations = ALLOCATIONS.load(Ordering::SeqCst) - before;
            assert!(out.iter().all(|v| v.is_finite()));
            assert_eq!(allocations, 0, "{stem} on the native path allocated {allocations} times in 20 evaluations");
        }
        // A fleet's batched call: 64 rows at once, after one call of that size.
        let mut op = Operator::load(&options("xarm6_residual")).unwrap();
        let (m, h, e) = (vec![0.01; 64 * 12], vec![0.5; 64 * 200 * 6], vec![0.02; 64 * 12]);
        let mut out = vec![0.0; 64 * 12];
        op.evaluate_rows(64, &m, &h, &e, &mut out).unwrap();
        let before = ALLOCATIONS.load(Ordering::SeqCst);
        for _ in 0..10 {
            op.evaluate_rows(64, &m, &h, &e, &mut out).unwrap();
        }
        let allocations = ALLOCATIONS.load(Ordering::SeqCst) - before;
        assert_eq!(allocations, 0, "the native residual's 64-row call allocated {allocations} times in 10 calls");
        let config = SimConfig::default();
        let mut residual = ResidualPredictor::new(Operator::load(&options("xarm6_residual")).unwrap()).unwrap();
        Predictor::<nop_core::Model>::prepare(&mut residual, &model, &config, None).unwrap();
        let mut dynamics = Dynamics::new(&model, config.dt);
        let line = DelayLine::new(config.delay_steps(), &[1.0, -2.0, 0.5, 0.1, 0.0, 0.2]);
        let (x, mut z) = ([0.01; 12], [0.0; 12]);
        residual.predict(&mut dynamics, &x, &line, 0.0, &mut z).unwrap();
        let before = ALLOCATIONS.load(Ordering::SeqCst);
        for k in 0..50 {
            residual.predict(&mut dynamics, &x, &line, k as f64 * 0.05, &mut z).unwrap();
        }
        let allocations = ALLOCATIONS.load(Ordering::SeqCst) - before;
        assert!(z.iter().all(|v| v.is_finite()));
        assert_eq!(allocations, 0, "the native residual predictor allocated {allocations} times in 50 predictions");
    }
    let after = ALLOCATIONS.load(Ordering::SeqCst);
    // The counter works: an allocation is seen.
    let v = std::hint::black_box(vec![1u8; 16]);
    assert!(ALLOCATIONS.load(Ordering::SeqCst) > after, "{}", v.len());
}
