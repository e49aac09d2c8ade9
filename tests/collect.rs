//! `rally collect-gpt` and `rally export-sft` as the real binary, against the in-test
//! OpenAI-compatible server: a collection killed with SIGKILL mid-episode resumes with every
//! seed exactly once and every finished log intact; SIGTERM finishes the calls in flight and
//! says how to resume; the API key is in no written file; export-sft applies each Check term to
//! recorded calls and writes the ShareGPT layout LLaMA-Factory reads.

use std::fs;
use std::path::{Path, PathBuf};
use std::process::{Child, Command, Output, Stdio};
use std::sync::Arc;
use std::sync::atomic::{AtomicBool, Ordering};
use std::time::{Duration, Instant};

use rally::record::{EpisodeLog, read_messages};
use serde_json::Value;

use super::mock_server::{Behaviour, MockServer, smart_answer, user_message};
use crate::support::{command, json, jsonl, success, text};

const KEY: &str = "sk-collect-secret-4242";
/// 4 UAVs, 100 steps: decision rounds at steps 0 and 50, 2 stages: 16 calls per episode.
const CALLS_PER_EPISODE: usize = 16;

fn base_args(url: &str, episodes: &str) -> Vec<String> {
    [
        "collect-gpt",
        "--out",
        "col",
        "--episodes",
        episodes,
        "--agents",
        "4",
        "--jobs",
        "1",
        "--endpoint",
        url,
        "--model",
        "mock-teacher",
        "--set",
        "episode.steps=100",
        "--set",
        "llm.api_key_env=RALLY_COLLECT_KEY",
        "--set",
        "llm.cache_path=cache.sqlite",
        "--set",
        "llm.retries=0",
        "--quiet",
    ]
    .iter()
    .map(|s| s.to_string())
    .collect()
}

/// `rally ARGS` in `dir` with the teacher's API key in the environment.
fn with_key(dir: &Path, args: &[String]) -> Command {
    let mut c = command(dir, args);
    c.env("RALLY_COLLECT_KEY", KEY);
    c
}

fn run(dir: &Path, args: &[String]) -> Output {
    with_key(dir, args).output().expect("cannot start the rally binary")
}

fn spawn(dir: &Path, args: &[String]) -> Child {
    with_key(dir, args).stdout(Stdio::piped()).stderr(Stdio::piped()).spawn().expect("cannot start rally")
}

fn ok(out: &Output) -> String {
    success(out, "rally")
}

/// Waits (up to a minute, so a broken run fails instead of hanging) until `cond` holds.
fn wait_for(what: &str, cond: impl Fn() -> bool) {
    let t0 = Instant::now();
    while !cond() {
        assert!(t0.elapsed() < Duration::from_secs(60), "gave up waiting for {what}");
        std::thread::sleep(Duration::from_millis(20));
    }
}

fn names(dir: &Path) -> Vec<String> {
    let mut v: Vec<String> = fs::read_dir(dir)
        .map(|r| r.filter_map(|e| e.ok()).map(|e| e.file_name().to_string_lossy().into_owned()).collect())
        .unwrap_or_default();
    v.sort();
    v
}

/// A server that answers well, but holds every request from number `hold_from` on while `gate` is set.
fn gated(hold_from: usize) -> (MockServer, Arc<AtomicBool>) {
    let gate = Arc::new(AtomicBool::new(true));
    let g = gate.clone();
    let server = MockServer::start(move |k, req| {
        while k >= hold_from && g.load(Ordering::SeqCst) {
            std::thread::sleep(Duration::from_millis(5));
        }
        Behaviour::Reply(smart_answer(&req.body))
    });
    (server, gate)
}

/// Every file under `dir`, recursively.
fn files_under(dir: &Path, out: &mut Vec<PathBuf>) {
    for e in fs::read_dir(dir).unwrap().filter_map(|e| e.ok()) {
        let p = e.path();
        if p.is_dir() { files_under(&p, out) } else { out.push(p) }
    }
}

