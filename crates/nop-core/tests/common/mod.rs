//! Test helpers: random states and random URDF trees.
#![allow(dead_code)]

use rand::{RngExt, SeedableRng};
use rand_chacha::ChaCha8Rng;

pub fn rng(seed: u64) -> ChaCha8Rng {
    ChaCha8Rng::seed_from_u64(seed)
}

pub fn uniform(rng: &mut ChaCha8Rng, n: usize, scale: f64) -> Vec<f64> {
    (0..n).map(|_| rng.random_range(-scale..scale)).collect()
}

fn unit(rng: &mut ChaCha8Rng) -> [f64; 3] {
    loop {
        let v: Vec<f64> = (0..3).map(|_| rng.random_range(-1.0..1.0)).collect();
        let n = (v[0] * v[0] + v[1] * v[1] + v[2] * v[2]).sqrt();
        if n > 0.2 && n < 1.0 {
            return [v[0] / n, v[1] / n, v[2] / n];
        }
    }
}

/// A random kinematic tree: branching, fixed joints (some with children),
/// revolute, continuous and prismatic joints, random axes, rpy and inertias.
pub fn random_urdf(seed: u64, n_links: usize) -> String {
    let mut r = rng(seed);
    let mut s = String::from("<robot name=\"random\">\n");
    let kinds = ["revolute", "continuous", "prismatic", "fixed"];
    for i in 0..n_links {
        // Inertia from random principal moments satisfying the triangle inequality, then rotated by rpy.
        let (a, b): (f64, f64) = (r.random_range(0.01..0.1), r.random_range(0.01..0.1));
        let c = r.random_range((a - b).abs() + 0.001..a + b);
        s += &format!(
            "<link name=\"l{i}\"><inertial><origin xyz=\"{} {} {}\" rpy=\"{} {} {}\"/><mass value=\"{}\"/>\
             <inertia ixx=\"{a}\" ixy=\"0\" ixz=\"0\" iyy=\"{b}\" iyz=\"0\" izz=\"{c}\"/></inertial></link>\n",
            r.random_range(-0.2..0.2),
            r.random_range(-0.2..0.2),
            r.random_range(-0.2..0.2),
            r.random_range(-3.0..3.0),
            r.random_range(-1.5..1.5),
            r.random_range(-3.0..3.0),
            r.random_range(0.2..3.0)
        );
    }
    for i in 1..n_links {
        let parent = r.random_range(0..i);
        let kind = kinds[r.random_range(0..4)];
        let ax = unit(&mut r);
        s += &format!(
            "<joint name=\"j{i}\" type=\"{kind}\"><parent link=\"l{parent}\"/><child link=\"l{i}\"/>\
             <origin xyz=\"{} {} {}\" rpy=\"{} {} {}\"/><axis xyz=\"{} {} {}\"/>\
             <limit lower=\"-2\" upper=\"2\" effort=\"10\" velocity=\"3\"/></joint>\n",
            r.random_range(-0.5..0.5),
            r.random_range(-0.5..0.5),
            r.random_range(-0.5..0.5),
            r.random_range(-3.0..3.0),
            r.random_range(-1.5..1.5),
            r.random_range(-3.0..3.0),
            ax[0],
            ax[1],
            ax[2]
        );
    }
    s + "</robot>\n"
}

/// Whether ONNX Runtime can be found for the tests of `target` that need it.
/// Missing: says so once, loudly, with the fix, and the caller skips those
/// tests; with `NOP_REQUIRE_ONNXRUNTIME=1` (set by `make test` and so CI) a
/// missing runtime is an error instead.
pub fn onnx_runtime_available(target: &str, needing: usize) -> Result<bool, String> {
    let Err(e) = nop_core::neural::find_library() else {
        return Ok(true);
    };
    let message = format!(
        "ONNX Runtime not found ({e}).\n{needing} test(s) of {target} need it: `pip install onnxruntime` into .venv \
         (`make test` does), or set ORT_DYLIB_PATH=/abs/path/libonnxruntime.so.1.x.y."
    );
    if std::env::var("NOP_REQUIRE_ONNXRUNTIME").is_ok_and(|v| v == "1") {
        return Err(format!("{message}\nNOP_REQUIRE_ONNXRUNTIME=1: failing instead of skipping."));
    }
    let bar = "=".repeat(78);
    eprintln!("\n{bar}\nSKIPPED: {message}\nThey are reported as ignored below.\n{bar}\n");
    Ok(false)
}

