//! `rally experiment`: a two-arm sweep end to end through the binary, common random numbers, and
//! resumption that skips finished (arm, seed) pairs; the same for a training sweep (`train =
//! "rmix"`), whose finished runs are skipped and whose unfinished ones continue.

use std::fs;
use std::path::Path;

use crate::support::{json, rally, streams};

use rally::env::SwarmEnv;
use rally::runner::experiment::{CliLayers, ExperimentSpec, PairRecord, pair_path};

const SWEEP: &str = r#"
name = "two"
description = "rules vs rally on short episodes"
episodes = 2
seed = 40
baseline = "rules"
metrics = ["reward", "threat_time", "collisions"]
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

[[figures]]
kind = "curve"
x = "policy.roles"
metrics = ["reward"]
"#;

#[test]
fn a_two_arm_sweep_writes_the_report_figures_and_resumes_only_what_is_missing() {
    let dir = tempfile::tempdir().unwrap();
    fs::write(dir.path().join("two.toml"), SWEEP).unwrap();
    let out = rally(dir.path(), &["experiment", "two.toml", "--out", "run", "--jobs", "2", "-q"]);
    assert!(out.status.success(), "{}", streams(&out));
    let stdout = String::from_utf8_lossy(&out.stdout);
    assert!(stdout.contains("2 arms, 4 episodes run, 0 resumed"), "{}", streams(&out));
    let run = dir.path().join("run");
    let results: serde_json::Value =
        serde_json::from_slice(&fs::read(run.join("results.json")).unwrap()).unwrap();
    let arms = results["arms"].as_array().unwrap();
    let names: Vec<&str> = arms.iter().map(|a| a["name"].as_str().unwrap()).collect();
    assert_eq!(names, ["rules", "rally"]);
    // Common random numbers: both arms ran seeds 40 and 41.
    for a in arms {
        assert_eq!(a["seeds"], serde_json::json!([40, 41]));
    }
    let paired = results["paired"].as_array().unwrap();
    assert_eq!(paired.len(), 3, "rally - rules on each of the three metrics");
    let report = fs::read_to_string(run.join("report.md")).unwrap();
    for want in ["## reward", "| rules | 2 |", "| rally | 2 |", "Paired difference (arm - rules)"] {
        assert!(report.contains(want), "report lacks {want:?}:\n{report}");
    }
    for f in [
        "box-reward.png",
        "box-reward.svg",
        "curve-reward-vs-policy.roles.png",
        "curve-reward-vs-policy.roles.svg",
    ] {
        let bytes = fs::read(run.join("figures").join(f)).unwrap();
        assert!(bytes.len() > 1000, "{f} is {} bytes", bytes.len());
    }
    assert!(fs::read_to_string(run.join("arms/rally.toml")).unwrap().contains("kind = \"rally\""));

    // Resume: drop one pair, mark another so a re-run would be visible, re-run.
    fs::remove_file(pair_path(&run, "rally", 41)).unwrap();
    let marked = pair_path(&run, "rules", 40);
    let mut rec: PairRecord = serde_json::from_slice(&fs::read(&marked).unwrap()).unwrap();
    let original = rec.metrics["reward"];
    rec.metrics.insert("reward".into(), 12345.0);
    fs::write(&marked, serde_json::to_vec(&rec).unwrap()).unwrap();
    let again = rally(dir.path(), &["experiment", "two.toml", "--out", "run", "-q"]);
    assert!(again.status.success(), "{}", streams(&again));
    assert!(
        String::from_utf8_lossy(&again.stdout).contains("1 episodes run, 3 resumed"),
        "{}",
        streams(&again)
    );
    let results: serde_json::Value =
        serde_json::from_slice(&fs::read(run.join("results.json")).unwrap()).unwrap();
    assert_eq!(results["arms"][0]["values"]["reward"][0], 12345.0, "the finished pair was not re-run");

    // A pair from another config (its hash differs) is re-run, not trusted.
    rec.config_hash = "0000".into();
    fs::write(&marked, serde_json::to_vec(&rec).unwrap()).unwrap();
    let third = rally(dir.path(), &["experiment", "two.toml", "--out", "run", "-q"]);
    assert!(
        String::from_utf8_lossy(&third.stdout).contains("1 episodes run, 3 resumed"),
        "{}",
        streams(&third)
    );
    let results: serde_json::Value =
        serde_json::from_slice(&fs::read(run.join("results.json")).unwrap()).unwrap();
    assert_eq!(results["arms"][0]["values"]["reward"][0], original);
}

