//! One setup for every command: `pursuer.checkpoint` is played by an evaluation, an experiment
//! arm, a teacher collection and a training run alike, and a checkpoint that does not load fails
//! each of them before its first episode.
//!
//! Once, only `rally eval` read `pursuer.checkpoint`; the other commands silently played the
//! shipped pursuer. The independent fact used here: the shipped checkpoint written to a file and
//! named by path plays exactly as the built-in one, and an untrained network (other weights, the
//! same shape) plays differently.

use std::fs;
use std::path::{Path, PathBuf};
use std::sync::Arc;
use std::sync::atomic::AtomicBool;

use rally::config::Config;
use rally::learn::PpoTrainer;
use rally::llm::BackendKind;
use rally::policy::{ActionKind, BUILTIN_CONFIG, BUILTIN_WEIGHTS, PolicyKind};
use rally::record::EpisodeLog;
use rally::rng::{Stream, substream};
use rally::runner::experiment::{PairRecord, pair_path};
use rally::runner::{CollectOptions, EvalOptions, QTrainOptions, collect, evaluate, finished_logs, train_q};

use crate::support::rally;

/// Short episodes of 6 UAVs, the rules-backend `rally` policy, two seeds.
fn small() -> Config {
    let mut c = Config { seed: 21, ..Config::default() };
    c.uav.count = 6;
    c.episode.steps = 120;
    c.eval.episodes = 2;
    c.eval.jobs = 1;
    c.policy.kind = PolicyKind::Rally;
    c.llm.backend = BackendKind::Rules;
    c
}

/// The shipped checkpoint written to `dir` (the same bytes as the built-in one).
fn shipped_copy(dir: &Path) -> PathBuf {
    let path = dir.join("shipped.safetensors");
    fs::write(&path, BUILTIN_WEIGHTS).unwrap();
    fs::write(dir.join("shipped.toml"), BUILTIN_CONFIG).unwrap();
    path
}

/// An untrained pursuer of the shipped shape, with its config beside it.
fn untrained(dir: &Path) -> PathBuf {
    let cfg = Config::default();
    let trainer = PpoTrainer::new(&cfg.ppo, substream(99, Stream::Learn, 0)).unwrap();
    let path = dir.join("untrained.safetensors");
    trainer.net.save(&path).unwrap();
    fs::write(dir.join("untrained.toml"), cfg.to_toml_string()).unwrap();
    path
}

/// A checkpoint whose config names another network shape than its weights have.
fn mismatched(dir: &Path) -> PathBuf {
    let path = dir.join("mismatched.safetensors");
    fs::write(&path, BUILTIN_WEIGHTS).unwrap();
    let mut cfg = Config::default();
    cfg.ppo.net.hidden = vec![8];
    fs::write(dir.join("mismatched.toml"), cfg.to_toml_string()).unwrap();
    path
}

fn with_checkpoint(path: &Path) -> Config {
    let mut c = small();
    c.pursuer.checkpoint = path.to_str().unwrap().to_string();
    c
}

fn rewards(cfg: &Config) -> Vec<f64> {
    evaluate(cfg, &EvalOptions { quiet: true }).unwrap().episodes.iter().map(|e| e.reward).collect()
}

#[test]
fn an_evaluation_plays_the_named_checkpoint() {
    let dir = tempfile::tempdir().unwrap();
    let builtin = rewards(&small());
    assert_eq!(rewards(&with_checkpoint(&shipped_copy(dir.path()))), builtin);
    assert_ne!(rewards(&with_checkpoint(&untrained(dir.path()))), builtin);
    let err = evaluate(&with_checkpoint(&mismatched(dir.path())), &EvalOptions { quiet: true }).unwrap_err();
    assert!(format!("{err:#}").contains("pursuer.checkpoint"), "{err:#}");
}

/// The rewards of a one-arm sweep run through `rally experiment` (None: it failed).
fn sweep(dir: &Path, name: &str, checkpoint: &Path) -> Option<Vec<f64>> {
    let spec = format!(
        r#"
name = "{name}"
episodes = 2
seed = 21
baseline = "a"
metrics = ["reward"]
set = ["episode.steps=120", "uav.count=6", 'llm.backend="rules"', 'pursuer.checkpoint="{}"']

[[arms]]
name = "a"
policy = "rally"
"#,
        checkpoint.display()
    );
    // Not NAME.toml: that is the config beside the checkpoint NAME.safetensors.
    fs::write(dir.join(format!("sweep-{name}.toml")), spec).unwrap();
    let file = format!("sweep-{name}.toml");
    let out = rally(dir, &["experiment", &file, "--out", name, "--jobs", "1", "-q"]);
    if !out.status.success() {
        assert_eq!(out.status.code(), Some(2), "{}", String::from_utf8_lossy(&out.stderr));
        let stderr = String::from_utf8_lossy(&out.stderr);
        assert!(stderr.contains("pursuer.checkpoint"), "{stderr}");
        assert_eq!(stderr.trim().lines().count(), 1, "{stderr}");
        // Nothing ran: no episode result on disk.
        let episodes = dir.join(name).join("episodes").join("a");
        let ran = fs::read_dir(&episodes).map(|d| d.count()).unwrap_or(0);
        assert_eq!(ran, 0, "{} holds episode results", episodes.display());
        return None;
    }
    let pairs = (21..23u64).map(|seed| {
        let rec: PairRecord =
            serde_json::from_slice(&fs::read(pair_path(&dir.join(name), "a", seed)).unwrap()).unwrap();
        rec.metrics["reward"]
    });
    Some(pairs.collect())
}

