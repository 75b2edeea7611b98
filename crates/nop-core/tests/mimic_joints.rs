//! Mimic joints (URDF `<mimic>`, as Pinocchio's `buildModelFromUrdf(path, mimic=True)`): a
//! mimic joint is no coordinate, its position multiplier · q_master + offset. The reduced
//! model's invariants, the tree it reduces (τ_r = Gᵀ τ, M_r = Gᵀ M G, computed here by hand
//! from the description without its `<mimic>`), the welded equivalent of a multiplier of 1,
//! the hash, the interplay with locks and the typed errors. (The cross-check against
//! Pinocchio is tests/test_mimic_joints.py.)

mod common;

use common::xarm6_with_gripper;
use nop_core::{aba, crba, gravity, joint_torque_regressor, kinetic_energy, nonlinear_effects, rnea, Data, Model, NopError};

const MIMIC: &str = r#"<mimic joint="finger1" multiplier="0.8" offset="0.005"/>"#;

fn close(got: &[f64], want: &[f64], tol: f64, what: &str) {
    assert_eq!(got.len(), want.len(), "{what}");
    let scale = 1.0 + want.iter().fold(0.0_f64, |m, x| m.max(x.abs()));
    for (g, w) in got.iter().zip(want) {
        assert!((g - w).abs() <= tol * scale, "{what}: {got:?} vs {want:?}");
    }
}

fn states(n: usize, seed: u64) -> Vec<[Vec<f64>; 3]> {
    let mut r = common::rng(seed);
    (0..4).map(|_| [common::uniform(&mut r, n, 1.0), common::uniform(&mut r, n, 1.0), common::uniform(&mut r, n, 2.0)]).collect()
}