#[test]
fn arms_that_differ_in_policy_start_from_identical_scenes() {
    let spec = ExperimentSpec::parse(SWEEP).unwrap();
    let arms = spec.resolve_arms(Path::new("."), &CliLayers::default(), None, None).unwrap();
    for k in 0..2u64 {
        let scene = |a: usize| {
            let cfg = &arms[a].config;
            let env = SwarmEnv::new(cfg.env(), cfg.seed + k);
            let mut s = Vec::new();
            env.state_vector(&mut s);
            s
        };
        let (a, b) = (scene(0), scene(1));
        assert!(!a.is_empty());
        assert_eq!(a, b, "seed {}: the arms see different scenes", 40 + k);
    }
}

#[test]
fn a_bad_experiment_file_is_one_line_and_exit_2() {
    let dir = tempfile::tempdir().unwrap();
    fs::write(dir.path().join("bad.toml"), "name = \"x\"\n[[arms]]\nname = \"a\"\nset = [\"uav.count=0\"]\n")
        .unwrap();
    let out = rally(dir.path(), &["experiment", "bad.toml"]);
    assert_eq!(out.status.code(), Some(2), "{}", streams(&out));
    let err = String::from_utf8_lossy(&out.stderr);
    assert_eq!(err.trim().lines().count(), 1, "{err}");
    assert!(err.contains("bad.toml") && err.contains("arm `a`") && err.contains("uav.count"), "{err}");
    let missing = rally(dir.path(), &["experiment", "nope.toml"]);
    assert_eq!(missing.status.code(), Some(2));
    assert!(String::from_utf8_lossy(&missing.stderr).contains("nope.toml"));
}

#[test]
fn every_shipped_experiment_parses_and_resolves_offline() {
    let dir = Path::new(env!("CARGO_MANIFEST_DIR")).join("configs/experiments");
    let mut seen = 0;
    for entry in fs::read_dir(&dir).unwrap() {
        let path = entry.unwrap().path();
        if path.extension().and_then(|e| e.to_str()) != Some("toml") {
            continue;
        }
        let spec = ExperimentSpec::load(&path).unwrap();
        let arms = spec.resolve_arms(&dir, &CliLayers::default(), None, None).unwrap();
        assert!(arms.len() >= 2, "{}: a comparison needs two arms", path.display());
        assert!(
            arms.iter().all(|a| a.config.llm.backend.name() == "rules"),
            "{}: offline by default",
            path.display()
        );
        seen += 1;
    }
    assert!(seen >= 8, "{seen} experiment files");
}

