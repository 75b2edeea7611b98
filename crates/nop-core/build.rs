//! Records the Cargo profile this build is made with (`release`, the `ci` profile of `make
//! test`, `debug`, ...) as `NOP_BUILD_PROFILE`: every timing nop reports says which code it
//! timed. Cargo tells a build script only "debug" or "release" (`PROFILE`), so the profile's
//! own name is read from the output folder, `target/[<triple>/]<profile>/build/<package>-<hash>/out`.

fn main() {
    let out_dir = std::env::var("OUT_DIR").unwrap_or_default();
    let profile = std::path::Path::new(&out_dir)
        .ancestors()
        .nth(3)
        .and_then(|p| p.file_name())
        .and_then(|n| n.to_str())
        .map(str::to_string)
        .unwrap_or_else(|| std::env::var("PROFILE").unwrap_or_else(|_| "unknown".into()));
    println!("cargo:rustc-env=NOP_BUILD_PROFILE={profile}");
    println!("cargo:rerun-if-changed=build.rs");
}