/// Asserts that `needle` appears in no file under `dir`, MCAP logs searched message by message
/// (their chunks are compressed, so their raw bytes prove nothing).
fn assert_nowhere(dir: &Path, needle: &str) {
    let mut files = Vec::new();
    files_under(dir, &mut files);
    assert!(!files.is_empty());
    for f in files {
        let bytes = fs::read(&f).unwrap();
        let mut texts = vec![bytes.clone()];
        let name = f.to_string_lossy();
        if name.ends_with(".mcap") || name.ends_with(".mcap.partial") {
            let raw = read_messages(&f, &bytes).unwrap();
            assert!(!raw.messages.is_empty(), "{name}");
            texts.extend(raw.messages.into_iter().map(|m| m.data));
        }
        for t in texts {
            assert!(!text(&t).contains(needle), "the key is in {name}");
        }
    }
}

#[test]
fn collect_gpt_killed_mid_episode_resumes_with_each_seed_once_and_exports_sharegpt() {
    let tmp = tempfile::tempdir().unwrap();
    // Episode 0 (16 calls) and episode 1's stage 1 of round 0 (4) are answered; then hold.
    let (server, gate) = gated(CALLS_PER_EPISODE + 4);
    let args = base_args(&server.url(), "3");
    let logs = tmp.path().join("col/episodes");
    let mut child = spawn(tmp.path(), &args);
    wait_for("episode 0 finished and episode 1 waiting on its calls", || {
        let n = names(&logs);
        server.hits() > CALLS_PER_EPISODE + 4
            && n.contains(&"episode-0000-seed-0.mcap".to_string())
            && n.contains(&"episode-0001-seed-1.mcap.partial".to_string())
    });
    child.kill().unwrap(); // SIGKILL
    let status = child.wait().unwrap();
    assert!(!status.success());
    let first = fs::read(logs.join("episode-0000-seed-0.mcap")).unwrap();
    assert!(EpisodeLog::read(&logs.join("episode-0000-seed-0.mcap")).unwrap().is_complete());
    gate.store(false, Ordering::SeqCst);

    // Config flags with --resume are refused: the collection's config.toml rules.
    let refused = run(
        tmp.path(),
        &[
            "collect-gpt".into(),
            "--resume".into(),
            "--out".into(),
            "col".into(),
            "--episodes".into(),
            "5".into(),
        ],
    );
    assert_eq!(refused.status.code(), Some(2));
    assert!(text(&refused.stderr).contains("--resume"), "{}", text(&refused.stderr));
    // Without --resume an existing collection is refused too.
    let again = run(tmp.path(), &args);
    assert_eq!(again.status.code(), Some(2));
    assert!(text(&again.stderr).contains("--resume"), "{}", text(&again.stderr));

    let before = server.hits();
    let stdout = ok(&run(
        tmp.path(),
        &["collect-gpt".into(), "--resume".into(), "--out".into(), "col".into(), "--quiet".into()],
    ));
    assert!(stdout.contains("3 episodes") && stdout.contains("2 new, 1 already there"), "{stdout}");
    // Episode 0 is not asked again; episode 1's four answered calls come from the cache; its
    // other 12 and episode 2's 16 go to the server.
    assert_eq!(server.hits() - before, 12 + CALLS_PER_EPISODE);
    assert_eq!(
        names(&logs),
        ["episode-0000-seed-0.mcap", "episode-0001-seed-1.mcap", "episode-0002-seed-2.mcap"],
        "each seed once, nothing partial"
    );
    assert_eq!(
        fs::read(logs.join("episode-0000-seed-0.mcap")).unwrap(),
        first,
        "a finished log is never rewritten"
    );
    let mut seeds = Vec::new();
    for n in names(&logs) {
        let log = EpisodeLog::read(&logs.join(&n)).unwrap();
        assert!(log.is_complete() && log.stop.is_none(), "{n} intact");
        assert_eq!(log.states.len(), 100);
        let calls: usize = log.decisions.iter().map(|d| d.calls.len()).sum();
        assert_eq!(calls, CALLS_PER_EPISODE, "{n}");
        assert!(
            log.decisions.iter().flat_map(|d| &d.calls).all(|c| c.reply.is_some() && !c.prompts.is_empty())
        );
        seeds.push(log.start.seed);
    }
    assert_eq!(seeds, [0, 1, 2]);
    let report = json(&tmp.path().join("col/collect.json"));
    assert_eq!(report["finished"], serde_json::json!([1, 2]));
    assert_eq!(report["already_finished"], serde_json::json!([0]));
    assert_eq!(report["interrupted"], false);

    // The key went to the server, and the teacher saw one few-shot example before each question.
    let seen = server.seen();
    assert!(
        seen.iter()
            .all(|r| r.headers.iter().any(|(k, v)| k == "authorization" && v == &format!("Bearer {KEY}")))
    );
    for r in &seen {
        let body: Value = serde_json::from_str(&r.body).unwrap();
        let roles: Vec<&str> =
            body["messages"].as_array().unwrap().iter().map(|m| m["role"].as_str().unwrap()).collect();
        assert_eq!(roles, ["system", "user", "assistant", "user"]);
    }

    // Export: every call is a candidate; the kept ones are ShareGPT records.
    let out = run(
        tmp.path(),
        &[
            "export-sft".into(),
            "col".into(),
            "--out".into(),
            "data".into(),
            "--set".into(),
            "sft.tokens_min=1".into(),
        ],
    );
    let stdout = ok(&out);
    assert!(stdout.contains("candidates 48"), "{stdout}");
    let data = tmp.path().join("data");
    let info = json(&data.join("dataset_info.json"));
    let entry = &info["rally_sft"];
    assert_eq!(entry["formatting"], "sharegpt");
    assert_eq!(entry["columns"]["messages"], "conversations");
    assert_eq!(entry["columns"]["system"], "system");
    let file = data.join(entry["file_name"].as_str().unwrap());
    let records = json(&file);
    let records = records.as_array().unwrap();
    let summary = json(&data.join("rally_sft.summary.json"));
    assert_eq!(summary["candidates"], 48);
    assert_eq!(records.len() as u64, summary["kept"].as_u64().unwrap());
    assert!(!records.is_empty());
    let questions: Vec<String> = seen.iter().map(|r| user_message(&r.body)).collect();
    for r in records {
        let obj = r.as_object().unwrap();
        assert_eq!(obj.keys().collect::<Vec<_>>(), ["conversations", "system"]);
        let turns = r["conversations"].as_array().unwrap();
        assert_eq!(turns.len(), 2);
        assert_eq!((turns[0]["from"].as_str(), turns[1]["from"].as_str()), (Some("human"), Some("gpt")));
        assert!(r["system"].as_str().unwrap().starts_with("A swarm of 4 UAVs"));
        // The human turn is the real question, never the few-shot example shown before it.
        let human = turns[0]["value"].as_str().unwrap();
        assert!(questions.iter().any(|q| q == human), "{human}");
        assert!(turns[1]["value"].as_str().unwrap().contains("Let me think"));
    }
    let samples = jsonl(&data.join("rally_sft.samples.jsonl"));
    assert_eq!(samples.len(), 48);
    assert!(
        samples
            .iter()
            .all(|s| s["role"].is_string() && s["reward"].is_number() && s["check"]["score"].is_number())
    );
    assert!(samples.iter().all(|s| s["token_source"] == "server" && s["tokens"] == 12));

    assert_nowhere(tmp.path(), KEY);
}

