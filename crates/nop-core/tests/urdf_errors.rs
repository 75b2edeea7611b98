//! Every unsupported or broken description gives a typed error naming the culprit.

mod common;

use nop_core::{Model, NopError};

const LINK: &str = r#"<inertial><mass value="1"/><inertia ixx="0.1" ixy="0" ixz="0" iyy="0.1" iyz="0" izz="0.1"/></inertial>"#;

fn link(name: &str) -> String {
    format!("<link name=\"{name}\">{LINK}</link>")
}

fn joint(name: &str, kind: &str, parent: &str, child: &str) -> String {
    format!(
        "<joint name=\"{name}\" type=\"{kind}\"><parent link=\"{parent}\"/><child link=\"{child}\"/>\
         <axis xyz=\"0 0 1\"/><limit lower=\"-1\" upper=\"1\" effort=\"1\" velocity=\"1\"/></joint>"
    )
}

fn robot(body: &str) -> String {
    format!("<robot name=\"r\">{body}</robot>")
}

fn urdf_message(text: &str) -> String {
    match Model::from_urdf_str(text) {
        Err(NopError::Urdf { message, .. }) => message,
        other => panic!("expected a URDF error, got {other:?}"),
    }
}

#[test]
fn unsupported_joint_types_are_named() {
    for kind in ["floating", "planar", "spherical"] {
        let msg = urdf_message(&robot(&(link("a") + &link("b") + &joint("j_bad", kind, "a", "b"))));
        assert!(msg.contains("j_bad") && msg.contains("not supported"), "{kind}: {msg}");
    }
}

#[test]
fn a_loop_is_rejected() {
    // b and c are each other's parent: two parents for one link.
    let text = robot(&(link("a") + &link("b") + &joint("j1", "revolute", "a", "b") + &joint("j2", "revolute", "c", "b") + &link("c")));
    let msg = urdf_message(&text);
    assert!(msg.contains("loop") && msg.contains("'b'"), "{msg}");
    // A cycle detached from the root: every link in it has a parent.
    let text = robot(&(link("a") + &link("b") + &link("c") + &joint("j1", "revolute", "b", "c") + &joint("j2", "revolute", "c", "b")));
    let msg = urdf_message(&text);
    assert!(msg.contains("loop"), "{msg}");
}

#[test]
fn two_roots_are_rejected_by_name() {
    let text = robot(&(link("a") + &link("b") + &link("c") + &joint("j1", "revolute", "a", "b")));
    let msg = urdf_message(&text);
    assert!(msg.contains("2 root links") && msg.contains("a") && msg.contains("c"), "{msg}");
}

#[test]
fn missing_links_are_named() {
    let msg = urdf_message(&robot(&(link("a") + &joint("j1", "revolute", "ghost", "a"))));
    assert!(msg.contains("j1") && msg.contains("ghost"), "{msg}");
    let msg = urdf_message(&robot(&(link("a") + &joint("j1", "revolute", "a", "nobody"))));
    assert!(msg.contains("j1") && msg.contains("nobody"), "{msg}");
}

#[test]
fn a_massless_moving_subtree_is_rejected() {
    let text = robot(&(link("a") + "<link name=\"b\"/>" + &joint("j_empty", "revolute", "a", "b")));
    let msg = urdf_message(&text);
    assert!(msg.contains("j_empty") && msg.contains("no mass"), "{msg}");
    // Mass below through a fixed joint is fine.
    let text =
        robot(&(link("a") + "<link name=\"b\"/>" + &link("c") + &joint("j1", "revolute", "a", "b") + &joint("jf", "fixed", "b", "c")));
    assert_eq!(Model::from_urdf_str(&text).unwrap().nv(), 1);
}

#[test]
fn non_finite_numbers_are_named() {
    let bad_mass =
        r#"<link name="b"><inertial><mass value="nan"/><inertia ixx="0.1" ixy="0" ixz="0" iyy="0.1" iyz="0" izz="0.1"/></inertial></link>"#;
    let msg = urdf_message(&robot(&(link("a") + bad_mass + &joint("j1", "revolute", "a", "b"))));
    assert!(msg.contains("link 'b' mass") && msg.contains("non-finite"), "{msg}");
    let bad_origin = joint("j1", "revolute", "a", "b").replace("<axis", "<origin xyz=\"0 inf 0\"/><axis");
    let msg = urdf_message(&robot(&(link("a") + &link("b") + &bad_origin)));
    assert!(msg.contains("joint 'j1' origin xyz"), "{msg}");
    let bad_axis = joint("j1", "revolute", "a", "b").replace("0 0 1", "0 0 0");
    let msg = urdf_message(&robot(&(link("a") + &link("b") + &bad_axis)));
    assert!(msg.contains("j1") && msg.contains("zero axis"), "{msg}");
}

#[test]
fn malformed_xml_and_missing_files_are_urdf_errors() {
    assert!(urdf_message("<robot name=\"r\"><link name=\"a\"></robot>").contains("cannot parse"));
    match Model::from_urdf_file("/nonexistent/robot.urdf") {
        Err(NopError::Urdf { source_name, message }) => {
            assert_eq!(source_name, "/nonexistent/robot.urdf");
            assert!(message.contains("cannot read"));
        }
        other => panic!("{other:?}"),
    }
}

