//! The real `rally` binary in a temp directory: `eval` output and run directory, reproducibility
//! across reruns and thread counts, `config`, and one-line errors with exit code 2 on bad input.

use std::fs;
use std::io::Read;
use std::path::Path;
use std::process::Stdio;

use rally::config::Config;
use serde_json::Value;

use crate::support::{command, ok, rally, text};

/// Short episodes keep these tests fast in every profile.
const SHORT: &[&str] = &["--set", "episode.steps=100"];

/// `rally eval --format json --out OUT ARGS... --set episode.steps=100`, parsed.
fn eval_json(dir: &Path, out: &str, args: &[&str]) -> Value {
    let mut all = vec!["eval", "--format", "json", "--out", out];
    all.extend_from_slice(args);
    all.extend_from_slice(SHORT);
    serde_json::from_str(&ok(dir, &all)).expect("eval --format json did not print JSON")
}

fn seeds(report: &Value) -> Vec<u64> {
    report["episodes"]
        .as_array()
        .expect("episodes is a list")
        .iter()
        .map(|e| e["seed"].as_u64().unwrap())
        .collect()
}

fn read_config(path: &Path) -> Config {
    let text = fs::read_to_string(path).expect("config.toml missing");
    toml::from_str(&text).expect("config.toml does not parse back into a Config")
}

#[test]
fn eval_json_has_seeded_episodes_and_writes_the_run_dir() {
    let tmp = tempfile::tempdir().unwrap();
    let report = eval_json(tmp.path(), "run", &["--episodes", "3", "--seed", "40"]);
    assert_eq!(seeds(&report), vec![40, 41, 42]);
    assert_eq!(report["episode_count"], 3);
    assert_eq!(report["policy"], "rules");
    assert_eq!(report["agents"], 8, "the default swarm is 8 UAVs");
    let metrics: Vec<&str> =
        report["summary"].as_array().unwrap().iter().map(|m| m["metric"].as_str().unwrap()).collect();
    for m in ["reward", "formation", "navigation", "completion", "enemy", "collision", "targets_completed"] {
        assert!(metrics.contains(&m), "summary lacks {m}: {metrics:?}");
    }
    assert!(report.get("wall_seconds").is_none(), "wall-clock time would break bit-identical reruns");

    let run = tmp.path().join("run");
    let on_disk: Value = serde_json::from_slice(&fs::read(run.join("results.json")).unwrap()).unwrap();
    assert_eq!(on_disk, report, "stdout JSON and results.json differ");
    let cfg = read_config(&run.join("config.toml"));
    assert_eq!((cfg.seed, cfg.eval.episodes, cfg.episode.steps, cfg.uav.count), (40, 3, 100, 8));
    let leftovers: Vec<_> = fs::read_dir(&run)
        .unwrap()
        .map(|e| e.unwrap().file_name())
        .filter(|n| n.to_string_lossy().contains("partial"))
        .collect();
    assert!(leftovers.is_empty(), "temp files left behind: {leftovers:?}");
}

#[test]
fn agents_flag_reaches_the_report_and_the_config() {
    let tmp = tempfile::tempdir().unwrap();
    let report = eval_json(tmp.path(), "run", &["--agents", "11", "--episodes", "1"]);
    assert_eq!(report["agents"], 11);
    assert_eq!(read_config(&tmp.path().join("run/config.toml")).uav.count, 11);
}

#[test]
fn config_toml_in_the_run_dir_is_what_rally_config_prints() {
    let tmp = tempfile::tempdir().unwrap();
    let flags = ["--agents", "9", "--seed", "5", "--episodes", "2", "--set", "episode.steps=100"];
    let mut eval = vec!["eval", "--quiet", "--out", "run"];
    eval.extend_from_slice(&flags);
    ok(tmp.path(), &eval);
    let mut config = vec!["config"];
    config.extend_from_slice(&flags);
    let printed = ok(tmp.path(), &config);
    assert_eq!(fs::read_to_string(tmp.path().join("run/config.toml")).unwrap(), printed);
    let cfg: Config = toml::from_str(&printed).unwrap();
    assert_eq!((cfg.uav.count, cfg.seed, cfg.eval.episodes), (9, 5, 2));
}

