//! Corrupt files (issue 37): real episode logs and checkpoints truncated and bit-flipped at many
//! offsets, then read by the commands that take them (`rally replay`, `rally train-rmix
//! --offline`, `rally eval` with a named network or pursuer). Each must end in exit 0 (a correct read of what is intact: a log cut
//! short replays as far as it reads) or in exit 2 with one `rally:` line naming the file; never a
//! panic, an abort or a hang.

use std::fs;
use std::path::{Path, PathBuf};
use std::time::Duration;

use crate::support::{ok, run_limited};

/// A read that takes longer hangs (each command here takes well under a second).
const LIMIT: Duration = Duration::from_secs(30);

/// Offsets spread over `len` bytes: the first and last bytes, and `n` evenly in between.
fn offsets(len: usize, n: usize) -> Vec<usize> {
    let mut v: Vec<usize> = (0..8).chain(len.saturating_sub(8)..len).collect();
    v.extend((1..n).map(|k| k * len / n));
    v.sort_unstable();
    v.dedup();
    v.retain(|&o| o < len);
    v
}

/// How `rally ARGS` ended, or why that is not acceptable.
fn outcome(dir: &Path, args: &[&str], file: &Path) -> Result<bool, String> {
    let (code, stderr) = run_limited(dir, args, LIMIT)?;
    let lines: Vec<&str> = stderr.trim().lines().collect();
    let name = file.file_name().unwrap().to_string_lossy().to_string();
    match code {
        Some(0) => Ok(true),
        Some(2) if lines.len() == 1 && lines[0].starts_with("rally: ") && lines[0].contains(&name) => {
            Ok(false)
        }
        Some(2) => Err(format!("{args:?}: exit 2 without one `rally:` line naming {name}: {stderr:?}")),
        code => Err(format!("{args:?}: exit {code:?} (a panic or a signal): {}", stderr.trim())),
    }
}

/// Every truncation and bit flip of `original` at the offsets, written to `damaged` and read by
/// `args`; returns (reads that succeeded, refusals) or the failures.
fn damage(
    dir: &Path,
    original: &[u8],
    damaged: &Path,
    args: &[&str],
    n: usize,
) -> (usize, usize, Vec<String>) {
    damage_fresh(dir, original, damaged, args, n, None)
}

/// [`damage`], removing the directory `fresh` (a command's output) before every run.
fn damage_fresh(
    dir: &Path,
    original: &[u8],
    damaged: &Path,
    args: &[&str],
    n: usize,
    fresh: Option<&Path>,
) -> (usize, usize, Vec<String>) {
    let (mut read, mut refused, mut failures) = (0, 0, Vec::new());
    for o in offsets(original.len(), n) {
        let mut flipped = original.to_vec();
        flipped[o] ^= 0x5a;
        for (what, bytes) in [("truncated", &original[..o]), ("flipped", &flipped[..])] {
            fs::write(damaged, bytes).unwrap();
            if let Some(f) = fresh {
                let _ = fs::remove_dir_all(f);
            }
            match outcome(dir, args, damaged) {
                Ok(true) => read += 1,
                Ok(false) => refused += 1,
                Err(e) => failures.push(format!("{what} at {o} of {}: {e}", original.len())),
            }
        }
    }
    (read, refused, failures)
}

#[test]
fn damaged_episode_logs_replay_what_is_intact_or_fail_in_one_line() {
    let tmp = tempfile::tempdir().unwrap();
    let run = ["eval", "--episodes", "1", "--agents", "3", "--set", "episode.steps=120", "--quiet"];
    ok(tmp.path(), &[&run[..], &["--record", "logs", "--out", "run"]].concat());
    let log: PathBuf = fs::read_dir(tmp.path().join("logs")).unwrap().next().unwrap().unwrap().path();
    let original = fs::read(&log).unwrap();
    let damaged = tmp.path().join("damaged.mcap");
    let path = damaged.to_str().unwrap().to_string();
    let (read, refused, failures) = damage(tmp.path(), &original, &damaged, &["replay", &path], 60);
    eprintln!(
        "{} damaged copies of a {}-byte log: {read} replayed, {refused} refused",
        read + refused,
        original.len()
    );
    assert!(failures.is_empty(), "{} failures:\n{}", failures.len(), failures.join("\n"));
    // Both outcomes occur: a cut after the header replays as far as it reads, a broken header
    // or chunk is refused.
    assert!(read > 0 && refused > 0, "read {read}, refused {refused}");
}

