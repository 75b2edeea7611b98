//! Every unsupported or broken description gives a typed error naming the culprit.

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
    // The vendor's file lives in the task's shared/ folder, beside the repository
    // root, or above a clone placed elsewhere (`NOP_SHARED_DIR` names it
    // explicitly; /work/shared is where this project's machines keep it).
    let relative = "robots/xarm6.urdf";
    let manifest = std::path::Path::new(env!("CARGO_MANIFEST_DIR"));
    let mut candidates: Vec<std::path::PathBuf> = std::env::var_os("NOP_SHARED_DIR").map(std::path::PathBuf::from).into_iter().collect();
    candidates.extend(manifest.ancestors().map(|dir| dir.join("shared")));
    candidates.push("/work/shared".into());
    let path = candidates.iter().map(|dir| dir.join(relative)).find(|p| p.is_file());
    let Some(path) = path else {
        let looked: Vec<String> = candidates.iter().map(|d| d.join(relative).display().to_string()).collect();
        panic!(
            "the vendor xArm6 description is missing (looked in {}): this test compares the bundled model against it and must not \
             pass without it; set NOP_SHARED_DIR to the folder that holds robots/xarm6.urdf",
            looked.join(", ")
        );
    };
    let original = Model::from_urdf_file(&path).unwrap();
    let ours = nop_core::robots::xarm6();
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
