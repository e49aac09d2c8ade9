//! Run directories: where a run writes `results.json` and the resolved `config.toml`, each file
//! written atomically (temp file in the same directory, fsync, rename), so a reader never sees a
//! half-written file and an interrupted run leaves the previous file intact.

use std::fs;
use std::path::{Path, PathBuf};
use std::time::SystemTime;

use anyhow::Context;

use crate::config::Config;
pub use crate::fsio::write_atomic;

/// `<root>/<prefix>-<UTC timestamp>` (e.g. `runs/eval-20250101T120000Z`), with `-2`, `-3`, ...
/// appended when a run of the same second already took the name.
pub fn default_run_dir(root: &Path, prefix: &str) -> PathBuf {
    let stamp: String = humantime::format_rfc3339_seconds(SystemTime::now())
        .to_string()
        .chars()
        .filter(|&c| c != '-' && c != ':')
        .collect();
    let base = root.join(format!("{prefix}-{stamp}"));
    let mut candidate = base.clone();
    let mut k = 2;
    while candidate.exists() {
        candidate = PathBuf::from(format!("{}-{k}", base.display()));
        k += 1;
    }
    candidate
}

/// A run directory, created on [`RunDir::create`].
#[derive(Clone, Debug)]
pub struct RunDir {
    path: PathBuf,
}

impl RunDir {
    /// Name of the results file.
    pub const RESULTS: &'static str = "results.json";
    /// Name of the resolved-config file.
    pub const CONFIG: &'static str = "config.toml";

    /// Creates `path` (and its parents) if needed; an existing directory is reused and its files
    /// are overwritten.
    pub fn create(path: impl Into<PathBuf>) -> anyhow::Result<Self> {
        let path = path.into();
        fs::create_dir_all(&path)
            .with_context(|| format!("cannot create run directory {}", path.display()))?;
        Ok(Self { path })
    }

    /// The directory.
    pub fn path(&self) -> &Path {
        &self.path
    }

    /// Writes `bytes` atomically to the file `name` in the directory.
    pub fn write(&self, name: &str, bytes: &[u8]) -> anyhow::Result<PathBuf> {
        let file = self.path.join(name);
        write_atomic(&file, bytes).with_context(|| format!("cannot write {}", file.display()))?;
        Ok(file)
    }

    /// Writes the resolved config as `config.toml`.
    pub fn write_config(&self, cfg: &Config) -> anyhow::Result<PathBuf> {
        self.write(Self::CONFIG, cfg.to_toml_string().as_bytes())
    }

    /// Writes a results document as `results.json` (what [`to_json`] gives).
    pub fn write_results<T: serde::Serialize>(&self, results: &T) -> anyhow::Result<PathBuf> {
        self.write(Self::RESULTS, to_json(results)?.as_bytes())
    }
}

/// Pretty JSON with a final newline: the exact bytes of `results.json` and of `--format json`.
pub fn to_json<T: serde::Serialize>(value: &T) -> anyhow::Result<String> {
    let mut s = serde_json::to_string_pretty(value).context("cannot serialise results")?;
    s.push('\n');
    Ok(s)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn atomic_write_replaces_and_leaves_no_partial() {
        let dir = tempfile::tempdir().unwrap();
        let file = dir.path().join("a.json");
        write_atomic(&file, b"one").unwrap();
        write_atomic(&file, b"two").unwrap();
        assert_eq!(fs::read(&file).unwrap(), b"two");
        let names: Vec<_> = fs::read_dir(dir.path()).unwrap().map(|e| e.unwrap().file_name()).collect();
        assert_eq!(names, vec![std::ffi::OsString::from("a.json")]);
    }

    #[test]
    fn atomic_write_into_a_missing_directory_fails_cleanly() {
        let dir = tempfile::tempdir().unwrap();
        assert!(write_atomic(&dir.path().join("no/such/a.json"), b"x").is_err());
    }

    #[test]
    fn default_run_dirs_do_not_collide() {
        let dir = tempfile::tempdir().unwrap();
        let a = default_run_dir(dir.path(), "eval");
        fs::create_dir_all(&a).unwrap();
        let b = default_run_dir(dir.path(), "eval");
        assert_ne!(a, b);
        let name = a.file_name().unwrap().to_str().unwrap();
        assert!(name.starts_with("eval-") && name.ends_with('Z') && !name.contains(':'), "{name}");
    }
}