/// A test body as a libtest-mimic trial: its panic (an assertion) becomes the failure message.
pub fn catch(test: fn()) -> Result<(), libtest_mimic::Failed> {
    std::panic::catch_unwind(test).map_err(|e| {
        let text = e.downcast_ref::<String>().cloned().or_else(|| e.downcast_ref::<&str>().map(|s| s.to_string()));
        libtest_mimic::Failed::from(text.unwrap_or_else(|| "panicked".into()))
    })
}

/// The vendor's file `relative` (e.g. `robots/xarm6.urdf`), looked for in `$NOP_SHARED_DIR` and
/// in `shared/` beside the repository root, nowhere else (a clone placed anywhere passes alike);
/// `Err` is the reason to skip: where it was looked for, and how to point the tests at it.
pub fn shared_file(relative: &str) -> Result<std::path::PathBuf, String> {
    let root = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("../..");
    let mut dirs: Vec<std::path::PathBuf> = std::env::var_os("NOP_SHARED_DIR").map(std::path::PathBuf::from).into_iter().collect();
    dirs.push(root.join("../shared"));
    let looked: Vec<std::path::PathBuf> = dirs.iter().map(|d| d.join(relative)).collect();
    looked.iter().find(|p| p.is_file()).cloned().ok_or_else(|| {
        let shown: Vec<String> = looked.iter().map(|p| p.display().to_string()).collect();
        format!("the vendor's {relative} is absent (looked in {}); set NOP_SHARED_DIR to the folder that holds it", shown.join(", "))
    })
}

/// Say that `test` skipped and why, where `cargo test` shows it: written to stderr directly,
/// past the test harness's capture of `eprintln!` (which would hide it in a passing test).
pub fn skipped(test: &str, reason: &str) {
    use std::io::Write;
    let _ = writeln!(std::io::stderr(), "SKIPPED {test}: {reason}");
}

/// The bundled xArm6 with a two-finger gripper on link6: prismatic `finger1`
/// and `finger2` (opposite axes), `finger2_extra` inside finger2's joint (e.g.
/// its `<mimic>`).
pub fn xarm6_with_gripper(finger2_extra: &str) -> String {
    let inertial = |m: f64| {
        format!(
            "<inertial><origin xyz=\"0 0 0.02\"/><mass value=\"{m}\"/><inertia ixx=\"2e-4\" ixy=\"1e-6\" ixz=\"0\" iyy=\"3e-4\" iyz=\"0\" izz=\"1e-4\"/></inertial>"
        )
    };
    let finger = |name: &str, child: &str, axis: &str, extra: &str| {
        format!(
            "<joint name=\"{name}\" type=\"prismatic\"><parent link=\"link6\"/><child link=\"{child}\"/><origin xyz=\"0 0 0.05\" rpy=\"0.1 0 0\"/>\
             <axis xyz=\"{axis}\"/><limit lower=\"0\" upper=\"0.04\" effort=\"20\" velocity=\"0.2\"/>{extra}</joint>"
        )
    };
    let gripper = format!(
        "<link name=\"left_finger\">{}</link><link name=\"right_finger\">{}</link>{}{}</robot>",
        inertial(0.1),
        inertial(0.15),
        finger("finger1", "left_finger", "0 1 0", ""),
        finger("finger2", "right_finger", "0 -1 0", finger2_extra)
    );
    let text = nop_core::robot::bundled::XARM6_URDF;
    let end = text.rfind("</robot>").expect("a robot element");
    format!("{}{gripper}{}", &text[..end], &text[end + "</robot>".len()..])
}
