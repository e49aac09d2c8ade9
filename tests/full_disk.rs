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

/// A command that writes, as [`fills_the_disk_and_continues`] runs it.
struct Writer {
    /// The command, with `OUT` for its run directory.
    args: &'static [&'static str],
    /// The file that says a whole checkpoint is in the directory, for a trainer: then the run
    /// continues with `resume` (the directory appended), else the command runs again as it was.
    checkpoint: Option<&'static str>,
    /// The continuation, with `OUT` for the directory.
    resume: &'static [&'static str],
    /// Files whose bytes hold wall-clock times or the run's own history (not compared).
    volatile: &'static [&'static str],
    /// Files the command reads, written into its working directory first.
    inputs: &'static [(&'static str, &'static str)],
}

/// A two-arm sweep of short episodes with a figure.
const SWEEP: &str = r#"
name = "two"
episodes = 2
seed = 40
baseline = "rules"
metrics = ["reward", "threat_time"]
set = ["episode.steps=100"]

[[arms]]
name = "rules"
policy = "rules"

[[arms]]
name = "rally"
policy = "rally"
roles = 2

[[figures]]
kind = "box"
metrics = ["reward"]
"#;

/// The space `dir`'s files take on a tmpfs (whole pages), in KiB.
fn footprint_kib(dir: &Path) -> u64 {
    files(dir).iter().map(|f| fs::metadata(dir.join(f)).unwrap().len().div_ceil(4096) * 4).sum()
}

/// The run of `w` on a tmpfs of 60% of what an uninterrupted run writes stops in one line naming
/// the path, leaves every JSON file whole and no staged or temporary file, and once space is back
/// ends (continued or re-run) with the same bytes as the uninterrupted run in every file but the
/// volatile ones.
fn fills_the_disk_and_continues(w: &Writer) -> Result<(), String> {
    let cwd = tempfile::tempdir().unwrap();
    let with = |args: &[&str], out: &Path| -> Vec<String> {
        let o = out.display().to_string();
        args.iter().map(|a| if *a == "OUT" { o.clone() } else { a.to_string() }).collect()
    };
    let run_ok = |args: Vec<String>| {
        let a: Vec<&str> = args.iter().map(String::as_str).collect();
        ok(cwd.path(), &a);
    };
    for (name, text) in w.inputs {
        fs::write(cwd.path().join(name), text).unwrap();
    }
    let reference = cwd.path().join("reference");
    run_ok(with(w.args, &reference));
    let kib = (footprint_kib(&reference) * 6 / 10).max(64) as usize;
    let tiny = Tiny::mount(kib)?;
    let out = tiny.path().join("run");
    fails_on_full_disk(cwd.path(), w.args, &out);
    for f in files(&out) {
        let name = f.display().to_string();
        // A recorder's `.mcap.partial` is an episode in progress, which a resume runs again.
        let stray =
            name.contains(".staging") || (name.ends_with(".partial") && !name.ends_with(".mcap.partial"));
        assert!(!stray, "{kib} KiB: {name} left behind");
        if f.extension().is_some_and(|e| e == "json") {
            let text = fs::read_to_string(out.join(&f)).unwrap();
            assert!(
                serde_json::from_str::<serde_json::Value>(&text).is_ok(),
                "{kib} KiB: {name} is half-written"
            );
        }
    }
    tiny.grow();
    let whole = w.checkpoint.is_some_and(|c| out.join(c).is_file());
    run_ok(with(if whole { w.resume } else { w.args }, &out));
    let compared: Vec<PathBuf> =
        files(&reference).into_iter().filter(|f| !w.volatile.iter().any(|v| f.ends_with(v))).collect();
    for f in &compared {
        let (a, b) = (fs::read(out.join(f)), fs::read(reference.join(f)).unwrap());
        assert!(
            a.is_ok_and(|a| a == b),
            "{kib} KiB ({}): {} differs",
            if whole { "resumed" } else { "re-run" },
            f.display()
        );
    }
    Ok(())
}

#[test]
fn every_other_command_that_writes_survives_a_full_disk() {
    const STEPS: &str = "episode.steps=200";
    let writers = [
        Writer {
            args: &[
                "collect-gpt",
                "--episodes",
                "2",
                "--llm",
                "rules",
                "--agents",
                "4",
                "--set",
                STEPS,
                "--quiet",
                "--out",
                "OUT",
            ],
            checkpoint: Some("config.toml"),
            resume: &["collect-gpt", "--resume", "--quiet", "--out", "OUT"],
            volatile: &["collect.json"],
            inputs: &[],
        },
        Writer {
            args: &["experiment", "two.toml", "-q", "--out", "OUT"],
            checkpoint: None,
            resume: &[],
            volatile: &[],
            inputs: &[("two.toml", SWEEP)],
        },
        Writer {
            args: &[
                "train-mappo",
                "--quiet",
                "--set",
                "mappo.updates=4",
                "--set",
                "mappo.test_interval=2",
                "--set",
                "mappo.episodes_per_update=2",
                "--set",
                "mappo.test_episodes=2",
                "--set",
                STEPS,
                "--set",
                "mappo.jobs=1",
                "--out",
                "OUT",
            ],
            checkpoint: Some("train_state.json"),
            resume: &["train-mappo", "--quiet", "--resume", "--out", "OUT"],
            volatile: &["train_state.json"],
            inputs: &[],
        },
        Writer {
            args: &[
                "train-pursuer",
                "--quiet",
                "--steps",
                "800",
                "--set",
                "ppo.envs=2",
                "--set",
                "ppo.checkpoint_every=1",
                "--set",
                STEPS,
                "--set",
                "ppo.minibatch=200",
                "--set",
                "ppo.jobs=1",
                "--out",
                "OUT",
            ],
            checkpoint: Some("progress.json"),
            resume: &["train-pursuer", "--quiet", "--resume", "OUT"],
            volatile: &[],
            inputs: &[],
        },
    ];
    for w in &writers {
        if let Err(why) = fills_the_disk_and_continues(w) {
            return skip(&why);
        }
    }
}