#[test]
fn two_shards_then_an_unsharded_pass_give_the_unsharded_results_byte_for_byte() {
    let dir = tempfile::tempdir().unwrap();
    fs::write(dir.path().join("two.toml"), SWEEP).unwrap();
    let whole = rally(dir.path(), &["experiment", "two.toml", "--out", "whole", "-q"]);
    assert!(whole.status.success(), "{}", streams(&whole));
    for shard in ["0/2", "1/2"] {
        let out = rally(dir.path(), &["experiment", "two.toml", "--out", "sharded", "--shard", shard, "-q"]);
        assert!(out.status.success(), "{}", streams(&out));
        let stdout = String::from_utf8_lossy(&out.stdout);
        assert!(stdout.contains("2 episodes run"), "{shard}: {}", streams(&out));
        // The first shard alone cannot report; the second finds every pair on disk and does.
        let first = shard == "0/2";
        assert_eq!(stdout.contains("not here yet"), first, "{}", streams(&out));
        assert_eq!(dir.path().join("sharded/results.json").exists(), !first);
    }
    let last = rally(dir.path(), &["experiment", "two.toml", "--out", "sharded", "-q"]);
    assert!(
        String::from_utf8_lossy(&last.stdout).contains("0 episodes run, 4 resumed"),
        "{}",
        streams(&last)
    );
    let read = |d: &str| fs::read(dir.path().join(d).join("results.json")).unwrap();
    assert_eq!(read("whole"), read("sharded"));
    assert_eq!(
        fs::read(dir.path().join("whole/report.md")).unwrap(),
        fs::read(dir.path().join("sharded/report.md")).unwrap()
    );
    let bad = rally(dir.path(), &["experiment", "two.toml", "--shard", "2/2"]);
    assert_eq!(bad.status.code(), Some(2), "{}", streams(&bad));
}

/// Two mixers, two training runs each: 2 decisions per 100-step episode, tests at t_env 0, 4, 8.
const TRAIN: &str = r#"
name = "mix"
train = "rmix"
train_seeds = 2
seed = 70
set = ["episode.steps=100", "rmix.t_max=8", "rmix.test_interval=4", "rmix.test_nepisode=1",
       "rmix.batch_size=4", "rmix.buffer_size=64", "rmix.updates_per_episode=2"]

[[arms]]
name = "rmix"

[[arms]]
name = "vdn"
set = ["rmix.mixer=\"vdn\""]

[[figures]]
kind = "box"
metrics = ["final_return"]
"#;

/// Every file under `dir` with its bytes and modification time.
fn snapshot(dir: &Path) -> Vec<(std::path::PathBuf, Vec<u8>, std::time::SystemTime)> {
    let mut files = Vec::new();
    for entry in fs::read_dir(dir).unwrap() {
        let path = entry.unwrap().path();
        if path.is_dir() {
            files.extend(snapshot(&path));
        } else {
            let modified = fs::metadata(&path).unwrap().modified().unwrap();
            files.push((path.clone(), fs::read(&path).unwrap(), modified));
        }
    }
    files.sort_by(|a, b| a.0.cmp(&b.0));
    files
}

