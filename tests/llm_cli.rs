//! The LLM flags of the real `rally eval` binary: offline LLM policies, a server on 127.0.0.1
//! with the cache and an API key that must never show, replay from recorded episode logs, and
//! one-line errors for bad flags.

use std::fs;
use std::path::Path;
use std::process::Output;

use super::mock_server::{Behaviour, MockServer, smart_answer};
use crate::support::{command, json, success, text};

const SHORT: &[&str] = &["--agents", "4", "--episodes", "2", "--set", "episode.steps=100", "--quiet"];

/// `rally ARGS` plus [`SHORT`], with the environment variables `env`.
fn rally(dir: &Path, args: &[&str], env: &[(&str, &str)]) -> Output {
    command(dir, args).args(SHORT).envs(env.iter().copied()).output().expect("cannot start the rally binary")
}

/// [`rally`], asserted to succeed; stdout and stderr.
fn ok(dir: &Path, args: &[&str], env: &[(&str, &str)]) -> (String, String) {
    let out = rally(dir, args, env);
    let stdout = success(&out, &format!("rally {args:?}"));
    (stdout, text(&out.stderr))
}

#[test]
fn rally_eval_runs_the_llm_policies_offline_and_reports_llm_figures() {
    let tmp = tempfile::tempdir().unwrap();
    for (policy, calls) in [("rally", 16), ("one-stage", 8), ("ditto", 8), ("conavgpt", 2)] {
        let out = format!("run-{policy}");
        // Four roles: the shipped role network has three, so the rules role rule stands in.
        let args = ["eval", "--policy", policy, "--roles", "4", "--roles-from", "rules", "--out", &out];
        let (stdout, _) = ok(tmp.path(), &args, &[]);
        assert!(stdout.contains(&format!("policy {policy}")), "{stdout}");
        assert!(
            stdout.contains(&format!("llm calls {}", 2 * calls)) && stdout.contains("llm fallbacks:"),
            "{stdout}"
        );
        assert!(stdout.lines().any(|l| l.starts_with("llm_calls ")), "{stdout}");
        let results = json(&tmp.path().join(&out).join("results.json"));
        assert_eq!(results["episodes"][0]["llm"]["calls"], calls, "{policy}");
        let llm = json(&tmp.path().join(&out).join("llm.json"));
        assert_eq!(llm["total"]["calls"], 2 * calls);
        assert!(llm["round_mean_ms"].is_number());
        // The rules backend runs no inference: no call AIT, no model in memory; rounds still take time.
        assert_eq!(
            (llm["inference_calls"].as_u64(), llm["rules_answers"].as_u64()),
            (Some(0), Some(2 * calls))
        );
        assert!(llm["ait_call_s"].is_null() && llm.get("memory").is_none(), "{llm}");
        let round_s = llm["ait_round_s"].as_f64().unwrap();
        assert!(round_s > 0.0 && (round_s * 1e3 - llm["round_mean_ms"].as_f64().unwrap()).abs() < 1e-9);
        assert!(stdout.lines().any(|l| l.starts_with("llm_ait_round_s ")), "{stdout}");
        assert!(!stdout.contains("llm_ait_call_s") && !stdout.contains("llm_model_mb"), "{stdout}");
    }
    // The rules policy writes no llm.json and prints no LLM lines.
    let (stdout, _) = ok(tmp.path(), &["eval", "--out", "run-rules"], &[]);
    assert!(!stdout.contains("llm calls") && !tmp.path().join("run-rules/llm.json").exists());
}