#[test]
fn an_experiment_arm_plays_the_named_checkpoint() {
    let dir = tempfile::tempdir().unwrap();
    let eval_untrained = rewards(&with_checkpoint(&untrained(dir.path())));
    assert_eq!(sweep(dir.path(), "untrained", &untrained(dir.path())).unwrap(), eval_untrained);
    assert_eq!(sweep(dir.path(), "shipped", &shipped_copy(dir.path())).unwrap(), rewards(&small()));
    assert_eq!(sweep(dir.path(), "mismatched", &mismatched(dir.path())), None);
}

/// The episode rewards a collection of `cfg` logged, by seed.
fn collected(cfg: &Config, dir: &Path) -> anyhow::Result<Vec<f64>> {
    let opts = CollectOptions {
        dir: dir.to_path_buf(),
        resume: false,
        progress_every: None,
        stop: Arc::new(AtomicBool::new(false)),
    };
    collect(cfg, &opts)?;
    let logs = finished_logs(&dir.join("episodes"))?;
    Ok(logs.values().map(|p| EpisodeLog::read(p).unwrap().end.unwrap().reward).collect())
}

#[test]
fn a_collection_plays_the_named_checkpoint() {
    let dir = tempfile::tempdir().unwrap();
    let cfg = with_checkpoint(&untrained(dir.path()));
    assert_eq!(collected(&cfg, &dir.path().join("c1")).unwrap(), rewards(&cfg));
    assert_ne!(rewards(&cfg), rewards(&small()));
    let bad = dir.path().join("c2");
    let err = collected(&with_checkpoint(&mismatched(dir.path())), &bad).unwrap_err();
    assert!(format!("{err:#}").contains("pursuer.checkpoint"), "{err:#}");
    let logs = fs::read_dir(bad.join("episodes")).map(|d| d.count()).unwrap_or(0);
    assert_eq!(logs, 0, "a failed setup left episode logs");
}

#[test]
fn a_training_run_plays_the_named_checkpoint() {
    let dir = tempfile::tempdir().unwrap();
    let train = |cfg: &Config, out: &str| {
        let mut c = cfg.clone();
        c.policy.roles = 3;
        c.rmix.t_max = 40;
        c.rmix.test_nepisode = 1;
        c.rmix.test_interval = 40;
        c.rmix.batch_size = 8;
        let opts = QTrainOptions {
            kind: Some(ActionKind::Roles),
            out: dir.path().join(out),
            offline: Vec::new(),
            resume: false,
            verbose: false,
        };
        train_q(&c, &opts)
    };
    let builtin = train(&small(), "builtin").unwrap();
    let copy = train(&with_checkpoint(&shipped_copy(dir.path())), "copy").unwrap();
    let other = train(&with_checkpoint(&untrained(dir.path())), "other").unwrap();
    assert_eq!(copy.random_return, builtin.random_return);
    assert_eq!(copy.final_return, builtin.final_return);
    assert_ne!(other.random_return, builtin.random_return);
    let err = train(&with_checkpoint(&mismatched(dir.path())), "bad").unwrap_err();
    assert!(format!("{err:#}").contains("pursuer.checkpoint"), "{err:#}");
    assert!(!dir.path().join("bad").join("metrics.csv").exists(), "a failed setup trained");
}

#[test]
fn a_checkpoint_named_for_a_pursuer_that_plays_none_is_refused() {
    let dir = tempfile::tempdir().unwrap();
    let out = rally(
        dir.path(),
        &[
            "eval",
            "--episodes",
            "1",
            "--set",
            "pursuer.kind=\"greedy\"",
            "--set",
            "pursuer.checkpoint=\"x.safetensors\"",
        ],
    );
    assert_eq!(out.status.code(), Some(2));
    let stderr = String::from_utf8_lossy(&out.stderr);
    assert!(stderr.contains("pursuer.checkpoint") && stderr.contains("ppo"), "{stderr}");
    assert_eq!(stderr.trim().lines().count(), 1, "{stderr}");
}