#[test]
fn a_training_sweep_reports_both_mixers_skips_finished_runs_and_extends_unfinished_ones() {
    let dir = tempfile::tempdir().unwrap();
    fs::write(dir.path().join("mix.toml"), TRAIN).unwrap();
    let out = rally(dir.path(), &["experiment", "mix.toml", "--out", "run", "--jobs", "2", "-q"]);
    assert!(out.status.success(), "{}", streams(&out));
    let stdout = String::from_utf8_lossy(&out.stdout);
    assert!(
        stdout.contains("2 arms, 4 training runs run (0 continued from a checkpoint), 0 resumed"),
        "{stdout}"
    );
    let run = dir.path().join("run");
    let results = json(&run.join("results.json"));
    let arms = results["arms"].as_array().unwrap();
    let names: Vec<&str> = arms.iter().map(|a| a["name"].as_str().unwrap()).collect();
    assert_eq!(names, ["rmix", "vdn"]);
    for a in arms {
        assert_eq!(a["seeds"], serde_json::json!([70, 71]), "run k of every arm has seed 70 + k");
    }
    assert_eq!(results["paired"].as_array().unwrap().len(), 6, "vdn - rmix on each training metric");
    let runs = results["runs"].as_array().unwrap();
    let mixers: Vec<&str> = runs.iter().map(|r| r["mixer"].as_str().unwrap()).collect();
    assert_eq!(mixers, ["rmix", "rmix", "vdn", "vdn"]);
    for r in runs {
        let t: Vec<u64> =
            r["rows"].as_array().unwrap().iter().map(|row| row["t_env"].as_u64().unwrap()).collect();
        assert_eq!(t, [0, 4, 8], "{r}");
        let rows = r["rows"].as_array().unwrap();
        assert_eq!(r["metrics"]["final_return"], rows[2]["test_return"]);
    }
    // The mean curve of an arm at t_env 8 is the mean of its two runs' test returns there.
    let curve = &results["curves"][0];
    assert_eq!((curve["arm"].as_str(), curve["column"].as_str()), (Some("rmix"), Some("test_return")));
    let at8 = |k: usize| runs[k]["rows"][2]["test_return"].as_f64().unwrap();
    let mean = curve["points"][2]["mean"].as_f64().unwrap();
    assert!((mean - (at8(0) + at8(1)) / 2.0).abs() < 1e-9 * mean.abs().max(1.0), "{curve}");
    assert_eq!(curve["points"][2]["n"], 2);
    // No TD loss before the first update: the loss curve starts at the first test after it.
    let loss_x: Vec<u64> = results["curves"][1]["points"]
        .as_array()
        .unwrap()
        .iter()
        .map(|p| p["t_env"].as_u64().unwrap())
        .collect();
    assert_eq!(loss_x, [4, 8]);
    let report = fs::read_to_string(run.join("report.md")).unwrap();
    for want in [
        "Arms (training runs): rmix (2), vdn (2)",
        "## final_return",
        "| rmix | 2 |",
        "| vdn | 2 |",
        "Paired difference (arm - rmix)",
        "## Learning curves",
    ] {
        assert!(report.contains(want), "report lacks {want:?}:\n{report}");
    }
    for f in ["learning-test_return", "learning-td_loss", "box-final_return"] {
        for ext in ["png", "svg"] {
            let bytes = fs::read(run.join("figures").join(format!("{f}.{ext}"))).unwrap();
            assert!(bytes.len() > 1000, "{f}.{ext} is {} bytes", bytes.len());
        }
    }
    for f in ["rmix.safetensors", "metrics.csv", "train_state.json", "sweep.json"] {
        assert!(run.join("vdn/train-1").join(f).is_file(), "{f}");
    }

    // Again: every run is finished, nothing in a run directory is touched.
    let runs_dir = |arm: &str| run.join(arm);
    let before = [snapshot(&runs_dir("rmix")), snapshot(&runs_dir("vdn"))];
    let again = rally(dir.path(), &["experiment", "mix.toml", "--out", "run", "-q"]);
    assert!(again.status.success(), "{}", streams(&again));
    assert!(
        String::from_utf8_lossy(&again.stdout)
            .contains("0 training runs run (0 continued from a checkpoint), 4 resumed"),
        "{}",
        streams(&again)
    );
    assert_eq!(before, [snapshot(&runs_dir("rmix")), snapshot(&runs_dir("vdn"))]);
    assert_eq!(json(&run.join("results.json")), results);

    // A longer t_max continues every run from its checkpoint, exactly as a fresh longer sweep.
    let longer = ["--set", "rmix.t_max=12", "-q"];
    let cont = rally(dir.path(), &[&["experiment", "mix.toml", "--out", "run"][..], &longer].concat());
    assert!(
        String::from_utf8_lossy(&cont.stdout)
            .contains("4 training runs run (4 continued from a checkpoint), 0 resumed"),
        "{}",
        streams(&cont)
    );
    let fresh = rally(dir.path(), &[&["experiment", "mix.toml", "--out", "fresh"][..], &longer].concat());
    assert!(fresh.status.success(), "{}", streams(&fresh));
    assert_eq!(json(&run.join("results.json")), json(&dir.path().join("fresh/results.json")));

    // Another config (its hash differs) starts every run over.
    let lr = rally(dir.path(), &["experiment", "mix.toml", "--out", "run", "--set", "rmix.lr=0.001", "-q"]);
    assert!(
        String::from_utf8_lossy(&lr.stdout)
            .contains("4 training runs run (0 continued from a checkpoint), 0 resumed"),
        "{}",
        streams(&lr)
    );
}

