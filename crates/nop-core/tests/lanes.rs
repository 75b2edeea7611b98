//! The batched dynamics (four robots of one model in `Lanes`) against the
//! one-robot ones: lane j is bit-identical to robot j, for ABA and the RK4
//! plant step (and the steps Ẑ is flowed with), on the xArm6, random trees (prismatic joints, branches) and a
//! plant with joint friction; bad input is a typed error.

mod common;

use nop_core::math::lanes::{Lanes, LANES};
use nop_core::robot::bundled;
use nop_core::sim::integrator::ModelRef;
use nop_core::sim::{Dynamics, DynamicsLanes};
use nop_core::{aba, aba_lanes, Data, Model, NopError};

fn models() -> Vec<(String, Model)> {
    let xarm = bundled::xarm6();
    let n = xarm.nv();
    let friction = xarm.with_joint_friction(&vec![0.4; n], &vec![0.3; n], 0.05).unwrap();
    let mut out = vec![("xarm6".to_string(), xarm), ("xarm6 with joint friction".to_string(), friction)];
    for seed in 0..8 {
        let m = Model::from_urdf_str(&common::random_urdf(seed, 9)).unwrap();
        if m.nv() > 0 {
            out.push((format!("random tree {seed}"), m));
        }
    }
    out
}

/// Four robots' vectors (each of length n) as n lanes.
fn to_lanes(robots: &[Vec<f64>]) -> Vec<Lanes> {
    (0..robots[0].len()).map(|i| Lanes(std::array::from_fn(|j| robots[j][i]))).collect()
}

fn lane(values: &[Lanes], j: usize) -> Vec<f64> {
    values.iter().map(|l| l.0[j]).collect()
}

fn bits(x: &[f64]) -> Vec<u64> {
    x.iter().map(|v| v.to_bits()).collect()
}

#[test]
fn aba_lanes_is_aba_lane_by_lane_bit_for_bit() {
    for (name, model) in models() {
        let n = model.nv();
        let (mut data, mut lanes) = (Data::new(&model), Data::<Lanes>::lanes(&model).unwrap());
        let mut r = common::rng(3);
        for _ in 0..20 {
            let draw = |r: &mut _, scale| (0..LANES).map(|_| common::uniform(r, n, scale)).collect::<Vec<_>>();
            let (q, v, tau) = (draw(&mut r, 3.0), draw(&mut r, 2.0), draw(&mut r, 5.0));
            let batched = aba_lanes(&model, &mut lanes, &to_lanes(&q), &to_lanes(&v), &to_lanes(&tau)).unwrap().to_vec();
            for j in 0..LANES {
                let one = aba(&model, &mut data, &q[j], &v[j], &tau[j]).unwrap();
                assert_eq!(bits(&lane(&batched, j)), bits(one), "{name}: lane {j}");
            }
        }
    }
}

#[test]
fn the_batched_rk4_step_is_the_plants_step_bit_for_bit() {
    for (name, model) in models() {
        let n = model.nv();
        // A plant with joint friction needs its stable sub-step.
        let dt = 0.001 / model.stable_substeps(0.001).unwrap() as f64;
        let mut one = Dynamics::new(&model, dt);
        let mut batched = DynamicsLanes::new(ModelRef::Borrowed(&model), dt).unwrap();
        let mut r = common::rng(5);
        let mut x: Vec<Vec<f64>> =
            (0..LANES).map(|_| [common::uniform(&mut r, n, 1.0), common::uniform(&mut r, n, 0.5)].concat()).collect();
        let mut xl = to_lanes(&x);
        // 200 steps, a new torque each: the trajectories stay equal bit for bit.
        for _ in 0..200 {
            let tau: Vec<Vec<f64>> = (0..LANES).map(|_| common::uniform(&mut r, n, 2.0)).collect();
            batched.rk4_step(&mut xl, &to_lanes(&tau)).unwrap();
            for (xj, tj) in x.iter_mut().zip(&tau) {
                one.rk4_step(xj, tj);
            }
        }
        for (j, xj) in x.iter().enumerate() {
            assert!(xj.iter().all(|v| v.is_finite()), "{name}: finite");
            assert_eq!(bits(&lane(&xl, j)), bits(xj), "{name}: lane {j}");
        }
    }
}

