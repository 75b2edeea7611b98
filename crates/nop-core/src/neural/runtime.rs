//! Finding and loading the ONNX Runtime shared library.
//!
//! `ort` is built with `load-dynamic`: nothing is linked or downloaded at
//! build time; the `libonnxruntime.so.*` that the PyPI `onnxruntime` wheel
//! ships is opened at run time. The library is loaded once per process.

use std::path::{Path, PathBuf};
use std::process::{Command, Stdio};
use std::sync::{Mutex, OnceLock};
use std::time::{Duration, Instant};

use crate::error::{NopError, Result};

/// The oldest ONNX Runtime this build accepts (the `ort` API level it is built with).
pub const MIN_VERSION: &str = "1.22";

/// The loaded runtime: where it came from and its version.
#[derive(Clone, Debug)]
pub struct RuntimeInfo {
    /// Absolute path of the shared library.
    pub library: PathBuf,
    /// The version string the library reports, e.g. "1.32.0".
    pub version: String,
}

struct Loaded {
    info: RuntimeInfo,
    environment: ort::environment::Environment,
}

// Only a success is kept: after a failed load (a wrong path, say) a later
// call may try again with another library.
static RUNTIME: OnceLock<Loaded> = OnceLock::new();
static LOADING: Mutex<()> = Mutex::new(());

/// `libonnxruntime.so.<version>` (or `.dylib`/`.dll`) in an onnxruntime package's `capi` folder.
fn library_in_capi(capi: &Path) -> Option<PathBuf> {
    let mut found: Vec<PathBuf> = std::fs::read_dir(capi)
        .ok()?
        .filter_map(|e| e.ok().map(|e| e.path()))
        .filter(|p| {
            let name = p.file_name().and_then(|n| n.to_str()).unwrap_or("");
            (name.starts_with("libonnxruntime.so")
                || name.starts_with("libonnxruntime.") && name.ends_with(".dylib")
                || name == "onnxruntime.dll")
                && !name.contains("providers")
        })
        .collect();
    // Prefer the fully versioned file (libonnxruntime.so.1.32.0) over links.
    found.sort_by_key(|p| std::cmp::Reverse(p.as_os_str().len()));
    found.into_iter().next()
}

/// site-packages folders of a virtual environment.
fn site_packages(venv: &Path) -> Vec<PathBuf> {
    let mut out = Vec::new();
    if let Ok(entries) = std::fs::read_dir(venv.join("lib")) {
        for e in entries.flatten() {
            let p = e.path().join("site-packages");
            if p.is_dir() {
                out.push(p);
            }
        }
    }
    out.push(venv.join("Lib").join("site-packages"));
    out
}

fn in_venv(venv: &Path) -> Option<PathBuf> {
    site_packages(venv).into_iter().find_map(|sp| library_in_capi(&sp.join("onnxruntime").join("capi")))
}

/// Ask `python3` where its onnxruntime package is (waits at most 20 s: a cold
/// interpreter on a loaded machine can take several).
fn from_python(python: &str) -> Option<PathBuf> {
    let mut child = Command::new(python)
        .args(["-c", "import os, onnxruntime; print(os.path.join(os.path.dirname(onnxruntime.__file__), 'capi'))"])
        .stdout(Stdio::piped())
        .stderr(Stdio::null())
        .spawn()
        .ok()?;
    let start = Instant::now();
    loop {
        match child.try_wait() {
            Ok(Some(status)) if status.success() => break,
            Ok(Some(_)) | Err(_) => return None,
            Ok(None) if start.elapsed() > Duration::from_secs(20) => {
                let _ = child.kill();
                return None;
            }
            Ok(None) => std::thread::sleep(Duration::from_millis(20)),
        }
    }
    let mut text = String::new();
    std::io::Read::read_to_string(child.stdout.as_mut()?, &mut text).ok()?;
    library_in_capi(Path::new(text.trim()))
}

/// [`find_library`] for a running Python interpreter: `ORT_DYLIB_PATH`, then
/// the onnxruntime package on `python_path` (the interpreter's `sys.path`, in
/// its order), then the rest of [`find_library`]'s search. This is the one
/// search the Python package uses too.
pub fn find_library_in(python_path: &[PathBuf]) -> Result<PathBuf> {
    if let Some(path) = from_environment() {
        return Ok(path);
    }
    if let Some(p) = python_path.iter().find_map(|dir| library_in_capi(&dir.join("onnxruntime").join("capi"))) {
        return Ok(p);
    }
    find_library()
}