#[test]
fn same_seed_twice_gives_identical_results_bytes() {
    let tmp = tempfile::tempdir().unwrap();
    eval_json(tmp.path(), "a", &["--episodes", "2", "--seed", "3"]);
    eval_json(tmp.path(), "b", &["--episodes", "2", "--seed", "3"]);
    let a = fs::read(tmp.path().join("a/results.json")).unwrap();
    let b = fs::read(tmp.path().join("b/results.json")).unwrap();
    assert!(a == b, "reruns of one seed differ");
}

#[test]
fn thread_count_does_not_change_results() {
    let tmp = tempfile::tempdir().unwrap();
    eval_json(tmp.path(), "one", &["--episodes", "4", "--jobs", "1"]);
    eval_json(tmp.path(), "two", &["--episodes", "4", "--jobs", "2"]);
    let one = fs::read(tmp.path().join("one/results.json")).unwrap();
    let two = fs::read(tmp.path().join("two/results.json")).unwrap();
    assert!(one == two, "--jobs 1 and --jobs 2 gave different results.json");
}

#[test]
fn table_names_every_metric_and_the_run() {
    let tmp = tempfile::tempdir().unwrap();
    let mut args = vec!["eval", "--agents", "11", "--episodes", "2", "--out", "run"];
    args.extend_from_slice(SHORT);
    let table = ok(tmp.path(), &args);
    let header = table.lines().next().unwrap();
    for part in ["policy rules", "agents 11", "episodes 2", "seed 0", "config ", "run run"] {
        assert!(header.contains(part), "header lacks {part:?}: {header}");
    }
    // Every metric but the llm_* ones, which a policy that asks no LLM leaves out of the table,
    // and the quadrotor's, which the point mass leaves out.
    let has = |m: &str| table.lines().any(|l| l.starts_with(&format!("{m} ")));
    for (m, _) in rally::runner::METRICS {
        let applies = !m.starts_with("llm_") && !rally::runner::QUADROTOR_METRICS.contains(m);
        assert_eq!(has(m), applies, "{m} in the table of the rules policy:\n{table}");
    }
    assert!(table.contains("ci95"), "{table}");
    // An LLM policy's table on the quadrotor has them all.
    let mut args = vec!["eval", "--agents", "4", "--episodes", "1", "--policy", "rally", "--out", "llm"];
    args.extend_from_slice(SHORT);
    args.extend(["--set", "dynamics.kind=\"px4\""]);
    let table = ok(tmp.path(), &args);
    for (m, _) in rally::runner::METRICS {
        assert!(table.lines().any(|l| l.starts_with(&format!("{m} "))), "table lacks {m}:\n{table}");
    }
}

#[test]
fn default_run_dir_is_timestamped_under_runs() {
    let tmp = tempfile::tempdir().unwrap();
    let mut args = vec!["eval", "--episodes", "1", "--quiet"];
    args.extend_from_slice(SHORT);
    ok(tmp.path(), &args);
    let dirs: Vec<_> = fs::read_dir(tmp.path().join("runs")).unwrap().map(|e| e.unwrap().path()).collect();
    assert_eq!(dirs.len(), 1, "{dirs:?}");
    assert!(dirs[0].file_name().unwrap().to_string_lossy().starts_with("eval-"), "{dirs:?}");
    assert!(dirs[0].join("results.json").is_file() && dirs[0].join("config.toml").is_file());
}