#[test]
fn rally_eval_against_a_server_caches_and_never_shows_the_key() {
    const KEY: &str = "sk-rally-test-0123456789";
    let server = MockServer::start(|_, req| Behaviour::Reply(smart_answer(&req.body)));
    let tmp = tempfile::tempdir().unwrap();
    let url = server.url();
    let run = |out: &str| {
        let args = [
            "eval",
            "--policy",
            "rally",
            "--llm",
            "openai",
            "--endpoint",
            url.as_str(),
            "--model",
            "mock",
            "--set",
            "llm.api_key_env=RALLY_TEST_KEY",
            "--set",
            "llm.cache_path=cache/llm.sqlite",
            "--out",
            out,
        ];
        ok(tmp.path(), &args, &[("RALLY_TEST_KEY", KEY)])
    };
    let (first, err1) = run("a");
    assert_eq!(server.hits(), 32);
    assert!(first.contains("llm calls 32 | cache hits 0"), "{first}");
    let (second, err2) = run("b");
    assert_eq!(server.hits(), 32, "the cached re-run called the server");
    assert!(second.contains("llm calls 32 | cache hits 32"), "{second}");
    let results = |d: &str| fs::read_to_string(tmp.path().join(d).join("results.json")).unwrap();
    assert_eq!(results("a"), results("b"), "a cached re-run changed results.json");
    // AIT counts the server's answers only: none in the cached re-run.
    let (a, b) = (json(&tmp.path().join("a/llm.json")), json(&tmp.path().join("b/llm.json")));
    assert_eq!(a["inference_calls"], 32);
    assert!(a["ait_call_s"].as_f64().is_some_and(|s| s > 0.0), "{a}");
    assert!(first.lines().any(|l| l.starts_with("llm_ait_call_s ")), "{first}");
    assert_eq!((b["inference_calls"].as_u64(), b["cache_hits"].as_u64()), (Some(0), Some(32)));
    assert!(b["ait_call_s"].is_null() && b.get("memory").is_none(), "{b}");
    assert!(!second.contains("llm_ait_call_s") && second.contains("llm_ait_round_s"), "{second}");
    assert!(
        server.seen().iter().all(|s| s.headers.contains(&("authorization".into(), format!("Bearer {KEY}"))))
    );
    let mut shown = format!("{first}{err1}{second}{err2}");
    for d in ["a", "b"] {
        for f in ["config.toml", "results.json", "llm.json"] {
            shown.push_str(&fs::read_to_string(tmp.path().join(d).join(f)).unwrap());
        }
    }
    shown.push_str(&String::from_utf8_lossy(&fs::read(tmp.path().join("cache/llm.sqlite")).unwrap()));
    assert!(!shown.contains(KEY), "the API key was printed or stored");
}

#[test]
fn a_recorded_llm_run_replays_without_a_server() {
    let tmp = tempfile::tempdir().unwrap();
    let results = {
        let server = MockServer::start(|k, req| {
            if k % 3 == 0 {
                Behaviour::Reply("region 8".into())
            } else {
                Behaviour::Reply(smart_answer(&req.body))
            }
        });
        let url = server.url();
        let a = [
            "eval",
            "--policy",
            "rally",
            "--llm",
            "openai",
            "--endpoint",
            url.as_str(),
            "--llm-cache",
            "off",
        ];
        ok(tmp.path(), &[&a[..], &["--record", "logs", "--out", "live"]].concat(), &[]);
        json(&tmp.path().join("live/results.json"))
    };
    let (stdout, _) = ok(
        tmp.path(),
        &["eval", "--policy", "rally", "--llm", "replay", "--set", "llm.replay=logs", "--out", "re"],
        &[],
    );
    assert!(stdout.contains("llm calls 32"), "{stdout}");
    let mut replayed = json(&tmp.path().join("re/results.json"));
    // Decision logs hold the replies, not the token counts: compare everything else.
    let mut results = results;
    for r in [&mut results, &mut replayed] {
        for e in r["episodes"].as_array_mut().unwrap() {
            let llm = e["llm"].as_object_mut().unwrap();
            llm.remove("prompt_tokens");
            llm.remove("completion_tokens");
        }
    }
    assert_eq!(results["episodes"], replayed["episodes"], "the replay differs from the recorded run");
    assert!(
        results["episodes"][0]["llm"]["illegal"].as_u64().unwrap() > 0,
        "the run had no illegal answers to replay"
    );
}

#[test]
fn bad_llm_flags_are_one_line_errors() {
    let tmp = tempfile::tempdir().unwrap();
    for args in [
        &["eval", "--llm", "gpt"][..],
        &["eval", "--roles", "5"],
        &["eval", "--llm-cache", "write"],
        &["eval", "--policy", "rally", "--llm", "openai", "--endpoint", "127.0.0.1:8000"],
        &["eval", "--policy", "rally", "--llm", "replay"],
        &["eval", "--policy", "rally", "--llm", "replay", "--set", "llm.replay=nowhere"],
    ] {
        let out = rally(tmp.path(), args, &[]);
        let stderr = String::from_utf8_lossy(&out.stderr);
        assert_eq!(out.status.code(), Some(2), "rally {args:?}: {stderr}");
        assert!(stderr.lines().count() == 1 && stderr.starts_with("rally: "), "rally {args:?}: {stderr}");
    }
}