fn from_environment() -> Option<PathBuf> {
    std::env::var("ORT_DYLIB_PATH").ok().filter(|p| !p.is_empty()).map(PathBuf::from)
}

/// Where the ONNX Runtime library is, in this order: `ORT_DYLIB_PATH`; the
/// onnxruntime package of the active virtual environment (`VIRTUAL_ENV`);
/// a `.venv` in the working directory, the executable's folder or any of
/// their parents; the package that `python3` imports. The error says where
/// it looked and how to fix it.
pub fn find_library() -> Result<PathBuf> {
    if let Some(path) = from_environment() {
        return Ok(path);
    }
    let mut looked = Vec::new();
    if let Ok(venv) = std::env::var("VIRTUAL_ENV") {
        if let Some(p) = in_venv(Path::new(&venv)) {
            return Ok(p);
        }
        looked.push(format!("$VIRTUAL_ENV={venv}"));
    }
    let mut roots: Vec<PathBuf> = Vec::new();
    if let Ok(cwd) = std::env::current_dir() {
        roots.push(cwd);
    }
    if let Ok(exe) = std::env::current_exe() {
        if let Some(dir) = exe.parent() {
            roots.push(dir.to_path_buf());
        }
    }
    for root in &roots {
        for dir in root.ancestors() {
            let venv = dir.join(".venv");
            if venv.is_dir() {
                if let Some(p) = in_venv(&venv) {
                    return Ok(p);
                }
                looked.push(venv.display().to_string());
            }
        }
    }
    if let Some(p) = from_python("python3") {
        return Ok(p);
    }
    looked.push("python3 -c 'import onnxruntime'".into());
    Err(NopError::runtime(
        "libonnxruntime.so",
        format!(
            "not found (looked in: {}); install it with `pip install onnxruntime` (>= {MIN_VERSION}) or set ORT_DYLIB_PATH to the absolute path of libonnxruntime.so.*",
            looked.join(", ")
        ),
    ))
}

/// Load ONNX Runtime once per process: from `library` when given, else from
/// [`find_library`]. Once loaded, later calls return the loaded runtime (a
/// process holds one); a different `library` on a later call is ignored.
pub fn init(library: Option<&Path>) -> Result<RuntimeInfo> {
    loaded(library).map(|l| l.info.clone())
}

pub(crate) fn environment(library: Option<&Path>) -> Result<ort::environment::Environment> {
    loaded(library).map(|l| l.environment.clone())
}

fn loaded(library: Option<&Path>) -> Result<&'static Loaded> {
    if let Some(l) = RUNTIME.get() {
        return Ok(l);
    }
    let _guard = LOADING.lock().unwrap_or_else(|e| e.into_inner());
    if let Some(l) = RUNTIME.get() {
        return Ok(l);
    }
    let l = load(library)?;
    Ok(RUNTIME.get_or_init(|| l))
}

fn load(library: Option<&Path>) -> std::result::Result<Loaded, NopError> {
    let path = match library {
        Some(p) => p.to_path_buf(),
        None => find_library()?,
    };
    let shown = path.display().to_string();
    if !path.is_file() {
        return Err(NopError::runtime(
            &shown,
            "no such file; set ORT_DYLIB_PATH to the absolute path of libonnxruntime.so.* from the onnxruntime Python package",
        ));
    }
    let path = path.canonicalize().unwrap_or(path);
    let builder = ort::init_from(&path).map_err(|e| {
        let text = e.to_string();
        let hint = if text.contains("not compatible") {
            format!("this ONNX Runtime is too old: nop needs >= {MIN_VERSION} (`pip install -U onnxruntime`)")
        } else {
            "the file is not a loadable ONNX Runtime library".to_string()
        };
        NopError::runtime(&shown, format!("{text}; {hint}"))
    })?;
    let environment =
        builder.with_name("nop").build().map_err(|e| NopError::runtime(&shown, format!("could not create the environment: {e}")))?;
    let version = ort::info()
        .split(',')
        .find_map(|part| part.split("git-branch=rel-").nth(1).map(|v| v.trim().to_string()))
        .unwrap_or_else(|| version_of(&path));
    Ok(Loaded { info: RuntimeInfo { library: path, version }, environment })
}

/// The version from the library's file name (libonnxruntime.so.1.32.0 → 1.32.0).
fn version_of(path: &Path) -> String {
    let name = path.file_name().and_then(|n| n.to_str()).unwrap_or("");
    name.split(".so.").nth(1).unwrap_or("unknown").to_string()
}
