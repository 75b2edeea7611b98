//! Locked joints (`Model::from_urdf_str_locked`, as Pinocchio's `buildReducedModel`): the
//! reduced model's invariants, the fixed joint it equals at 0, the hash and the typed errors.
//! (The cross-check against Pinocchio is tests/test_locked_joints.py.)

use nop_core::robot::bundled;
use nop_core::{aba, crba, gravity, rnea, Data, Model, NopError};

fn lock(pairs: &[(&str, f64)]) -> Vec<(String, f64)> {
    pairs.iter().map(|(n, v)| (n.to_string(), *v)).collect()
}

#[test]
fn aba_inverts_rnea_and_crba_matches_rnea_on_the_locked_model() {
    let m = Model::from_urdf_str_locked(bundled::XARM6_URDF, &lock(&[("joint2", 0.4), ("joint5", -0.2)])).unwrap();
    assert_eq!(m.nv(), 4);
    assert_eq!(m.joint_names, ["joint1", "joint3", "joint4", "joint6"]);
    let mut d = Data::new(&m);
    let (q, v, a) = ([0.3, -0.5, 1.1, 0.2], [0.4, -1.0, 0.7, 2.0], [1.0, -0.3, 0.5, -2.0]);
    let tau = rnea(&m, &mut d, &q, &v, &a).unwrap().to_vec();
    let back = aba(&m, &mut d, &q, &v, &tau).unwrap().to_vec();
    back.iter().zip(&a).for_each(|(x, y)| assert!((x - y).abs() < 1e-9, "{back:?} vs {a:?}"));
    let mass = crba(&m, &mut d, &q).unwrap().to_vec();
    let g = rnea(&m, &mut d, &q, &[0.0; 4], &[0.0; 4]).unwrap().to_vec();
    for j in 0..4 {
        let mut e = [0.0; 4];
        e[j] = 1.0;
        let column = rnea(&m, &mut d, &q, &[0.0; 4], &e).unwrap().to_vec();
        (0..4).for_each(|i| assert!((column[i] - g[i] - mass[i * 4 + j]).abs() < 1e-9));
    }
}

#[test]
fn locking_at_zero_is_the_fixed_joint_and_enters_the_hash() {
    let fixed_text = bundled::XARM6_URDF.replacen(r#"<joint name="joint4" type="revolute">"#, r#"<joint name="joint4" type="fixed">"#, 1);
    assert_ne!(fixed_text, bundled::XARM6_URDF);
    let fixed = Model::from_urdf_str(&fixed_text).unwrap();
    let locked = Model::from_urdf_str_locked(bundled::XARM6_URDF, &lock(&[("joint4", 0.0)])).unwrap();
    let q = [0.1, -0.4, -0.9, 0.6, 1.2];
    let (mut df, mut dl) = (Data::new(&fixed), Data::new(&locked));
    let (gf, gl) = (gravity(&fixed, &mut df, &q).unwrap().to_vec(), gravity(&locked, &mut dl, &q).unwrap().to_vec());
    gf.iter().zip(&gl).for_each(|(a, b)| assert!((a - b).abs() < 1e-12));
    assert_ne!(fixed.dynamics_hash(), locked.dynamics_hash(), "the lock is part of the hash");
    let other = Model::from_urdf_str_locked(bundled::XARM6_URDF, &lock(&[("joint4", 0.1)])).unwrap();
    assert_ne!(other.dynamics_hash(), locked.dynamics_hash());
    // No lock: the hash of the description as before.
    assert_eq!(Model::from_urdf_str_locked(bundled::XARM6_URDF, &[]).unwrap().dynamics_hash(), bundled::xarm6().dynamics_hash());
    // The order the locks are given in does not matter.
    let ab = Model::from_urdf_str_locked(bundled::XARM6_URDF, &lock(&[("joint4", 0.1), ("joint2", 0.2)])).unwrap();
    let ba = Model::from_urdf_str_locked(bundled::XARM6_URDF, &lock(&[("joint2", 0.2), ("joint4", 0.1)])).unwrap();
    assert_eq!(ab.dynamics_hash(), ba.dynamics_hash());
    assert_eq!(ab.locked_joints, lock(&[("joint2", 0.2), ("joint4", 0.1)]));
}

fn config_error(pairs: &[(&str, f64)]) -> (String, String) {
    match Model::from_urdf_str_locked(bundled::XARM6_URDF, &lock(pairs)) {
        Err(NopError::Config { field, expected, .. }) => (field, expected),
        other => panic!("expected a config error, got {other:?}"),
    }
}

#[test]
fn bad_locks_are_typed_errors_naming_the_joint() {
    let (field, expected) = config_error(&[("elbow", 0.0)]);
    assert_eq!(field, "locked_joints['elbow']");
    assert!(expected.contains("no joint 'elbow'") && expected.contains("joint1, joint2"), "{expected}");
    let (field, expected) = config_error(&[("joint3", 1.0)]);
    assert_eq!(field, "locked_joints['joint3']");
    assert!(expected.contains("within its limits [-3.927, 0.19198]"), "{expected}");
    assert!(config_error(&[("joint3", f64::NAN)]).1.contains("finite"));
    assert!(config_error(&[("joint3", 0.0), ("joint3", 0.1)]).1.contains("named twice"));
    let fixed_text = bundled::XARM6_URDF.replacen(r#"<joint name="joint6" type="revolute">"#, r#"<joint name="joint6" type="fixed">"#, 1);
    match Model::from_urdf_str_locked(&fixed_text, &lock(&[("joint6", 0.0)])) {
        Err(NopError::Config { field, expected, .. }) => {
            assert_eq!(field, "locked_joints['joint6']");
            assert!(expected.contains("is fixed"), "{expected}");
        }
        other => panic!("expected a config error, got {other:?}"),
    }
}

#[test]
fn a_locked_mimic_joint_is_no_coordinate() {
    let inertial = r#"<inertial><mass value="1"/><inertia ixx="0.1" ixy="0" ixz="0" iyy="0.1" iyz="0" izz="0.1"/></inertial>"#;
    let joint = |name: &str, parent: &str, child: &str, extra: &str| {
        format!(
            "<joint name=\"{name}\" type=\"prismatic\"><parent link=\"{parent}\"/><child link=\"{child}\"/><axis xyz=\"0 1 0\"/>\
             <limit lower=\"0\" upper=\"0.04\" effort=\"20\" velocity=\"0.2\"/>{extra}</joint>"
        )
    };
    let text = format!(
        "<robot name=\"hand\"><link name=\"base\"/><link name=\"left\">{inertial}</link><link name=\"right\">{inertial}</link>{}{}</robot>",
        joint("finger1", "base", "left", ""),
        joint("finger2", "base", "right", "<mimic joint=\"finger1\"/>")
    );
    // Unlocked, it follows its master (tests/mimic_joints.rs): no coordinate either.
    let m = Model::from_urdf_str(&text).unwrap();
    assert_eq!((m.joint_names.as_slice(), m.nb(), m.mimic_joints.len()), (["finger1".to_string()].as_slice(), 2, 1));
    let m = Model::from_urdf_str_locked(&text, &lock(&[("finger2", 0.02)])).unwrap();
    assert_eq!(m.joint_names, ["finger1"]);
}