#[test]
fn the_real_world_xarm6_file_loads_and_matches_the_bundled_one() {
    // The vendor's file is not in the repository: a user's clone has none, and the test skips, saying why.
    let path = match common::shared_file("robots/xarm6.urdf") {
        Ok(path) => path,
        Err(reason) => {
            common::skipped("the_real_world_xarm6_file_loads_and_matches_the_bundled_one", &reason);
            return;
        }
    };
    let original = Model::from_urdf_file(&path).unwrap();
    let ours = nop_core::robot::bundled::xarm6();
    assert_eq!(original.nv(), 6);
    assert_eq!(original.joint_names, ours.joint_names);
    let (mut d1, mut d2) = (nop_core::Data::new(&original), nop_core::Data::new(&ours));
    let q = [0.3, -0.2, 0.5, 1.0, -0.7, 0.2];
    let a = nop_core::crba(&original, &mut d1, &q).unwrap().to_vec();
    let b = nop_core::crba(&ours, &mut d2, &q).unwrap().to_vec();
    assert!(a.iter().zip(&b).all(|(x, y)| (x - y).abs() < 1e-12));
}

#[test]
fn fixed_joints_merge_into_the_parent() {
    // A body split in two halves by a fixed joint behaves as one body.
    let half = r#"<inertial><origin xyz="0.1 0 0"/><mass value="0.5"/><inertia ixx="0.01" ixy="0" ixz="0" iyy="0.02" iyz="0" izz="0.03"/></inertial>"#;
    let split = robot(&format!(
        "{}<link name=\"b\">{half}</link><link name=\"c\">{half}</link>{}\
         <joint name=\"jf\" type=\"fixed\"><parent link=\"b\"/><child link=\"c\"/><origin xyz=\"0 0.2 0\" rpy=\"0 0 1.5707963267948966\"/></joint>",
        link("a"),
        joint("j1", "revolute", "a", "b").replace("0 0 1", "1 0 0"),
    ));
    let m = Model::from_urdf_str(&split).unwrap();
    assert_eq!(m.nv(), 1);
    let body = &m.inertia[0];
    assert!((body.mass - 1.0).abs() < 1e-15);
    // Rotational inertia about the joint axis x: halves at (0.1,0,0) and (0,0.3,0) in link b,
    // the second one rotated a quarter turn about z (its ixx becomes iyy=0.02).
    let mut data = nop_core::Data::new(&m);
    let mass = nop_core::crba(&m, &mut data, &[0.0]).unwrap()[0];
    let expected = 0.01 + 0.02 + 0.5 * 0.3 * 0.3;
    assert!((mass - expected).abs() < 1e-12, "{mass} vs {expected}");
}

#[test]
fn coordinates_follow_pinocchio_order_children_by_joint_name() {
    // base has children (in file order) "b", "a_fixed" (fixed, carrying "c") and "A"; byte order
    // is "A" < "a_fixed" < "b", and the fixed joint's subtree comes in its place.
    let text = robot(
        &[
            "<link name=\"base\"/>".to_string(),
            link("lb"),
            link("lf"),
            link("lc"),
            link("lA"),
            link("lb2"),
            joint("b", "revolute", "base", "lb"),
            joint("b2", "revolute", "lb", "lb2"),
            joint("a_fixed", "fixed", "base", "lf"),
            joint("c", "revolute", "lf", "lc"),
            joint("A", "revolute", "base", "lA"),
        ]
        .concat(),
    );
    let m = Model::from_urdf_str(&text).unwrap();
    assert_eq!(m.joint_names, ["A", "c", "b", "b2"]);
    assert!(m.parent.iter().enumerate().all(|(i, &p)| p == usize::MAX || p < i));
}

#[test]
fn a_malformed_visual_or_material_is_a_warning_naming_it() {
    let text = robot(
        &[
            "<material name=\"skin\"><texture/></material><link name=\"base\"/>".to_string(),
            "<link name=\"arm\">".to_string(),
            LINK.to_string(),
            "<visual><geometry><mesh/></geometry><material name=\"m\"><texture/></material></visual></link>".to_string(),
            joint("j", "revolute", "base", "arm"),
        ]
        .concat(),
    );
    let m = Model::from_urdf_str(&text).unwrap();
    assert_eq!(m.nv(), 1);
    assert_eq!(m.warnings.len(), 2, "{:?}", m.warnings);
    assert!(m.warnings[0].contains("material 'skin'"), "{:?}", m.warnings);
    assert!(m.warnings[1].contains("<visual> of link 'arm'"), "{:?}", m.warnings);
    // The dynamics are those of the description without its appearance.
    let plain = robot(&["<link name=\"base\"/>".to_string(), link("arm"), joint("j", "revolute", "base", "arm")].concat());
    assert_eq!(Model::from_urdf_str(&plain).unwrap().dynamics_hash(), m.dynamics_hash());
}

