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

    /// Name of the marker that says which command made the directory (`command = "eval"`).
    pub const MARKER: &'static str = ".rally-run";

    /// Creates `path` for a run of `command` and marks it, or reuses it when it is empty or
    /// already a run of the same command (which the command then resumes or overwrites as it
    /// documents). Any other non-empty directory is refused, naming what it holds, unless
    /// `force` (then it is reused and re-marked; files of the same names are overwritten).
    pub fn claim(path: impl Into<PathBuf>, command: &str, force: bool) -> anyhow::Result<Self> {
        let path = path.into();
        if !force && path.exists() {
            let holds = marked_command(&path);
            let empty = fs::read_dir(&path).map(|mut d| d.next().is_none()).unwrap_or(false);
            let hint = "choose another --out, or pass --force to write into it anyway";
            match holds {
                Some(c) if c == command => {}
                Some(c) => {
                    anyhow::bail!("{} holds a `rally {c}` run, not `rally {command}`; {hint}", path.display())
                }
                None if path.is_file() => anyhow::bail!("{} is a file, not a run directory", path.display()),
                None if !empty => anyhow::bail!(
                    "{} is not empty and is not a rally run directory (no {}); {hint}",
                    path.display(),
                    Self::MARKER
                ),
                None => {}
            }
        }
        let dir = Self::create(path)?;
        if marked_command(dir.path()).as_deref() != Some(command) {
            dir.write(Self::MARKER, format!("command = {command:?}\n").as_bytes())?;
        }
        Ok(dir)
    }

    /// Creates `path` (and its parents) if needed; an existing directory is reused and its files
    /// are overwritten. The commands go through [`RunDir::claim`], which checks what is there.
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

/// What an earlier eval run in a directory computed: its `results.json`'s config hash and the
/// seeds of its episodes (a shard's are a subset of the run's).
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct RunIdentity {
    /// `config_hash` of `results.json` ([`Config::results_hash`]).
    pub config_hash: String,
    /// The episode seeds, in the file's order.
    pub seeds: Vec<u64>,
}

impl RunIdentity {
    /// Reads the identity of the eval run whose `results.json` is in `dir`: `Ok(None)` when there
    /// is none, an error naming the file when it cannot be read as one.
    pub fn of_dir(dir: &Path) -> anyhow::Result<Option<Self>> {
        let file = dir.join(RunDir::RESULTS);
        if !file.exists() {
            return Ok(None);
        }
        let bad = || format!("{} is not the results of an eval run", file.display());
        let text = fs::read_to_string(&file).with_context(bad)?;
        let value: serde_json::Value = serde_json::from_str(&text).with_context(bad)?;
        let config_hash = value.get("config_hash").and_then(|h| h.as_str()).with_context(bad)?.to_string();
        let seeds = value
            .get("episodes")
            .and_then(|e| e.as_array())
            .with_context(bad)?
            .iter()
            .map(|e| e.get("seed").and_then(serde_json::Value::as_u64))
            .collect::<Option<Vec<u64>>>()
            .with_context(bad)?;
        Ok(Some(Self { config_hash, seeds }))
    }

    /// Whether a run of `self` may write into `dir`: yes when `dir` holds no results, or the
    /// results of this same run (same config hash and episodes: then the run is simply repeated,
    /// and `Ok(true)` says so); an earlier run of another configuration or other episodes is
    /// refused with both hashes unless `force`, so no result is replaced silently.
    pub fn may_write_into(&self, dir: &Path, force: bool) -> anyhow::Result<bool> {
        let earlier = match Self::of_dir(dir) {
            Ok(e) => e,
            Err(_) if force => return Ok(false),
            Err(e) => anyhow::bail!("{e:#}; choose another --out, or pass --force to replace it"),
        };
        match earlier {
            None => Ok(false),
            Some(e) if e == *self => Ok(true),
            Some(_) if force => Ok(false),
            Some(e) => {
                let what = if e.config_hash == self.config_hash {
                    format!(
                        "the same configuration (config hash {}) but other episodes ({} there, {} here)",
                        e.config_hash,
                        e.seeds.len(),
                        self.seeds.len()
                    )
                } else {
                    format!("config hash {}, this run's is {}", e.config_hash, self.config_hash)
                };
                anyhow::bail!(
                    "{} holds an earlier eval run ({what}); choose another --out, or pass --force to replace it",
                    dir.display()
                )
            }
        }
    }
}

/// The command named by the marker of `dir`, if it has a readable one.
fn marked_command(dir: &Path) -> Option<String> {
    let text = fs::read_to_string(dir.join(RunDir::MARKER)).ok()?;
    let table: toml::Table = toml::from_str(&text).ok()?;
    table.get("command")?.as_str().map(str::to_string)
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

    #[test]
    fn a_run_directory_is_claimed_only_by_its_own_command_unless_forced() {
        let root = tempfile::tempdir().unwrap();
        let out = root.path().join("run");
        RunDir::claim(&out, "eval", false).unwrap();
        fs::write(out.join("results.json"), b"{}").unwrap();
        // The same command again (a re-run, a resume) is fine; another command is refused.
        RunDir::claim(&out, "eval", false).unwrap();
        let e = RunDir::claim(&out, "train-rmix", false).unwrap_err().to_string();
        assert!(
            e.contains("holds a `rally eval` run, not `rally train-rmix`") && e.contains("--force"),
            "{e}"
        );
        // A foreign non-empty directory is refused; an empty one is taken.
        let foreign = root.path().join("photos");
        fs::create_dir_all(&foreign).unwrap();
        RunDir::claim(&foreign, "eval", false).unwrap();
        let other = root.path().join("notes");
        fs::create_dir_all(&other).unwrap();
        fs::write(other.join("todo.txt"), b"x").unwrap();
        let e = RunDir::claim(&other, "eval", false).unwrap_err().to_string();
        assert!(e.contains("is not empty and is not a rally run directory"), "{e}");
        // --force takes it and marks it, leaving what was there.
        RunDir::claim(&other, "eval", true).unwrap();
        assert!(other.join("todo.txt").exists());
        RunDir::claim(&other, "eval", false).unwrap();
        RunDir::claim(&out, "train-rmix", true).unwrap();
        RunDir::claim(&out, "train-rmix", false).unwrap();
    }
}
