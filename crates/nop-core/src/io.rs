//! The one atomic file writer of nop (Rust and Python): a reader sees the old
//! file or the new one, never a part.

use std::io::Write;
use std::path::Path;
use std::sync::atomic::{AtomicU64, Ordering};

use crate::error::{NopError, Result};

/// Write `bytes` to `path` through a temporary file in the same folder
/// (created exclusively, flushed to disk), then rename it over `path`. The
/// parent folders are created. The temporary file is removed on failure.
/// The new file's permissions follow the process umask, as for any new file.
pub fn write_atomic(path: &Path, bytes: &[u8]) -> Result<()> {
    static COUNTER: AtomicU64 = AtomicU64::new(0);
    let shown = path.display().to_string();
    let fail = |e: std::io::Error| NopError::io(&shown, format!("cannot write: {e}"));
    let name = path.file_name().and_then(|n| n.to_str()).ok_or_else(|| NopError::io(&shown, "not a file name"))?;
    let dir = match path.parent() {
        Some(d) if !d.as_os_str().is_empty() => d.to_path_buf(),
        _ => std::path::PathBuf::from("."),
    };
    std::fs::create_dir_all(&dir).map_err(fail)?;
    let tmp = dir.join(format!(".{name}.{}.{}.tmp", std::process::id(), COUNTER.fetch_add(1, Ordering::Relaxed)));
    let written = (|| {
        let mut file = std::fs::OpenOptions::new().write(true).create_new(true).open(&tmp)?;
        file.write_all(bytes)?;
        file.sync_all()?;
        std::fs::rename(&tmp, path)
    })();
    if let Err(e) = written {
        let _ = std::fs::remove_file(&tmp);
        return Err(fail(e));
    }
    Ok(())
}
