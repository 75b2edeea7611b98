//! Finding and loading ONNX Runtime (its own test binary: the runtime is
//! process-wide, and the failures must come before the success, so the trials
//! run in order on one thread). The success needs the real library: skipped
//! loudly without it, a failure under NOP_REQUIRE_ONNXRUNTIME=1.

mod common;

use std::path::Path;
use std::process::ExitCode;

use libtest_mimic::{Arguments, Trial};

use nop_core::neural;
use nop_core::NopError;

fn runtime_message(e: NopError) -> String {
    match e {
        NopError::Runtime { message, .. } => message,
        other => panic!("expected a Runtime error, got {other:?}"),
    }
}

fn a_missing_foreign_or_old_library_is_a_clear_error() {
    let missing = neural::init(Some(Path::new("/nonexistent/libonnxruntime.so.1.32.0"))).unwrap_err();
    assert!(runtime_message(missing).contains("ORT_DYLIB_PATH"));
    // A file that exists but is not a shared library.
    let urdf = Path::new(env!("CARGO_MANIFEST_DIR")).join("../../python/nop/data/xarm6.urdf");
    let foreign = neural::init(Some(&urdf)).unwrap_err();
    assert!(runtime_message(foreign).contains("not a loadable ONNX Runtime library"));
    // A library that reports an old version (a stand-in built here with the C compiler).
    let old = fake_old_runtime();
    let too_old = runtime_message(neural::init(Some(&old)).unwrap_err());
    assert!(too_old.contains("too old") && too_old.contains(neural::runtime::MIN_VERSION), "{too_old}");
}

fn after_failures_the_real_library_loads() {
    // Failures are not cached: the library found automatically now loads.
    let path = neural::find_library().expect("onnxruntime is installed (make test installs it)");
    let info = neural::init(Some(&path)).unwrap();
    let minor: u32 = info.version.split('.').nth(1).and_then(|m| m.parse().ok()).unwrap_or(0);
    assert!(minor >= 22, "version {}", info.version);
    assert!(info.library.is_absolute());
}

/// A shared library exporting `OrtGetApiBase` whose version string is 1.10.0.
fn fake_old_runtime() -> std::path::PathBuf {
    let dir = std::env::temp_dir().join(format!("nop-fake-ort-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let src = dir.join("fake.c");
    std::fs::write(
        &src,
        "typedef struct { const void *(*get_api)(unsigned); const char *(*get_version)(void); } base_t;\n\
         static const void *api(unsigned v) { (void)v; return 0; }\n\
         static const char *version(void) { return \"1.10.0\"; }\n\
         static const base_t base = { api, version };\n\
         const base_t *OrtGetApiBase(void) { return &base; }\n",
    )
    .unwrap();
    let lib = dir.join("libonnxruntime.so.1.10.0");
    let status = std::process::Command::new("cc")
        .args(["-shared", "-fPIC", "-o"])
        .arg(&lib)
        .arg(&src)
        .status()
        .expect("a C compiler (cc) to build the stand-in library");
    assert!(status.success(), "cc failed to build the stand-in library");
    lib
}

fn main() -> ExitCode {
    let mut args = Arguments::from_args();
    args.test_threads = Some(1);
    let available = match common::onnx_runtime_available("tests/neural_runtime.rs", 1) {
        Ok(available) => available,
        Err(message) => {
            eprintln!("error: {message}");
            return ExitCode::FAILURE;
        }
    };
    let trials = vec![
        Trial::test("a_missing_foreign_or_old_library_is_a_clear_error", || {
            common::catch(a_missing_foreign_or_old_library_is_a_clear_error)
        }),
        Trial::test("after_failures_the_real_library_loads", || common::catch(after_failures_the_real_library_loads))
            .with_ignored_flag(!available),
    ];
    libtest_mimic::run(&args, trials).exit_code()
}
