//! The joint-torque regressor against RNEA (Y θ = τ), on the xArm6 and on
//! random trees; the inertial parameters in and out of a model; physical
//! consistency. (Pinocchio's computeJointTorqueRegressor: tests/test_regressor.py.)

mod common;

use nop_core::dynamics::regressor::pseudo_inertia_min_eigenvalue;
use nop_core::robot::bundled;
use nop_core::{joint_torque_regressor, rnea, Data, Model, NopError};

fn y_theta(model: &Model, q: &[f64], v: &[f64], a: &[f64]) -> (Vec<f64>, Vec<f64>) {
    let mut data = Data::new(model);
    let theta = model.inertial_parameters();
    let y = joint_torque_regressor(model, &mut data, q, v, a).unwrap().to_vec();
    let cols = theta.len();
    let tau_y: Vec<f64> = (0..model.nv()).map(|i| (0..cols).map(|c| y[i * cols + c] * theta[c]).sum()).collect();
    let tau = rnea(model, &mut data, q, v, a).unwrap().to_vec();
    (tau_y, tau)
}

fn close(a: &[f64], b: &[f64], tol: f64) -> bool {
    a.iter().zip(b).all(|(x, y)| (x - y).abs() <= tol * (1.0 + y.abs()))
}

#[test]
fn y_theta_is_rnea_on_the_xarm6_and_random_trees() {
    let mut rng = common::rng(7);
    let mut models = vec![bundled::xarm6()];
    for seed in 0..12 {
        models.push(Model::from_urdf_str(&common::random_urdf(seed, 7)).unwrap());
    }
    for model in &models {
        let n = model.nv();
        for _ in 0..5 {
            let (q, v, a) = (common::uniform(&mut rng, n, 3.0), common::uniform(&mut rng, n, 3.0), common::uniform(&mut rng, n, 5.0));
            let (tau_y, tau) = y_theta(model, &q, &v, &a);
            assert!(close(&tau_y, &tau, 1e-10), "{}: Yθ {tau_y:?} vs rnea {tau:?}", model.name);
        }
    }
}

#[test]
fn parameters_round_trip_and_a_payload_changes_the_last_body_only() {
    let model = bundled::xarm6();
    let theta = model.inertial_parameters();
    assert_eq!(theta.len(), 60);
    let back = model.with_inertial_parameters(&theta, false).unwrap();
    let again = back.inertial_parameters();
    assert!(close(&again, &theta, 1e-12), "{again:?}");
    let payload = model.with_payload(1.0, [0.0, 0.0, 0.05], [[0.0; 3]; 3], None).unwrap().inertial_parameters();
    for (i, (p, t)) in payload.iter().zip(&theta).enumerate() {
        if i < 50 {
            assert_eq!(p, t, "parameter {i} of a body without the payload");
        }
    }
    // The payload's mass and first moment enter linearly: +1 kg, +1 kg × 5 cm on the link's z.
    assert!((payload[50] - theta[50] - 1.0).abs() < 1e-12);
    assert!((payload[53] - theta[53] - 0.05).abs() < 1e-12);
    // The model built from θ + Δθ has the payload's dynamics.
    let mut rng = common::rng(3);
    let with = model.with_payload(1.0, [0.0, 0.0, 0.05], [[0.0; 3]; 3], None).unwrap();
    let from_theta = model.with_inertial_parameters(&payload, false).unwrap();
    let (q, v, a) = (common::uniform(&mut rng, 6, 2.0), common::uniform(&mut rng, 6, 2.0), common::uniform(&mut rng, 6, 2.0));
    let (mut d1, mut d2) = (Data::new(&with), Data::new(&from_theta));
    assert!(close(rnea(&with, &mut d1, &q, &v, &a).unwrap(), rnea(&from_theta, &mut d2, &q, &v, &a).unwrap(), 1e-12));
}

#[test]
fn a_non_physical_estimate_is_refused() {
    let model = bundled::xarm6();
    let theta = model.inertial_parameters();
    // The xArm6's link2 and link3 violate the triangle inequality (MuJoCo refuses them): their
    // pseudo-inertias are not positive definite (−(A + B − C)/2 = −1.0e-4 and −4.9e-4 kg·m²);
    // the other links are physical.
    let eig: Vec<f64> = theta.chunks(10).map(pseudo_inertia_min_eigenvalue).collect();
    assert!(eig[1] < -5e-5 && eig[2] < -1e-4, "{eig:?}");
    assert!([0, 3, 4, 5].iter().all(|&i| eig[i] > 0.0), "{eig:?}");
    let e = model.with_inertial_parameters(&theta, true).unwrap_err();
    assert!(matches!(e, NopError::Config { ref field, ref expected, .. } if field == "theta[10..20]" && expected.contains("link2")), "{e}");
    let accepted = model.with_inertial_parameters(&theta, false).unwrap();
    assert_eq!(accepted.warnings.iter().filter(|w| w.contains("not a physical rigid body")).count(), 2, "{:?}", accepted.warnings);
    let mut negative = theta.clone();
    negative[50] = -1.0;
    let e = model.with_inertial_parameters(&negative, false).unwrap_err();
    assert!(matches!(e, NopError::Config { ref field, ref expected, .. } if field == "theta[50]" && expected.contains("link6")), "{e}");
    let mut nan = theta.clone();
    nan[3] = f64::NAN;
    assert!(matches!(model.with_inertial_parameters(&nan, false), Err(NopError::Config { ref field, .. }) if field == "theta[3]"));
    assert!(matches!(model.with_inertial_parameters(&theta[..59], false), Err(NopError::Shape { .. })));
    // A point mass far from the origin but with no rotational inertia at all is not a body either.
    let mut point = theta.clone();
    point[54..60].copy_from_slice(&[0.0; 6]);
    let flagged = model.with_inertial_parameters(&point, false).unwrap();
    assert!(flagged.warnings.iter().any(|w| w.contains("link6")), "{:?}", flagged.warnings);
}
