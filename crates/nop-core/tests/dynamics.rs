//! Dynamics algorithms tested against each other and against physics.

mod common;

use nalgebra::DMatrix;
use nop_core::robot::bundled;
use nop_core::{aba, crba, gravity, kinetic_energy, nonlinear_effects, potential_energy, rnea, Data, Model};

fn models() -> Vec<(String, Model)> {
    let mut out = vec![("xarm6".to_string(), bundled::xarm6())];
    for seed in 0..12 {
        let m = Model::from_urdf_str(&common::random_urdf(seed, 9)).unwrap();
        if m.nv() > 0 {
            out.push((format!("random tree {seed}"), m));
        }
    }
    out
}

fn max_abs_diff(a: &[f64], b: &[f64]) -> f64 {
    a.iter().zip(b).map(|(x, y)| (x - y).abs()).fold(0.0, f64::max)
}

#[test]
fn aba_inverts_rnea() {
    for (name, model) in models() {
        let mut data = Data::new(&model);
        let mut r = common::rng(1);
        for _ in 0..50 {
            let n = model.nv();
            let (q, v, a) = (common::uniform(&mut r, n, 3.0), common::uniform(&mut r, n, 2.0), common::uniform(&mut r, n, 5.0));
            let tau = rnea(&model, &mut data, &q, &v, &a).unwrap().to_vec();
            let a2 = aba(&model, &mut data, &q, &v, &tau).unwrap().to_vec();
            let err = max_abs_diff(&a, &a2);
            assert!(err < 1e-9, "{name}: |aba(rnea(a)) - a| = {err:e}");
        }
    }
}

#[test]
fn mass_matrix_and_nonlinear_effects_rebuild_rnea() {
    for (name, model) in models() {
        let n = model.nv();
        let mut data = Data::new(&model);
        let mut r = common::rng(2);
        for _ in 0..50 {
            let (q, v, a) = (common::uniform(&mut r, n, 3.0), common::uniform(&mut r, n, 2.0), common::uniform(&mut r, n, 5.0));
            let tau = rnea(&model, &mut data, &q, &v, &a).unwrap().to_vec();
            let m = DMatrix::from_row_slice(n, n, crba(&model, &mut data, &q).unwrap());
            let h = nonlinear_effects(&model, &mut data, &q, &v).unwrap().to_vec();
            let rebuilt: Vec<f64> = (0..n).map(|i| (0..n).map(|j| m[(i, j)] * a[j]).sum::<f64>() + h[i]).collect();
            let err = max_abs_diff(&tau, &rebuilt);
            assert!(err < 1e-9 * (1.0 + tau.iter().map(|t| t.abs()).fold(0.0, f64::max)), "{name}: |M a + h - rnea| = {err:e}");
            // gravity = rnea at rest.
            let g = gravity(&model, &mut data, &q).unwrap().to_vec();
            let zero = vec![0.0; n];
            let g2 = rnea(&model, &mut data, &q, &zero, &zero).unwrap().to_vec();
            assert!(max_abs_diff(&g, &g2) < 1e-12, "{name}: gravity != rnea(q, 0, 0)");
        }
    }
}

#[test]
fn mass_matrix_is_symmetric_positive_definite_and_its_columns_come_from_rnea() {
    for (name, model) in models() {
        let n = model.nv();
        let mut data = Data::new(&model);
        let mut r = common::rng(3);
        let zero = vec![0.0; n];
        for _ in 0..30 {
            let q = common::uniform(&mut r, n, 3.0);
            let m = DMatrix::from_row_slice(n, n, crba(&model, &mut data, &q).unwrap());
            assert!((&m - m.transpose()).amax() == 0.0, "{name}: M not symmetric");
            let eig = m.clone().symmetric_eigen();
            assert!(eig.eigenvalues.min() > 0.0, "{name}: M not positive definite: {}", eig.eigenvalues);
            let g = gravity(&model, &mut data, &q).unwrap().to_vec();
            for j in 0..n {
                let mut e = zero.clone();
                e[j] = 1.0;
                let col = rnea(&model, &mut data, &q, &zero, &e).unwrap().to_vec();
                for i in 0..n {
                    let diff = (col[i] - g[i] - m[(i, j)]).abs();
                    assert!(diff < 1e-10, "{name}: M[{i},{j}] = {} but rnea column gives {}", m[(i, j)], col[i] - g[i]);
                }
            }
        }
    }
}

#[test]
fn kinetic_energy_is_half_v_m_v() {
    for (name, model) in models() {
        let n = model.nv();
        let mut data = Data::new(&model);
        let mut r = common::rng(4);
        for _ in 0..30 {
            let (q, v) = (common::uniform(&mut r, n, 3.0), common::uniform(&mut r, n, 2.0));
            let t = kinetic_energy(&model, &mut data, &q, &v).unwrap();
            let m = DMatrix::from_row_slice(n, n, crba(&model, &mut data, &q).unwrap());
            let vv = nalgebra::DVector::from_column_slice(&v);
            let t2 = 0.5 * vv.dot(&(&m * &vv));
            assert!((t - t2).abs() < 1e-10 * (1.0 + t.abs()), "{name}: T = {t} but ½vᵀMv = {t2}");
            assert!(t > 0.0);
        }
    }
}