#[test]
fn collect_gpt_sigterm_finishes_the_calls_in_flight_and_says_how_to_resume() {
    let tmp = tempfile::tempdir().unwrap();
    // Hold episode 0's stage-2 calls of round 0.
    let (server, gate) = gated(4);
    let args = base_args(&server.url(), "2");
    let logs = tmp.path().join("col/episodes");
    let child = spawn(tmp.path(), &args);
    wait_for("stage 2 of round 0 in flight", || server.hits() > 4);
    let pid = child.id().to_string();
    assert!(Command::new("kill").args(["-TERM", &pid]).status().unwrap().success());
    // Let the held calls finish: the run must wait for them, then stop.
    std::thread::sleep(Duration::from_millis(200));
    gate.store(false, Ordering::SeqCst);
    let out = child.wait_with_output().unwrap();
    assert_eq!(out.status.code(), Some(2), "{}", text(&out.stderr));
    let stderr = text(&out.stderr);
    assert!(
        stderr.contains("interrupted") && stderr.contains("rally collect-gpt --resume --out col"),
        "{stderr}"
    );
    assert_eq!(names(&logs), ["episode-0000-seed-0.mcap.partial"]);
    // The partial log is closed cleanly: it reads, holds round 0 with both calls answered, and
    // no end message.
    let log = EpisodeLog::read(&logs.join("episode-0000-seed-0.mcap.partial")).unwrap();
    assert!(!log.is_complete());
    let round0: Vec<_> = log.decisions.iter().filter(|d| d.round == 0).collect();
    assert_eq!(round0.len(), 4);
    assert!(round0.iter().all(|d| d.calls.len() == 2 && d.calls.iter().all(|c| c.reply.is_some())));
    assert!(server.hits() <= 8, "no call of round 1 was started");

    // --resume with other config flags is refused, naming the first key that differs; with the
    // original flags (here with another thread count, which changes no result) it goes on.
    let with =
        |extra: &[&str]| [&args[..], &extra.iter().map(|s| s.to_string()).collect::<Vec<_>>()].concat();
    let refused = run(tmp.path(), &with(&["--resume", "--set", "episode.steps=200"]));
    let err = text(&refused.stderr);
    assert_eq!(refused.status.code(), Some(2), "{err}");
    assert!(
        err.lines().count() == 1
            && err.contains("--resume: col was made with episode.steps = 100, these flags give 200"),
        "{err}"
    );
    assert_eq!(names(&logs), ["episode-0000-seed-0.mcap.partial"], "a refused resume runs nothing");
    let mut two_jobs = with(&["--resume"]);
    let j = two_jobs.iter().position(|a| a == "--jobs").unwrap();
    two_jobs[j + 1] = "2".into();
    ok(&run(tmp.path(), &two_jobs));
    assert_eq!(names(&logs), ["episode-0000-seed-0.mcap", "episode-0001-seed-1.mcap"]);
    assert_nowhere(tmp.path(), KEY);
}