#[test]
fn bad_input_is_one_line_and_exit_2() {
    let tmp = tempfile::tempdir().unwrap();
    fs::write(tmp.path().join("bad.toml"), "[uav]\ncout = 3\n").unwrap();
    let cases: &[&[&str]] = &[
        &["eval", "--agents", "0"],
        &["eval", "--agents", "abc"],
        &["eval", "--episodes", "0"],
        &["eval", "--scenario", "no-such-scenario"],
        &["eval", "--set", "no.such.key=1"],
        &["eval", "--set", "uav.count=0"],
        &["eval", "--set", "uav.count=-1"],
        &["eval", "--set", "episode.dt=-1"],
        &["eval", "--config", "missing.toml"],
        &["eval", "--config", "."],
        &["eval", "--config", "bad.toml"],
        &["eval", "--policy", "oracle"],
        &["eval", "--format", "xml"],
        &["eval", "--agnets", "3"],
        &["config", "--agents", "100000"],
        &["eval", "--agents", "-3"],
        &["eval", "--jobs", "-1"],
        &["eval", "--episodes", "99999999999999999999"],
        &["experiment", "x.toml", "--episodes", "0"],
        &["train-mappo", "--episodes", "3"],
        &["train-mappo", "--method", "qmix"],
        &["train-mappo", "--set", "mappo.lr=-1"],
        &["train-mappo", "--updates", "0"],
        &["eval", "--set", "targets.sites=[[1.0, 2.0]]"],
        &["replay"],
        &["launch"],
    ];
    for args in cases {
        let out = rally(tmp.path(), args);
        let stderr = String::from_utf8_lossy(&out.stderr);
        assert_eq!(out.status.code(), Some(2), "rally {args:?}: exit {:?}, stderr: {stderr}", out.status);
        assert!(!stderr.contains("panicked"), "rally {args:?} panicked: {stderr}");
        let lines: Vec<&str> = stderr.lines().collect();
        assert!(
            lines.len() == 1 && lines[0].starts_with("rally: "),
            "rally {args:?}: not one `rally:` line: {stderr}"
        );
        assert!(out.stdout.is_empty(), "rally {args:?} printed to stdout");
    }
    assert!(!tmp.path().join("runs").exists(), "a failed run left a run directory");
}

#[test]
fn errors_name_what_is_wrong() {
    let tmp = tempfile::tempdir().unwrap();
    let stderr = |args: &[&str]| String::from_utf8_lossy(&rally(tmp.path(), args).stderr).into_owned();
    assert!(stderr(&["eval", "--agents", "0"]).contains("--agents"));
    assert!(stderr(&["eval", "--scenario", "nowhere"]).contains("nowhere"));
    assert!(stderr(&["eval", "--set", "uav.cout=3"]).contains("uav.cout"));
    assert!(stderr(&["eval", "--config", "missing.toml"]).contains("missing.toml"));
    let set = "policy.mappo_checkpoint=\"missing.safetensors\"";
    assert!(
        stderr(&["eval", "--policy", "mappo", "--set", set]).contains("missing.safetensors: cannot read")
    );
    // Counts name their real range, negative or huge alike, and errors point to the subcommand's help.
    let agents = stderr(&["eval", "--agents", "-3"]);
    assert!(agents.contains("--agents <N>': must be in [1, 4096]; see `rally eval --help`"), "{agents}");
    assert!(stderr(&["eval", "--jobs", "-1"]).contains("must be in [0, 1024]"));
    assert!(stderr(&["eval", "--episodes", "99999999999999999999"]).contains("must be in [1, 1000000]"));
    let same = stderr(&["experiment", "x.toml", "--episodes", "0"]);
    assert!(same.contains("must be in [1, 1000000]; see `rally experiment --help`"), "{same}");
    let replay = stderr(&["replay"]);
    assert!(replay.contains("not provided: <FILE>...; see `rally replay --help`"), "{replay}");
}

