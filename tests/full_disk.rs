//! A full disk (issue 37): a run directory on a tiny tmpfs that fills up mid-run. Each command
//! that writes stops in one `rally:` line naming the path, leaves no half-written result (no
//! results file and no checkpoint set that is not whole), and once space is back (the tmpfs grown
//! in place, its files kept) the same command, or its `--resume`, ends with the same bytes as a
//! run that never met a full disk. Mounting needs root (CAP_SYS_ADMIN); where it is not allowed
//! the test says SKIPPED and why.

use std::fs;
use std::path::{Path, PathBuf};
use std::process::Command;

use crate::support::{ok, rally, streams};

/// A tmpfs mounted on a fresh directory, unmounted when dropped.
struct Tiny {
    dir: tempfile::TempDir,
}

impl Tiny {
    /// A tmpfs of `kib` KiB, or why it cannot be mounted here.
    fn mount(kib: usize) -> Result<Self, String> {
        let dir = tempfile::tempdir().map_err(|e| e.to_string())?;
        let out = Command::new("mount")
            .args(["-t", "tmpfs", "-o", &format!("size={kib}k"), "tmpfs"])
            .arg(dir.path())
            .output()
            .map_err(|e| format!("cannot run mount: {e}"))?;
        if !out.status.success() {
            return Err(format!(
                "mount -t tmpfs is not allowed here: {}",
                String::from_utf8_lossy(&out.stderr).trim()
            ));
        }
        Ok(Self { dir })
    }

    fn path(&self) -> &Path {
        self.dir.path()
    }

    /// Space is back: the tmpfs grown to 64 MiB, its files kept.
    fn grow(&self) {
        let out =
            Command::new("mount").args(["-o", "remount,size=65536k"]).arg(self.path()).output().unwrap();
        assert!(out.status.success(), "remount: {}", streams(&out));
    }
}

impl Drop for Tiny {
    fn drop(&mut self) {
        let _ = Command::new("umount").arg(self.dir.path()).status();
    }
}

/// Runs `args` (with `OUT` standing for `out`), asserting the full-disk failure: exit 2, one
/// `rally:` line naming a path under `out`.
fn fails_on_full_disk(cwd: &Path, args: &[&str], out: &Path) {
    let o = out.display().to_string();
    let args: Vec<&str> = args.iter().map(|a| if *a == "OUT" { o.as_str() } else { a }).collect();
    let r = rally(cwd, &args);
    let stderr = String::from_utf8_lossy(&r.stderr).to_string();
    assert_eq!(r.status.code(), Some(2), "{args:?} on a full disk: {}", streams(&r));
    let lines: Vec<&str> = stderr.trim().lines().collect();
    assert!(lines.len() == 1 && lines[0].starts_with("rally: "), "{args:?}: not one line: {stderr}");
    assert!(lines[0].contains(&o), "{args:?}: the error does not name the path: {stderr}");
}

/// Every file under `dir`, relative, sorted.
fn files(dir: &Path) -> Vec<PathBuf> {
    let mut out = Vec::new();
    let mut stack = vec![dir.to_path_buf()];
    while let Some(d) = stack.pop() {
        for e in fs::read_dir(&d).unwrap() {
            let p = e.unwrap().path();
            if p.is_dir() { stack.push(p) } else { out.push(p.strip_prefix(dir).unwrap().to_path_buf()) }
        }
    }
    out.sort();
    out
}

fn skip(why: &str) {
    eprintln!("full_disk: SKIPPED: {why}");
}

#[test]
fn an_eval_that_fills_the_disk_stops_in_one_line_and_reruns_to_the_same_results() {
    let tiny = match Tiny::mount(64) {
        Ok(t) => t,
        Err(why) => return skip(&why),
    };
    let cwd = tempfile::tempdir().unwrap();
    let run = ["eval", "--episodes", "3", "--agents", "3", "--set", "episode.steps=200", "--quiet"];
    let args = [&run[..], &["--record", "--out", "OUT"]].concat();
    let out = tiny.path().join("run");
    fails_on_full_disk(cwd.path(), &args, &out);
    assert!(!out.join("results.json").exists(), "results.json written on a full disk");
    tiny.grow();
    let o = out.display().to_string();
    ok(cwd.path(), &[&run[..], &["--record", "--out", &o]].concat());
    let reference = cwd.path().join("reference");
    ok(cwd.path(), &[&run[..], &["--record", "--out", reference.to_str().unwrap()]].concat());
    assert_eq!(files(&out), files(&reference), "other files than an uninterrupted run's");
    for f in files(&reference).iter().filter(|f| f.extension().is_some_and(|e| e == "json" || e == "mcap")) {
        assert_eq!(
            fs::read(out.join(f)).unwrap(),
            fs::read(reference.join(f)).unwrap(),
            "{} differs",
            f.display()
        );
    }
}

#[test]
fn a_training_that_fills_the_disk_keeps_a_whole_checkpoint_and_resumes_to_the_same_network() {
    let cwd = tempfile::tempdir().unwrap();
    let train = [
        "train-rmix",
        "--quiet",
        "--set",
        "rmix.t_max=600",
        "--set",
        "rmix.test_interval=200",
        "--set",
        "rmix.test_nepisode=2",
        "--set",
        "rmix.buffer_size=500",
        "--set",
        "rmix.batch_size=32",
        "--set",
        "episode.steps=200",
    ];
    let reference = cwd.path().join("reference");
    ok(cwd.path(), &[&train[..], &["--out", reference.to_str().unwrap()]].concat());
    // A checkpoint set is ~1.9 MB (weights, target, optimiser, buffer): the first fails at 1.5 MB,
    // a later one at 3 MB (the first set whole in the directory, the second staged beside it).
    for kib in [1500, 3000] {
        let tiny = match Tiny::mount(kib) {
            Ok(t) => t,
            Err(why) => return skip(&why),
        };
        let out = tiny.path().join("rmix");
        fails_on_full_disk(cwd.path(), &[&train[..], &["--out", "OUT"]].concat(), &out);
        assert!(!out.join(".staging").exists(), "{kib} KiB: the staged set was left behind");
        let whole = out.join("train_state.json").is_file();
        for f in ["rmix.safetensors", "rmix.toml", "rmix.target.safetensors", "rmix.adam.safetensors"] {
            assert_eq!(out.join(f).is_file(), whole, "{kib} KiB: {f} without the whole set");
        }
        assert_eq!(whole, kib == 3000, "{kib} KiB: which save failed");
        tiny.grow();
        let o = out.display().to_string();
        // Resume from the whole set, or (no set yet) start over: the same network either way.
        let again: Vec<&str> = if whole {
            vec!["train-rmix", "--quiet", "--resume", "--out", &o]
        } else {
            [&train[..], &["--out", &o]].concat()
        };
        ok(cwd.path(), &again);
        for f in ["rmix.safetensors", "rmix.target.safetensors", "rmix.adam.safetensors"] {
            assert_eq!(
                fs::read(out.join(f)).unwrap(),
                fs::read(reference.join(f)).unwrap(),
                "{kib} KiB: {f}"
            );
        }
    }
}
