//! include/nop.h is what cbindgen makes of this crate now: regenerated into
//! memory and compared with the committed file (`make lint` runs this), or
//! rewritten with `--features regen`.

use std::path::Path;

#[test]
fn the_committed_header_is_current() {
    let dir = env!("CARGO_MANIFEST_DIR");
    let config = cbindgen::Config::from_file(Path::new(dir).join("cbindgen.toml")).expect("cbindgen.toml reads");
    let mut generated = Vec::new();
    cbindgen::Builder::new()
        .with_config(config)
        .with_src(Path::new(dir).join("src/lib.rs"))
        .generate()
        .expect("cbindgen parses the crate")
        .write(&mut generated);
    let generated = String::from_utf8(generated).expect("the header is UTF-8");
    let path = Path::new(dir).join("include/nop.h");
    if cfg!(feature = "regen") {
        nop_core::io::write_atomic(&path, generated.as_bytes()).expect("include/nop.h written");
        return;
    }
    let committed = std::fs::read_to_string(&path).unwrap_or_default();
    assert!(
        committed == generated,
        "crates/nop-c/include/nop.h is not what cbindgen makes of crates/nop-c now: \
         run `cargo test -p nop-c --features regen --test header` (or `make c-header`) and commit it"
    );
}