#[test]
fn a_mimic_joint_is_no_coordinate_and_is_recorded() {
    let m = Model::from_urdf_str(&xarm6_with_gripper(MIMIC)).unwrap();
    assert_eq!((m.nv(), m.nq(), m.nb()), (7, 7, 8));
    assert!(m.has_mimic());
    assert_eq!(m.joint_names.last().unwrap(), "finger1");
    assert!(!m.joint_names.contains(&"finger2".to_string()));
    assert_eq!(m.link_names.len(), 8, "finger2's body stays");
    assert_eq!(m.lower_limits.len(), 7);
    let r = &m.mimic_joints[0];
    assert_eq!((r.name.as_str(), r.joint.as_str(), r.multiplier, r.offset), ("finger2", "finger1", 0.8, 0.005));
    // The URDF defaults: multiplier 1, offset 0.
    let d = Model::from_urdf_str(&xarm6_with_gripper(r#"<mimic joint="finger1"/>"#)).unwrap();
    assert_eq!((d.mimic_joints[0].multiplier, d.mimic_joints[0].offset), (1.0, 0.0));
    // Without mimic joints nothing changes.
    assert!(!nop_core::robot::bundled::xarm6().has_mimic());
}

#[test]
fn aba_inverts_rnea_and_crba_matches_rnea_and_the_energy() {
    let m = Model::from_urdf_str(&xarm6_with_gripper(MIMIC)).unwrap();
    let mut d = Data::new(&m);
    let n = m.nv();
    for [q, v, a] in states(n, 1) {
        let tau = rnea(&m, &mut d, &q, &v, &a).unwrap().to_vec();
        close(aba(&m, &mut d, &q, &v, &tau).unwrap(), &a, 1e-9, "aba(rnea)");
        let mass = crba(&m, &mut d, &q).unwrap().to_vec();
        let bias = nonlinear_effects(&m, &mut d, &q, &v).unwrap().to_vec();
        close(&bias, rnea(&m, &mut d, &q, &v, &vec![0.0; n]).unwrap(), 1e-12, "nle");
        let g = gravity(&m, &mut d, &q).unwrap().to_vec();
        close(&g, rnea(&m, &mut d, &q, &vec![0.0; n], &vec![0.0; n]).unwrap(), 1e-12, "gravity");
        for j in 0..n {
            let mut e = vec![0.0; n];
            e[j] = 1.0;
            let column: Vec<f64> = rnea(&m, &mut d, &q, &vec![0.0; n], &e).unwrap().iter().zip(&g).map(|(t, g)| t - g).collect();
            close(&column, &(0..n).map(|i| mass[i * n + j]).collect::<Vec<_>>(), 1e-9, "crba column");
        }
        for i in 0..n {
            for j in 0..n {
                assert_eq!(mass[i * n + j], mass[j * n + i], "exactly symmetric");
            }
        }
        let half_vmv: f64 = 0.5 * (0..n).map(|i| (0..n).map(|j| v[i] * mass[i * n + j] * v[j]).sum::<f64>()).sum::<f64>();
        let t = kinetic_energy(&m, &mut d, &q, &v).unwrap();
        assert!((t - half_vmv).abs() < 1e-9 * (1.0 + t.abs()), "{t} vs {half_vmv}");
        // The regressor reduces too: Y_r θ = τ_r.
        let theta = m.inertial_parameters();
        assert_eq!(theta.len(), 10 * m.nb());
        let y = joint_torque_regressor(&m, &mut d, &q, &v, &a).unwrap().to_vec();
        let cols = theta.len();
        let y_theta: Vec<f64> = (0..n).map(|i| (0..cols).map(|k| y[i * cols + k] * theta[k]).sum()).collect();
        close(&y_theta, &tau, 1e-9, "regressor");
    }
}

/// G (nb × nv) and o of the gripper: bodies 0..7 are coordinates 0..7, body 7 (finger2) is 0.8 q6 + 0.005.
fn expand(q: &[f64], offset: bool) -> Vec<f64> {
    let mut full = q.to_vec();
    full.push(0.8 * q[6] + if offset { 0.005 } else { 0.0 });
    full
}

#[test]
fn the_reduced_model_is_the_tree_with_the_constraint_applied() {
    let m = Model::from_urdf_str(&xarm6_with_gripper(MIMIC)).unwrap();
    let tree = Model::from_urdf_str(&xarm6_with_gripper("")).unwrap();
    assert_eq!((tree.nv(), tree.nb()), (8, 8));
    let (mut d, mut dt) = (Data::new(&m), Data::new(&tree));
    let reduce = |full: &[f64]| {
        let mut r = full[..7].to_vec();
        r[6] += 0.8 * full[7];
        r
    };
    for [q, v, a] in states(7, 2) {
        let tau = rnea(&tree, &mut dt, &expand(&q, true), &expand(&v, false), &expand(&a, false)).unwrap().to_vec();
        close(rnea(&m, &mut d, &q, &v, &a).unwrap(), &reduce(&tau), 1e-12, "τ_r = Gᵀ τ");
        let full = crba(&tree, &mut dt, &expand(&q, true)).unwrap().to_vec();
        let rows: Vec<Vec<f64>> = (0..8).map(|i| reduce(&full[i * 8..(i + 1) * 8])).collect();
        let want: Vec<f64> = (0..7).flat_map(|j| reduce(&rows.iter().map(|r| r[j]).collect::<Vec<_>>())).collect();
        // want is (Gᵀ M G)ᵀ = Gᵀ M G: symmetric.
        close(crba(&m, &mut d, &q).unwrap(), &want, 1e-12, "M_r = Gᵀ M G");
    }
    assert_ne!(m.dynamics_hash(), tree.dynamics_hash());
}

#[test]
fn a_multiplier_of_one_is_the_links_welded() {
    // Two fingers on one axis at one origin: finger2 following finger1 (multiplier 1) is its link
    // welded to finger1's; with an offset, welded that far along the axis.
    let inertial = |m: f64, z: f64| {
        format!("<inertial><origin xyz=\"0.01 0 {z}\"/><mass value=\"{m}\"/><inertia ixx=\"2e-4\" ixy=\"1e-6\" ixz=\"0\" iyy=\"3e-4\" iyz=\"0\" izz=\"1e-4\"/></inertial>")
    };
    let arm = "<link name=\"base\"/><link name=\"arm\">".to_string()
        + &inertial(1.0, 0.1)
        + "</link><joint name=\"shoulder\" type=\"revolute\"><parent link=\"base\"/><child link=\"arm\"/><axis xyz=\"0 1 0\"/>\
           <limit lower=\"-2\" upper=\"2\" effort=\"10\" velocity=\"1\"/></joint>";
    let slide = |name: &str, child: &str, extra: &str| {
        format!(
            "<joint name=\"{name}\" type=\"prismatic\"><parent link=\"arm\"/><child link=\"{child}\"/><origin xyz=\"0 0 0.3\" rpy=\"0 0.2 0\"/>\
             <axis xyz=\"1 0 0\"/><limit lower=\"-1\" upper=\"1\" effort=\"10\" velocity=\"1\"/>{extra}</joint>"
        )
    };
    for offset in [0.0, 0.03] {
        let links = format!("<link name=\"a\">{}</link><link name=\"b\">{}</link>", inertial(0.4, 0.02), inertial(0.7, -0.05));
        let mimic = format!(
            "<robot name=\"r\">{arm}{links}{}{}</robot>",
            slide("s1", "a", ""),
            slide("s2", "b", &format!("<mimic joint=\"s1\" multiplier=\"1\" offset=\"{offset}\"/>"))
        );
        let welded = format!(
            "<robot name=\"r\">{arm}{links}{}<joint name=\"weld\" type=\"fixed\"><parent link=\"a\"/><child link=\"b\"/><origin xyz=\"{offset} 0 0\"/></joint></robot>",
            slide("s1", "a", "")
        );
        let (m, w) = (Model::from_urdf_str(&mimic).unwrap(), Model::from_urdf_str(&welded).unwrap());
        assert_eq!((m.nv(), m.nb(), w.nv(), w.nb()), (2, 3, 2, 2));
        let (mut dm, mut dw) = (Data::new(&m), Data::new(&w));
        for [q, v, a] in states(2, 3) {
            close(rnea(&m, &mut dm, &q, &v, &a).unwrap(), rnea(&w, &mut dw, &q, &v, &a).unwrap(), 1e-12, "rnea");
            close(crba(&m, &mut dm, &q).unwrap(), crba(&w, &mut dw, &q).unwrap(), 1e-12, "crba");
            close(aba(&m, &mut dm, &q, &v, &a).unwrap(), aba(&w, &mut dw, &q, &v, &a).unwrap(), 1e-10, "aba");
        }
    }
}

#[test]
fn the_mimic_relation_enters_the_hash() {
    let hash = |extra: &str| Model::from_urdf_str(&xarm6_with_gripper(extra)).unwrap().dynamics_hash();
    let base = hash(MIMIC);
    assert_eq!(base, hash(MIMIC), "deterministic");
    assert_ne!(base, hash(r#"<mimic joint="finger1" multiplier="0.7" offset="0.005"/>"#));
    assert_ne!(base, hash(r#"<mimic joint="finger1" multiplier="0.8" offset="0"/>"#));
    assert_ne!(base, hash(""));
}

fn urdf_error(extra: &str, text: Option<String>) -> String {
    match Model::from_urdf_str(&text.unwrap_or_else(|| xarm6_with_gripper(extra))) {
        Err(NopError::Urdf { message, .. }) => message,
        other => panic!("expected a URDF error for {extra:?}, got {other:?}"),
    }
}

#[test]
fn bad_mimic_joints_are_urdf_errors_naming_the_joint() {
    let m = urdf_error(r#"<mimic joint="finger9"/>"#, None);
    assert!(m.contains("joint 'finger2' mimics joint 'finger9', which does not exist"), "{m}");
    let m = urdf_error(r#"<mimic joint="finger2"/>"#, None);
    assert!(m.contains("'finger2'") && m.contains("cannot mimic itself"), "{m}");
    for (value, what) in [("0", "multiplier 0"), ("inf", "multiplier inf"), ("NaN", "multiplier NaN")] {
        let m = urdf_error(&format!(r#"<mimic joint="finger1" multiplier="{value}"/>"#), None);
        assert!(m.contains("'finger2'") && m.contains(what) && m.contains("finite, non-zero"), "{m}");
    }
    let m = urdf_error(r#"<mimic joint="finger1" offset="-inf"/>"#, None);
    assert!(m.contains("'finger2'") && m.contains("offset -inf"), "{m}");
    // A chain (finger2 → finger1 → joint6) and a cycle (finger2 ↔ finger1) are refused, not resolved.
    let with_master_tag = |tag: &str| {
        xarm6_with_gripper(r#"<mimic joint="finger1"/>"#).replacen(
            r#"<axis xyz="0 1 0"/><limit lower="0" upper="0.04" effort="20" velocity="0.2"/>"#,
            &format!(r#"<axis xyz="0 1 0"/><limit lower="0" upper="0.04" effort="20" velocity="0.2"/>{tag}"#),
            1,
        )
    };
    let m = urdf_error("chain", Some(with_master_tag(r#"<mimic joint="joint6"/>"#)));
    assert!(m.contains("itself mimics joint 'joint6'") && m.contains("chains are not supported"), "{m}");
    // The advice is a tag the loader takes.
    assert!(m.contains(r#"make 'finger2' mimic 'joint6' directly: <mimic joint="joint6" multiplier="1" offset="0"/>"#), "{m}");
    let advised = xarm6_with_gripper(r#"<mimic joint="joint6" multiplier="1" offset="0"/>"#);
    assert!(Model::from_urdf_str(&advised).is_ok());
    let m = urdf_error("chain", Some(with_master_tag(r#"<mimic joint="joint6" multiplier="2" offset="0.1"/>"#)));
    assert!(m.contains(r#"<mimic joint="joint6" multiplier="2" offset="0.1"/>"#), "{m}");
    let m = urdf_error("cycle", Some(with_master_tag(r#"<mimic joint="finger2"/>"#)));
    assert!(m.contains("itself mimics") && m.contains("chains are not supported"), "{m}");
    // A cycle is not advised to mimic itself.
    assert!(m.contains("form a cycle") && m.contains("one of these joints must be independent"), "{m}");
    assert!(!m.contains("directly"), "{m}");
    // A mimic of a fixed joint.
    let fixed = xarm6_with_gripper(r#"<mimic joint="joint6"/>"#).replacen(
        r#"<joint name="joint6" type="revolute">"#,
        r#"<joint name="joint6" type="fixed">"#,
        1,
    );
    let m = urdf_error("fixed", Some(fixed));
    assert!(m.contains("joint 'finger2' mimics joint 'joint6', which is fixed"), "{m}");
}

fn lock(pairs: &[(&str, f64)]) -> Vec<(String, f64)> {
    pairs.iter().map(|(n, v)| (n.to_string(), *v)).collect()
}

#[test]
fn locks_and_mimic_joints() {
    let text = xarm6_with_gripper(MIMIC);
    // Locking the mimic joint makes it no joint at all; its master stays a coordinate.
    let m = Model::from_urdf_str_locked(&text, &lock(&[("finger2", 0.01)])).unwrap();
    assert!(!m.has_mimic() && m.mimic_joints.is_empty());
    assert_eq!((m.nv(), m.nb()), (7, 7));
    // Locking both: neither moves.
    let m = Model::from_urdf_str_locked(&text, &lock(&[("finger1", 0.01), ("finger2", 0.013)])).unwrap();
    assert_eq!(m.nv(), 6);
    // Locking the master alone would leave its mimic joint following nothing.
    match Model::from_urdf_str_locked(&text, &lock(&[("finger1", 0.01)])) {
        Err(NopError::Config { field, expected, .. }) => {
            assert_eq!(field, "locked_joints['finger1']");
            assert!(expected.contains("joint 'finger2' locked too") && expected.contains("0.013"), "{expected}");
        }
        other => panic!("expected a config error, got {other:?}"),
    }
    // Another joint locked: the mimic relation stays.
    let m = Model::from_urdf_str_locked(&text, &lock(&[("joint3", -0.2)])).unwrap();
    assert_eq!((m.nv(), m.nb(), m.mimic_joints.len()), (6, 7, 1));
    let mut d = Data::new(&m);
    let [q, v, a] = states(6, 4).swap_remove(0);
    let tau = rnea(&m, &mut d, &q, &v, &a).unwrap().to_vec();
    close(aba(&m, &mut d, &q, &v, &tau).unwrap(), &a, 1e-9, "aba(rnea) with a lock");
}

#[test]
fn features_that_need_one_body_per_coordinate_refuse_mimic_models() {
    use nop_core::sim::{AdaptationOptions, Compensator, CompensatorOptions, NumericalPredictor, Reference, SimConfig};
    let m = Model::from_urdf_str(&xarm6_with_gripper(MIMIC)).unwrap();
    let config = SimConfig::default();
    let reference = Reference::from_config(&config, &m);
    let mut c = Compensator::new(&m, &config, Some(reference), NumericalPredictor::with_steps(1), &CompensatorOptions::default()).unwrap();
    match c.adapt(&AdaptationOptions { links: vec!["link5".into()], ..AdaptationOptions::default() }) {
        Err(NopError::Config { expected, .. }) => assert!(expected.contains("mimic") && expected.contains("finger2"), "{expected}"),
        other => panic!("expected a config error, got {other:?}"),
    }
    // The compensator itself runs on the reduced coordinates.
    let x = vec![0.0; 2 * m.nv()];
    c.measure(0.0, &x).unwrap();
    assert_eq!(c.command(0.0).unwrap().len(), 7);
}
