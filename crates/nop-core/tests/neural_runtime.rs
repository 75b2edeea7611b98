//! Finding and loading ONNX Runtime (its own test binary: the runtime is
//! process-wide, and this test must see the failures before the success).

use std::path::Path;

use nop_core::neural;
use nop_core::NopError;

fn runtime_message(e: NopError) -> String {
    match e {
        NopError::Runtime { message, .. } => message,
        other => panic!("expected a Runtime error, got {other:?}"),
    }
}

#[test]
fn a_missing_or_foreign_library_is_a_clear_error_then_the_real_one_loads() {
    let missing = neural::init(Some(Path::new("/nonexistent/libonnxruntime.so.1.32.0"))).unwrap_err();
    assert!(runtime_message(missing).contains("ORT_DYLIB_PATH"));
    // A file that exists but is not a shared library.
    let urdf = Path::new(env!("CARGO_MANIFEST_DIR")).join("../../python/nop/data/xarm6.urdf");
    let foreign = neural::init(Some(&urdf)).unwrap_err();
    assert!(runtime_message(foreign).contains("not a loadable ONNX Runtime library"));
    // Failures are not cached: the library found automatically now loads.
    let path = neural::find_library().expect("onnxruntime is installed (make test installs it)");
    let info = neural::init(Some(&path)).unwrap();
    let minor: u32 = info.version.split('.').nth(1).and_then(|m| m.parse().ok()).unwrap_or(0);
    assert!(minor >= 22, "version {}", info.version);
    assert!(info.library.is_absolute());
}