/// Lagrange's equations by finite differences: τ = d/dt(∂L/∂q̇) − ∂L/∂q with
/// L = ½ q̇ᵀ M(q) q̇ − V(q), so τ = M q̈ + Ṁ q̇ − ∂T/∂q + ∂V/∂q.
#[test]
fn rnea_satisfies_lagrange_equations() {
    for (name, model) in models() {
        let n = model.nv();
        let mut data = Data::new(&model);
        let mut r = common::rng(5);
        let eps = 1e-6;
        for _ in 0..10 {
            let (q, v, a) = (common::uniform(&mut r, n, 3.0), common::uniform(&mut r, n, 2.0), common::uniform(&mut r, n, 5.0));
            let tau = rnea(&model, &mut data, &q, &v, &a).unwrap().to_vec();
            let shifted = |dir: &[f64], s: f64| -> Vec<f64> { q.iter().zip(dir).map(|(x, d)| x + s * d).collect() };
            let m = DMatrix::from_row_slice(n, n, crba(&model, &mut data, &q).unwrap());
            let mp = DMatrix::from_row_slice(n, n, crba(&model, &mut data, &shifted(&v, eps)).unwrap());
            let mm = DMatrix::from_row_slice(n, n, crba(&model, &mut data, &shifted(&v, -eps)).unwrap());
            let mdot = (mp - mm) / (2.0 * eps);
            let (va, aa) = (nalgebra::DVector::from_column_slice(&v), nalgebra::DVector::from_column_slice(&a));
            let mut expected = &m * &aa + &mdot * &va;
            for k in 0..n {
                let mut e = vec![0.0; n];
                e[k] = 1.0;
                let (qp, qm) = (shifted(&e, eps), shifted(&e, -eps));
                let dt = (kinetic_energy(&model, &mut data, &qp, &v).unwrap() - kinetic_energy(&model, &mut data, &qm, &v).unwrap())
                    / (2.0 * eps);
                let dv =
                    (potential_energy(&model, &mut data, &qp).unwrap() - potential_energy(&model, &mut data, &qm).unwrap()) / (2.0 * eps);
                expected[k] += -dt + dv;
            }
            let err = max_abs_diff(&tau, expected.as_slice());
            assert!(err < 1e-5 * (1.0 + tau.iter().map(|t| t.abs()).fold(0.0, f64::max)), "{name}: Lagrange residual {err:e}");
        }
    }
}

#[test]
fn repeated_calls_on_one_data_are_bit_identical() {
    let model = bundled::xarm6();
    let mut data = Data::new(&model);
    let mut r = common::rng(6);
    let (q, v, a) = (common::uniform(&mut r, 6, 3.0), common::uniform(&mut r, 6, 2.0), common::uniform(&mut r, 6, 5.0));
    let first = (
        rnea(&model, &mut data, &q, &v, &a).unwrap().to_vec(),
        aba(&model, &mut data, &q, &v, &a).unwrap().to_vec(),
        crba(&model, &mut data, &q).unwrap().to_vec(),
    );
    for _ in 0..5 {
        // Disturb the workspace with another state in between.
        let other = common::uniform(&mut r, 6, 3.0);
        aba(&model, &mut data, &other, &other, &other).unwrap();
        assert_eq!(rnea(&model, &mut data, &q, &v, &a).unwrap(), &first.0[..]);
        assert_eq!(aba(&model, &mut data, &q, &v, &a).unwrap(), &first.1[..]);
        assert_eq!(crba(&model, &mut data, &q).unwrap(), &first.2[..]);
    }
}

#[test]
fn wrong_lengths_are_shape_errors() {
    let model = bundled::xarm6();
    let mut data = Data::new(&model);
    let (ok, short) = (vec![0.0; 6], vec![0.0; 5]);
    let e = rnea(&model, &mut data, &ok, &short, &ok).unwrap_err();
    assert_eq!(e, nop_core::NopError::Shape { what: "v".into(), expected: 6, got: 5 });
    assert!(aba(&model, &mut data, &ok, &ok, &short).unwrap_err().to_string().contains("tau has length 5, expected 6"));
    assert!(crba(&model, &mut data, &short).is_err());
}

#[test]
fn xarm6_is_a_six_joint_chain_with_the_published_limits() {
    let m = bundled::xarm6();
    assert_eq!(m.nv(), 6);
    assert_eq!(m.joint_names, ["joint1", "joint2", "joint3", "joint4", "joint5", "joint6"]);
    assert_eq!(m.parent, [usize::MAX, 0, 1, 2, 3, 4]);
    assert_eq!(m.effort_limits, [50.0, 50.0, 32.0, 32.0, 32.0, 20.0]);
}