#[test]
fn the_batched_staged_and_substepped_steps_are_the_predictors_steps_bit_for_bit() {
    // The steps Ẑ is flowed with in the vector env's lanes: a coarse step of 20 dt with an input
    // per stage (the numerical predictor's), and the held-input step of a flow with sub-steps
    // (a model with joint friction), against Dynamics' own.
    for (name, model) in models() {
        let n = model.nv();
        let substeps = model.stable_substeps(0.001).unwrap();
        let mut one = Dynamics::new(&model, 0.001);
        one.substeps = substeps;
        let mut batched = DynamicsLanes::new(ModelRef::Borrowed(&model), 0.001).unwrap();
        let mut r = common::rng(7);
        let mut x: Vec<Vec<f64>> =
            (0..LANES).map(|_| [common::uniform(&mut r, n, 1.0), common::uniform(&mut r, n, 0.5)].concat()).collect();
        let mut xl = to_lanes(&x);
        for k in 0..60 {
            let draw = |r: &mut _| (0..LANES).map(|_| common::uniform(r, n, 2.0)).collect::<Vec<_>>();
            let (a, b, c) = (draw(&mut r), draw(&mut r), draw(&mut r));
            if k % 3 == 0 && !model.apply_joint_friction {
                batched.rk4_step_staged(&mut xl, 0.02, &to_lanes(&a), &to_lanes(&b), &to_lanes(&c)).unwrap();
                for j in 0..LANES {
                    one.rk4_step_staged(&mut x[j], 0.02, &a[j], &b[j], &c[j]);
                }
            } else {
                batched.rk4_step_substeps(&mut xl, &to_lanes(&a), substeps).unwrap();
                for j in 0..LANES {
                    one.rk4_step(&mut x[j], &a[j]);
                }
            }
        }
        for (j, xj) in x.iter().enumerate() {
            assert!(xj.iter().all(|v| v.is_finite()), "{name}: finite");
            assert_eq!(bits(&lane(&xl, j)), bits(xj), "{name}: lane {j}");
        }
    }
}

#[test]
fn bad_input_is_a_typed_error() {
    let model = bundled::xarm6();
    let mut lanes = Data::<Lanes>::lanes(&model).unwrap();
    let z = vec![Lanes::default(); 6];
    let short = vec![Lanes::default(); 5];
    assert!(matches!(aba_lanes(&model, &mut lanes, &short, &z, &z), Err(NopError::Shape { .. })));
    let mut batched = DynamicsLanes::new(ModelRef::Borrowed(&model), 0.001).unwrap();
    let mut x = vec![Lanes::default(); 11];
    assert!(matches!(batched.rk4_step(&mut x, &z), Err(NopError::Shape { .. })));
    assert!(matches!(batched.rk4_step_staged(&mut x, 0.02, &z, &z, &z), Err(NopError::Shape { .. })));
    let mut x = vec![Lanes::default(); 12];
    assert!(matches!(batched.rk4_step_staged(&mut x, 0.02, &z, &short, &z), Err(NopError::Shape { .. })));
    assert!(matches!(batched.rk4_step_substeps(&mut x, &short, 2), Err(NopError::Shape { .. })));
    let mimic = Model::from_urdf_str(&common::xarm6_with_gripper("<mimic joint=\"finger1\" multiplier=\"1\"/>")).unwrap();
    assert!(mimic.has_mimic());
    assert!(matches!(Data::<Lanes>::lanes(&mimic), Err(NopError::Config { .. })));
    assert!(matches!(DynamicsLanes::new(ModelRef::Borrowed(&mimic), 0.001), Err(NopError::Config { .. })));
}