/// The point an agent's answer names: agent 2 answers off the grid, agent 1 adds an anomalous
/// '#', the others answer well.
fn per_agent_answer(body: &str) -> String {
    let user = user_message(body);
    let agent = user
        .lines()
        .find_map(|l| l.strip_prefix("You are UAV "))
        .and_then(|r| r.split([',', '.']).next())
        .unwrap_or("0");
    let good = smart_answer(body);
    match agent {
        "1" => format!("Note #1: {good}"),
        "2" if user.contains("I recommend going to target [x, y]") => {
            "I recommend going to target [5, 5]".into()
        }
        "2" => "My priority is speed, next target point is [5, 5]".into(),
        _ => good,
    }
}

#[test]
fn export_sft_applies_each_check_term_to_recorded_calls() {
    let tmp = tempfile::tempdir().unwrap();
    let server = MockServer::start(|_, req| Behaviour::Reply(per_agent_answer(&req.body)));
    ok(&run(tmp.path(), &base_args(&server.url(), "1")));
    // The server reports 12 completion tokens per call: inside [10, 20], outside [13, 20].
    let export = |out: &str, sets: &[&str]| -> Vec<Value> {
        let mut args: Vec<String> = vec!["export-sft".into(), "col".into(), "--out".into(), out.into()];
        for s in sets {
            args.push("--set".into());
            args.push(s.to_string());
        }
        ok(&run(tmp.path(), &args));
        jsonl(&tmp.path().join(out).join("rally_sft.samples.jsonl"))
    };
    let terms = |s: &Value| {
        let c = &s["check"];
        [&c["goal"], &c["symbols"], &c["length"], &c["reward"]].map(|v| v.as_bool().unwrap())
    };
    let all_on = export("a", &["sft.tokens_min=10", "sft.tokens_max=20", "sft.reward_min=-1e12"]);
    assert_eq!(all_on.len(), CALLS_PER_EPISODE);
    for s in &all_on {
        let expect = match s["agent"].as_u64().unwrap() {
            1 => [true, false, true, true],
            2 => [false, true, true, true],
            _ => [true, true, true, true],
        };
        assert_eq!(terms(s), expect, "{s}");
        assert_eq!(s["check"]["kept"], expect.iter().all(|&b| b), "{s}");
    }
    let kept = json(&tmp.path().join("a/rally_sft.json"));
    assert_eq!(kept.as_array().unwrap().len(), 8, "agents 0 and 3, 4 calls each");
    let summary = json(&tmp.path().join("a/rally_sft.summary.json"));
    assert_eq!(
        summary["dropped_failing"],
        serde_json::json!({"goal": 4, "symbols": 4, "length": 0, "reward": 0})
    );

    let short = export("b", &["sft.tokens_min=13", "sft.tokens_max=20", "sft.reward_min=-1e12"]);
    assert!(short.iter().all(|s| !terms(s)[2] && s["check"]["kept"] == false));
    let strict = export("c", &["sft.tokens_min=10", "sft.tokens_max=20", "sft.reward_min=1e12"]);
    assert!(strict.iter().all(|s| !terms(s)[3] && s["check"]["kept"] == false));
    // The reward is the agent's share of its decision window, the same for every call of a round.
    for round in [0, 1] {
        let r: Vec<f64> =
            all_on.iter().filter(|s| s["round"] == round).map(|s| s["reward"].as_f64().unwrap()).collect();
        assert!(r.iter().all(|&x| x == r[0] && x < 0.0), "{r:?}");
    }
    let log = EpisodeLog::read(&tmp.path().join("col/episodes/episode-0000-seed-0.mcap")).unwrap();
    let window: f64 = log.states.iter().filter(|s| s.step <= 50).map(|s| s.reward.total).sum();
    let r0 = all_on.iter().find(|s| s["round"] == 0).unwrap()["reward"].as_f64().unwrap();
    assert!((r0 - window / 4.0).abs() < 1e-9 * window.abs(), "{r0} vs {}", window / 4.0);

    // The same export again is the same dataset; another one under the same name needs --force.
    assert_eq!(export("a", &["sft.tokens_min=10", "sft.tokens_max=20", "sft.reward_min=-1e12"]), all_on);
    let other: Vec<String> = ["export-sft", "col", "--out", "a", "--set", "sft.tokens_min=13"]
        .iter()
        .map(|s| s.to_string())
        .collect();
    let refused = run(tmp.path(), &other);
    let stderr = text(&refused.stderr);
    assert_eq!(refused.status.code(), Some(2), "{stderr}");
    assert!(stderr.trim_end().lines().count() == 1 && stderr.contains("holds another dataset"), "{stderr}");
    assert_eq!(json(&tmp.path().join("a/rally_sft.json")), kept, "the earlier dataset is intact");
    ok(&run(tmp.path(), &[other, vec!["--force".into()]].concat()));
    assert_eq!(json(&tmp.path().join("a/rally_sft.json")).as_array().unwrap().len(), 0, "replaced");
}

#[test]
fn export_sft_rejects_bad_input_in_one_line() {
    let tmp = tempfile::tempdir().unwrap();
    for (args, needle) in [
        (vec!["export-sft", "nowhere", "--out", "d"], "nowhere"),
        (vec!["export-sft", ".", "--out", "d", "--name", "a b"], "dataset name"),
        (vec!["export-sft", ".", "--out", "d", "--set", "sft.tokens_min=900"], "sft.tokens_min"),
    ] {
        let args: Vec<String> = args.iter().map(|s| s.to_string()).collect();
        let out = run(tmp.path(), &args);
        assert_eq!(out.status.code(), Some(2));
        let stderr = text(&out.stderr);
        assert!(
            stderr.starts_with("rally: ")
                && stderr.trim_end().lines().count() == 1
                && stderr.contains(needle),
            "{stderr}"
        );
    }
}
