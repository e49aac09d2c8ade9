//! Atomic file writes shared by every module that saves something (run results, checkpoints):
//! write to `<path>.partial` in the same directory, fsync, rename over `path`, fsync the directory,
//! so a reader never sees a half-written file and an interrupted write leaves the old one intact;
//! and [`write_set`] for files that only make sense together (a checkpoint's weights, optimiser,
//! buffer, config and resume state), staged whole before any replaces the previous set.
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

/// The staging directory of [`write_set`] inside the directory it writes.
pub const STAGING: &str = ".staging";

/// Writes a set of files that only make sense together as one: `write` saves them into a fresh
/// staging directory (`dir/.staging`, its argument; what an interrupted run left there is removed
/// first), and only once every write succeeded are they renamed into `dir` (a rename needs no
/// space), `last` (the file that says the set is complete, e.g. the resume state) last. When
/// `write` fails (a full disk), the staging directory is removed and `dir` keeps the previous set
/// whole, so a run can resume from it, or start over when there was none.
pub fn write_set<E: From<io::Error>>(
    dir: &Path,
    last: &str,
    write: impl FnOnce(&Path) -> Result<(), E>,
) -> Result<(), E> {
    let stage = dir.join(STAGING);
    if stage.exists() {
        fs::remove_dir_all(&stage)?;
    }
    fs::create_dir_all(&stage)?;
    if let Err(e) = write(&stage) {
        let _ = fs::remove_dir_all(&stage);
        return Err(e);
    }
    let mut names: Vec<_> =
        fs::read_dir(&stage)?.map(|e| e.map(|e| e.file_name())).collect::<io::Result<_>>()?;
    names.sort_by_key(|n| (n == last, n.clone()));
    for name in &names {
        fs::rename(stage.join(name), dir.join(name))?;
    }
    fs::remove_dir(&stage)?;
    sync_dir(Some(dir)).map_err(E::from)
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

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_set_that_fails_midway_leaves_the_previous_set_whole() {
        let dir = tempfile::tempdir().unwrap();
        let d = dir.path();
        let put = |stage: &Path, tag: &str| -> io::Result<()> {
            for n in ["a.bin", "b.bin", "state.json"] {
                fs::write(stage.join(n), format!("{tag} {n}"))?;
            }
            Ok(())
        };
        write_set(d, "state.json", |stage| put(stage, "one")).unwrap();
        // The second set fails after writing part of it: the first stays, nothing staged remains.
        let failed = write_set(d, "state.json", |stage| {
            fs::write(stage.join("a.bin"), "two a.bin")?;
            Err(io::Error::other("disk full"))
        });
        assert!(failed.is_err());
        for n in ["a.bin", "b.bin", "state.json"] {
            assert_eq!(fs::read_to_string(d.join(n)).unwrap(), format!("one {n}"));
        }
        assert!(!d.join(STAGING).exists());
        write_set(d, "state.json", |stage| put(stage, "three")).unwrap();
        assert_eq!(fs::read_to_string(d.join("b.bin")).unwrap(), "three b.bin");
        assert!(!d.join(STAGING).exists());
    }
}