#[test]
fn closed_stdout_is_not_an_error() {
    let tmp = tempfile::tempdir().unwrap();
    let mut child = command(tmp.path(), ["eval", "--episodes", "2", "--format", "json", "--out", "run"])
        .args(SHORT)
        .stdout(Stdio::piped())
        .stderr(Stdio::piped())
        .spawn()
        .unwrap();
    // Close the read end before the episodes finish, as `rally eval | head -c0` would.
    drop(child.stdout.take());
    let mut stderr = String::new();
    child.stderr.take().unwrap().read_to_string(&mut stderr).unwrap();
    let status = child.wait().unwrap();
    assert!(status.success(), "exit {status:?}, stderr: {stderr}");
    assert!(!stderr.contains("panicked") && !stderr.contains("rally:"), "{stderr}");
}

#[test]
fn help_and_version_exit_0() {
    let tmp = tempfile::tempdir().unwrap();
    let help = ok(tmp.path(), &["eval", "--help"]);
    for flag in [
        "--agents",
        "--episodes",
        "--seed",
        "--policy",
        "--scenario",
        "--config",
        "--set",
        "--jobs",
        "--out",
        "--format",
    ] {
        assert!(help.contains(flag), "eval --help lacks {flag}");
    }
    assert!(ok(tmp.path(), &["--version"]).starts_with("rally "));
}

/// The documented metric list (docs/metrics.md) once missed eight of the metrics the table prints.
#[test]
fn the_docs_describe_every_metric_the_table_prints() {
    let readme = fs::read_to_string(Path::new(env!("CARGO_MANIFEST_DIR")).join("docs/metrics.md")).unwrap();
    let missing: Vec<&str> = rally::runner::METRICS
        .iter()
        .chain(rally::runner::RUN_METRICS)
        .map(|(m, _)| *m)
        .filter(|m| !readme.contains(&format!("- `{m}`: ")))
        .collect();
    assert!(missing.is_empty(), "docs/metrics.md does not describe: {missing:?}");
}

/// issue 37: an eval run onto a directory holding an earlier run of another configuration used
/// to replace its results silently.
#[test]
fn an_earlier_eval_run_is_replaced_only_by_the_same_run_or_with_force() {
    let tmp = tempfile::tempdir().unwrap();
    let first = eval_json(tmp.path(), "run", &["--episodes", "2"]);
    let results = tmp.path().join("run/results.json");
    let before = fs::read(&results).unwrap();
    let hash = first["config_hash"].as_str().unwrap().to_string();

    // Another configuration: refused in one line naming both hashes, nothing written.
    let args = ["eval", "--episodes", "2", "--out", "run", "--set", "episode.steps=120"];
    let out = rally(tmp.path(), &args);
    let stderr = text(&out.stderr);
    assert_eq!(out.status.code(), Some(2), "{stderr}");
    assert_eq!(stderr.trim().lines().count(), 1, "{stderr}");
    let other = eval_json(tmp.path(), "other", &["--episodes", "2", "--set", "episode.steps=120"]);
    let other_hash = other["config_hash"].as_str().unwrap();
    assert!(stderr.contains(&hash) && stderr.contains(other_hash) && stderr.contains("--force"), "{stderr}");
    assert_eq!(fs::read(&results).unwrap(), before, "the earlier results were touched");
    let cfg = read_config(&tmp.path().join("run/config.toml"));
    assert_eq!(cfg.episode.steps, 100, "the earlier config.toml was replaced");

    // Other episodes of the same configuration (a shard) are another run too.
    let out = rally(
        tmp.path(),
        &["eval", "--episodes", "2", "--shard", "1/2", "--out", "run", "--set", "episode.steps=100"],
    );
    let stderr = text(&out.stderr);
    assert_eq!(out.status.code(), Some(2), "{stderr}");
    assert!(stderr.contains("other episodes (2 there, 1 here)"), "{stderr}");

    // The same run again is allowed, said, and writes the same bytes.
    let out = rally(tmp.path(), &["eval", "--episodes", "2", "--out", "run", "--set", "episode.steps=100"]);
    let stderr = text(&out.stderr);
    assert!(out.status.success(), "{stderr}");
    assert!(stderr.contains("holds this same run"), "{stderr}");
    assert_eq!(fs::read(&results).unwrap(), before);

    // --force replaces it.
    let mut forced = args.to_vec();
    forced.extend(["--force", "--quiet"]);
    ok(tmp.path(), &forced);
    assert_eq!(read_config(&tmp.path().join("run/config.toml")).episode.steps, 120);

    // A results.json that is not an eval run's is refused, naming the file.
    fs::write(&results, b"{\"x\": 1}").unwrap();
    let out = rally(tmp.path(), &["eval", "--episodes", "2", "--out", "run", "--set", "episode.steps=100"]);
    let stderr = text(&out.stderr);
    assert_eq!(out.status.code(), Some(2), "{stderr}");
    assert!(stderr.contains("results.json is not the results of an eval run"), "{stderr}");
}

