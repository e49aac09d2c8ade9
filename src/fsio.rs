//! Atomic file writes shared by every module that saves something (run results, checkpoints):
//! write to `<path>.partial` in the same directory, fsync, rename over `path`, fsync the directory,
//! so a reader never sees a half-written file and an interrupted write leaves the old one intact.
//!
//! Rank 0: std only.

use std::fs::{self, File};
use std::io::{self, Write};
use std::path::Path;

/// Writes `bytes` to `path` atomically: to `<path>.partial` in the same directory, fsynced, then
/// renamed over `path` (and the directory fsynced where the platform allows).
pub fn write_atomic(path: &Path, bytes: &[u8]) -> io::Result<()> {
    let name = path
        .file_name()
        .ok_or_else(|| io::Error::new(io::ErrorKind::InvalidInput, "path has no file name"))?;
    let mut tmp_name = name.to_os_string();
    tmp_name.push(".partial");
    let tmp = path.with_file_name(tmp_name);
    let written = (|| {
        let mut file = File::create(&tmp)?;
        file.write_all(bytes)?;
        file.sync_all()?;
        fs::rename(&tmp, path)
    })();
    if written.is_err() {
        // Best effort: the error that matters is the write's, not the clean-up's.
        let _ = fs::remove_file(&tmp);
    }
    written?;
    sync_dir(path.parent())
}

/// Fsyncs a directory so a rename into it survives a crash; a no-op where directories cannot be
/// opened as files.
fn sync_dir(dir: Option<&Path>) -> io::Result<()> {
    let dir = match dir {
        Some(d) if !d.as_os_str().is_empty() => d,
        _ => Path::new("."),
    };
    match File::open(dir) {
        Ok(d) => d.sync_all().or(Ok(())),
        Err(_) => Ok(()),
    }
}