#[test]
fn damaged_checkpoints_are_refused_in_one_line_naming_the_file() {
    let tmp = tempfile::tempdir().unwrap();
    let models = Path::new(env!("CARGO_MANIFEST_DIR")).join("models");
    // (checkpoint, its policy flags) for each loader: the MAPPO network, the QMIX-style goal
    // network, the RMIX role network, the PPO pursuer.
    let cases: [(&str, &str, &[&str]); 4] = [
        ("mappo", "policy.mappo_checkpoint", &["--policy", "mappo"]),
        ("rmix", "policy.rmix_checkpoint", &["--policy", "rally", "--roles-from", "rmix"]),
        ("cihrl", "policy.cihrl_checkpoint", &["--policy", "cihrl"]),
        ("pursuer", "pursuer.checkpoint", &[]),
    ];
    for (name, key, flags) in cases {
        // The network file beside its config (the loaders read NAME.toml next to it).
        let dir = tmp.path().join(name);
        fs::create_dir_all(&dir).unwrap();
        let toml = models.join(format!("{name}.toml"));
        if toml.is_file() {
            fs::copy(&toml, dir.join(format!("{name}.toml"))).unwrap();
        }
        let original = fs::read(models.join(format!("{name}.safetensors"))).unwrap();
        let damaged = dir.join(format!("{name}.safetensors"));
        let set = format!("{key}=\"{}\"", damaged.display());
        let mut args = vec!["eval", "--episodes", "1", "--set", "episode.steps=10", "--quiet", "--force"];
        args.extend_from_slice(&["--out", "ev", "--set", &set]);
        args.extend_from_slice(flags);
        let (read, refused, failures) = damage(tmp.path(), &original, &damaged, &args, 40);
        eprintln!(
            "{name}: {} damaged copies of {} bytes: {read} loaded, {refused} refused",
            read + refused,
            original.len()
        );
        assert!(failures.is_empty(), "{name}: {} failures:\n{}", failures.len(), failures.join("\n"));
        assert!(refused > 0, "{name}: no damage was noticed");
        // The undamaged file still loads.
        fs::write(&damaged, &original).unwrap();
        assert_eq!(outcome(tmp.path(), &args, &damaged), Ok(true), "{name}: the intact copy does not load");
    }
}

#[test]
fn damaged_logs_given_to_train_rmix_offline_are_read_or_refused_in_one_line() {
    let tmp = tempfile::tempdir().unwrap();
    let steps = "episode.steps=100";
    let run = ["eval", "--policy", "rally", "--episodes", "1", "--set", steps, "--quiet"];
    ok(tmp.path(), &[&run[..], &["--record", "logs", "--out", "run"]].concat());
    let log: PathBuf = fs::read_dir(tmp.path().join("logs")).unwrap().next().unwrap().unwrap().path();
    let original = fs::read(&log).unwrap();
    // The damaged copy alone in its directory, given as the offline logs of a tiny training.
    fs::create_dir_all(tmp.path().join("damaged")).unwrap();
    let damaged = tmp.path().join("damaged/episode.mcap");
    let mut args = vec!["train-rmix", "--offline", "damaged", "--out", "tr", "--quiet"];
    for set in ["rmix.t_max=1", "rmix.test_interval=1", "rmix.test_nepisode=1", "rmix.batch_size=1"] {
        args.extend(["--set", set]);
    }
    args.extend(["--set", steps]);
    let tr = tmp.path().join("tr");
    let (read, refused, failures) = damage_fresh(tmp.path(), &original, &damaged, &args, 24, Some(&tr));
    eprintln!(
        "{} damaged copies of a {}-byte log given to train-rmix --offline: {read} trained, {refused} refused",
        read + refused,
        original.len()
    );
    assert!(failures.is_empty(), "{} failures:\n{}", failures.len(), failures.join("\n"));
    assert!(refused > 0, "no damage was noticed");
    fs::write(&damaged, &original).unwrap();
    let _ = fs::remove_dir_all(&tr);
    assert_eq!(outcome(tmp.path(), &args, &damaged), Ok(true), "the intact log does not train");
}