/// issue 37: one rule for every file key. A file named for a component the run does not use is an
/// error naming the key (it would be ignored); named for one it uses, it is read before the
/// first episode, so a file that is not what the key wants is an error naming the file.
#[test]
fn every_file_key_is_refused_for_a_component_the_run_does_not_use() {
    let tmp = tempfile::tempdir().unwrap();
    fs::write(tmp.path().join("junk.bin"), b"not a checkpoint").unwrap();
    // (key, the flags of a run that uses it)
    let keys: [(&str, &[&str]); 8] = [
        ("pursuer.checkpoint", &["--set", "pursuer.kind=\"ppo\""]),
        ("policy.rmix_checkpoint", &["--policy", "rally", "--set", "policy.roles_from=\"rmix\""]),
        ("policy.cihrl_checkpoint", &["--policy", "cihrl"]),
        ("policy.mappo_checkpoint", &["--policy", "mappo"]),
        ("policy.consensus_checkpoint", &["--policy", "cihrl-consensus"]),
        (
            "llm.local.lora",
            &["--policy", "rally", "--set", "llm.backend=\"local\"", "--set", "llm.model=\"junk.bin\""],
        ),
        ("llm.replay", &["--policy", "rally", "--set", "llm.backend=\"replay\""]),
        ("llm.prompt_dir", &["--policy", "rally"]),
    ];
    for (key, uses) in keys {
        let set = format!("{key}=\"junk.bin\"");
        // Unused: the default run (rules policy, rules backend), or the greedy pursuer.
        let mut unused = vec!["eval", "--episodes", "1", "--out", "unused", "--set", set.as_str()];
        if key == "pursuer.checkpoint" {
            unused.extend(["--set", "pursuer.kind=\"greedy\""]);
        }
        let out = rally(tmp.path(), &unused);
        let stderr = text(&out.stderr);
        assert_eq!(out.status.code(), Some(2), "{key} unused: {stderr}");
        assert_eq!(stderr.trim().lines().count(), 1, "{key}: {stderr}");
        assert!(stderr.contains(key) && stderr.contains("it would be ignored"), "{key}: {stderr}");
        // Used: read before any episode, and the junk is refused naming the file (not the rule).
        // (Without the embedded backend compiled in, `local` itself is what is refused.)
        if key == "llm.local.lora" && !cfg!(feature = "local-llm") {
            continue;
        }
        let mut used = vec!["eval", "--episodes", "1", "--out", "used", "--set", set.as_str()];
        used.extend_from_slice(uses);
        let out = rally(tmp.path(), &used);
        let stderr = text(&out.stderr);
        assert_eq!(out.status.code(), Some(2), "{key} used: {stderr}");
        assert!(
            !stderr.contains("it would be ignored") && stderr.contains("junk.bin"),
            "{key} used: {stderr}"
        );
        assert!(!tmp.path().join("used/results.json").exists(), "{key}: an episode ran");
    }
}