#[test]
fn a_training_sweep_in_two_shards_reports_once_both_are_in() {
    let dir = tempfile::tempdir().unwrap();
    fs::write(dir.path().join("mix.toml"), TRAIN.replace("train_seeds = 2", "train_seeds = 1")).unwrap();
    for (shard, reported) in [("0/2", false), ("1/2", true)] {
        let out = rally(dir.path(), &["experiment", "mix.toml", "--out", "s", "--shard", shard, "-q"]);
        assert!(out.status.success(), "{}", streams(&out));
        assert!(String::from_utf8_lossy(&out.stdout).contains("1 training runs run"), "{}", streams(&out));
        assert_eq!(dir.path().join("s/results.json").exists(), reported, "{shard}");
    }
    assert!(
        dir.path().join("s/rmix/train-0/sweep.json").is_file()
            && dir.path().join("s/vdn/train-0/sweep.json").is_file()
    );
}

#[test]
fn a_bad_train_value_or_episodes_for_a_training_sweep_is_one_line_and_exit_2() {
    let dir = tempfile::tempdir().unwrap();
    fs::write(dir.path().join("bad.toml"), TRAIN.replace("train = \"rmix\"", "train = \"qmix\"")).unwrap();
    let out = rally(dir.path(), &["experiment", "bad.toml"]);
    assert_eq!(out.status.code(), Some(2), "{}", streams(&out));
    let err = String::from_utf8_lossy(&out.stderr);
    assert_eq!(err.trim().lines().count(), 1, "{err}");
    assert!(err.contains("bad.toml") && err.contains("train = \"qmix\""), "{err}");
    fs::write(dir.path().join("mix.toml"), TRAIN).unwrap();
    let out = rally(dir.path(), &["experiment", "mix.toml", "--episodes", "3"]);
    assert_eq!(out.status.code(), Some(2), "{}", streams(&out));
    assert!(String::from_utf8_lossy(&out.stderr).contains("train_seeds"), "{}", streams(&out));
}

/// The training keys of the MAPPO sweep below, shared with the `train-mappo` and `eval` runs it is
/// checked against (the last one, the training density, is replaced by `eval_set` in `eval`).
const MAPPO_KEYS: [&str; 9] = [
    "episode.steps=40",
    "episode.decision_interval=10",
    "uav.count=4",
    "mappo.episodes_per_update=2",
    "mappo.test_interval=1",
    "mappo.test_episodes=1",
    "mappo.epochs=1",
    "mappo.jobs=1",
    "obstacles.density=0.0",
];

const MAPPO_SWEEP: &str = r#"
name = "table"
train = "mappo"
train_seeds = 2
train_seed = 3
episodes = 2
seed = 500
baseline = "plain"
metrics = ["reward", "r_enemy", "danger_time"]
set = @KEYS@
eval_set = ["obstacles.density=0.03"]

[[arms]]
name = "plain"
set = ['mappo.method="mappo"']
reference = { reward = -10.0 }

[[arms]]
name = "consensus"
set = ['mappo.method="cihrl-consensus"']
"#;