#[test]
fn an_impossible_inertia_welded_to_the_base_is_a_warning_elsewhere_an_error() {
    let bad = r#"<inertial><mass value="1"/><inertia ixx="1" ixy="5" ixz="0" iyy="0.1" iyz="0" izz="0.1"/></inertial>"#;
    let welded = robot(&[format!("<link name=\"base\">{bad}</link>"), link("arm"), joint("j", "revolute", "base", "arm")].concat());
    let m = Model::from_urdf_str(&welded).unwrap();
    assert!(m.warnings.iter().any(|w| w.contains("link 'base'") && w.contains("welded")), "{:?}", m.warnings);
    let moving = robot(
        &["<link name=\"base\"/>".to_string(), format!("<link name=\"arm\">{bad}</link>"), joint("j", "revolute", "base", "arm")].concat(),
    );
    assert!(urdf_message(&moving).contains("link 'arm' inertia"));
}

#[test]
fn the_dynamics_hash_sees_masses_and_geometry_not_names() {
    let make = |mass: &str, name: &str, z: &str| {
        robot(&format!(
            "<link name=\"base\"/><link name=\"arm\"><inertial><mass value=\"{mass}\"/><inertia ixx=\"0.1\" ixy=\"0\" ixz=\"0\" iyy=\"0.1\" iyz=\"0\" izz=\"0.1\"/></inertial></link>\
             <joint name=\"{name}\" type=\"revolute\"><parent link=\"base\"/><child link=\"arm\"/><origin xyz=\"0 0 {z}\"/>\
             <axis xyz=\"0 0 1\"/><limit lower=\"-1\" upper=\"1\" effort=\"1\" velocity=\"1\"/></joint>"
        ))
    };
    let hash = |t: String| Model::from_urdf_str(&t).unwrap().dynamics_hash();
    let base = hash(make("1", "j", "0.1"));
    assert_eq!(base.len(), 64);
    assert_eq!(base, hash(make("1", "other", "0.1")));
    assert_ne!(base, hash(make("1.001", "j", "0.1")));
    assert_ne!(base, hash(make("1", "j", "0.1001")));
}

#[test]
fn a_continuous_joint_without_limit_has_no_effort_limit() {
    let text = robot(
        "<link name=\"base\"/><link name=\"arm\"><inertial><mass value=\"1\"/><inertia ixx=\"0.1\" ixy=\"0\" ixz=\"0\" iyy=\"0.1\" iyz=\"0\" izz=\"0.1\"/></inertial></link>\
         <joint name=\"j\" type=\"continuous\"><parent link=\"base\"/><child link=\"arm\"/><axis xyz=\"0 0 1\"/></joint>",
    );
    let m = Model::from_urdf_str(&text).unwrap();
    assert_eq!(m.effort_limits, [f64::INFINITY]);
    assert_eq!(m.velocity_limits, [f64::INFINITY]);
}

/// A link whose principal moments break the triangle inequality C ≤ A + B loads, named in
/// `warnings` with its margin A + B − C (Pinocchio accepts such links; nop keeps them as written).
#[test]
fn inertias_that_break_the_triangle_inequality_are_warnings_naming_link_and_margin() {
    let arm = |ixx: f64, iyy: f64, izz: f64| {
        let inertia = format!(
            r#"<link name="arm"><inertial><mass value="1"/><inertia ixx="{ixx}" ixy="0" ixz="0" iyy="{iyy}" iyz="0" izz="{izz}"/></inertial></link>"#
        );
        Model::from_urdf_str(&robot(&["<link name=\"base\"/>".to_string(), inertia, joint("j", "revolute", "base", "arm")].concat()))
            .unwrap()
    };
    let m = arm(0.1, 0.2, 0.5);
    assert_eq!(m.warnings.len(), 1, "{:?}", m.warnings);
    assert!(m.warnings[0].contains("link 'arm'") && m.warnings[0].contains("A + B − C = -2.000e-1 kg·m²"), "{}", m.warnings[0]);
    // A thin rod or flat plate (C = A + B, to the digits written) and a sphere are bodies.
    for (a, b, c) in [(0.0, 0.1, 0.1), (0.1, 0.2, 0.3), (0.1, 0.1, 0.1), (0.1234567, 0.2, 0.3234567)] {
        assert!(arm(a, b, c).warnings.is_empty(), "{a} {b} {c}: {:?}", arm(a, b, c).warnings);
    }
    // The bundled xArm6: link2 and link3, as in the vendor's file.
    let xarm6 = nop_core::robot::bundled::xarm6();
    assert_eq!(xarm6.warnings.len(), 2, "{:?}", xarm6.warnings);
    assert!(xarm6.warnings[0].starts_with("link 'link2' inertia violates the triangle inequality"), "{:?}", xarm6.warnings);
    assert!(xarm6.warnings[1].starts_with("link 'link3' inertia violates the triangle inequality"), "{:?}", xarm6.warnings);
    // Random trees made with physical inertias give none.
    for seed in 0..20 {
        let m = Model::from_urdf_str(&common::random_urdf(seed, 8)).unwrap();
        assert!(!m.warnings.iter().any(|w| w.contains("triangle")), "seed {seed}: {:?}", m.warnings);
    }
}