#[test]
fn a_mappo_sweep_trains_as_train_mappo_does_evaluates_on_shared_seeds_and_resumes() {
    let dir = tempfile::tempdir().unwrap();
    let mut set: Vec<String> = MAPPO_KEYS.iter().map(|k| format!("{k:?}")).collect();
    set.push("\"mappo.updates=2\"".into());
    fs::write(dir.path().join("t.toml"), MAPPO_SWEEP.replace("@KEYS@", &format!("[{}]", set.join(", "))))
        .unwrap();
    let out = rally(dir.path(), &["experiment", "t.toml", "--out", "run", "--jobs", "2", "-q"]);
    assert!(out.status.success(), "{}", streams(&out));
    assert!(String::from_utf8_lossy(&out.stdout).contains("4 training runs run"), "{}", streams(&out));
    let run = dir.path().join("run");
    let results = json(&run.join("results.json"));
    for a in results["arms"].as_array().unwrap() {
        assert_eq!(a["seeds"], serde_json::json!([3, 4]), "run k trains with train_seed + k");
    }
    assert_eq!(results["references"][0]["published"], -10.0);

    // Run 1 of `plain` is `rally train-mappo` with the same keys and seed 4 on one thread, bit for
    // bit (the sweep ran two trainings at a time, each on one thread).
    let keys = MAPPO_KEYS;
    let flags = |keys: &[&str]| -> Vec<String> {
        keys.iter().flat_map(|s| ["--set".to_string(), s.to_string()]).collect()
    };
    let sets = flags(&keys);
    let mut args: Vec<&str> = vec![
        "train-mappo",
        "--method",
        "mappo",
        "--updates",
        "2",
        "--seed",
        "4",
        "--out",
        "alone",
        "--quiet",
    ];
    args.extend(sets.iter().map(String::as_str));
    let alone = crate::support::command(dir.path(), &args).env("RAYON_NUM_THREADS", "1").output().unwrap();
    assert!(alone.status.success(), "{}", streams(&alone));
    let ckpt = fs::read(run.join("plain/train-1/mappo.safetensors")).unwrap();
    assert_eq!(ckpt, fs::read(dir.path().join("alone/mappo.safetensors")).unwrap());

    // Its evaluation is `rally eval` of that network on seeds 500, 501 at the eval_set density.
    let mut args: Vec<&str> = vec![
        "eval",
        "--policy",
        "mappo",
        "--episodes",
        "2",
        "--seed",
        "500",
        "--out",
        "ev",
        "--quiet",
        "--set",
        "policy.mappo_checkpoint=\"alone/mappo.safetensors\"",
        "--set",
        "obstacles.density=0.03",
    ];
    let eval_sets = flags(&keys[..keys.len() - 1]);
    args.extend(eval_sets.iter().map(String::as_str));
    let ev = rally(dir.path(), &args);
    assert!(ev.status.success(), "{}", streams(&ev));
    let eval = json(&dir.path().join("ev/results.json"));
    let stored = json(&run.join("plain/train-1/eval.json"));
    let episodes = stored["episodes"].as_array().unwrap();
    assert_eq!(episodes.iter().map(|e| e["seed"].as_u64().unwrap()).collect::<Vec<_>>(), [500, 501]);
    for (k, e) in episodes.iter().enumerate() {
        assert_eq!(e["metrics"]["reward"], eval["episodes"][k]["reward"], "episode {k}");
    }
    let mean = (episodes[0]["metrics"]["reward"].as_f64().unwrap()
        + episodes[1]["metrics"]["reward"].as_f64().unwrap())
        / 2.0;
    let plain = &results["arms"][0]["values"]["reward"];
    assert!((plain[1].as_f64().unwrap() - mean).abs() < 1e-9 * mean.abs().max(1.0), "{plain}");

    // Again: nothing trains or evaluates; the report is the same.
    let again = rally(dir.path(), &["experiment", "t.toml", "--out", "run", "-q"]);
    assert!(again.status.success(), "{}", streams(&again));
    assert!(
        String::from_utf8_lossy(&again.stdout)
            .contains("0 training runs run (0 continued from a checkpoint), 4 resumed"),
        "{}",
        streams(&again)
    );
    assert_eq!(json(&run.join("results.json")), results);
    // More evaluation episodes re-evaluate without training again.
    let more = rally(dir.path(), &["experiment", "t.toml", "--out", "run", "--episodes", "3", "-q"]);
    assert!(more.status.success(), "{}", streams(&more));
    assert_eq!(fs::read(run.join("plain/train-1/mappo.safetensors")).unwrap(), ckpt);
    assert_eq!(json(&run.join("plain/train-1/eval.json"))["episodes"].as_array().unwrap().len(), 3);
}
