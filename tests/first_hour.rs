//! What a new user meets first, through the real binary (issue 23): a teacher collection that
//! cannot work stops before its first episode or after a run of failed calls, resumable, with
//! one line and exit 2; `--out` refuses a directory that is not a run of the same command
//! unless `--force`.

use std::fs;
use std::net::TcpListener;
use std::path::Path;
use std::process::Output;
use std::sync::Arc;
use std::sync::atomic::{AtomicBool, Ordering};

use super::mock_server::{Behaviour, MockServer, smart_answer};
use crate::support::{command, json, rally, streams, success, text};

/// The one stderr line of a failed run, asserting exit code 2.
fn refused(out: &Output) -> String {
    assert_eq!(out.status.code(), Some(2), "{}", streams(out));
    let err = text(&out.stderr);
    assert_eq!(err.trim_end().lines().count(), 1, "one line: {err}");
    assert!(err.starts_with("rally: "), "{err}");
    err
}

/// collect-gpt of 4 UAVs and 100 steps (16 calls per episode) against `endpoint`.
fn collect(dir: &Path, endpoint: &str, extra: &[&str]) -> Output {
    let mut args = vec![
        "collect-gpt",
        "--out",
        "col",
        "--episodes",
        "3",
        "--agents",
        "4",
        "--jobs",
        "1",
        "--endpoint",
        endpoint,
        "--set",
        "episode.steps=100",
        "--set",
        "llm.api_key_env=RALLY_FIRST_HOUR_KEY",
        "--set",
        "llm.cache=\"off\"",
        "--set",
        "llm.retries=0",
        "--quiet",
    ];
    args.extend_from_slice(extra);
    command(dir, &args).env_remove("RALLY_FIRST_HOUR_KEY").output().expect("cannot start rally")
}

#[test]
fn collect_gpt_without_a_key_for_a_remote_endpoint_stops_before_any_episode() {
    let dir = tempfile::tempdir().unwrap();
    // Refused before any connection is tried: the endpoint is never contacted.
    let err = refused(&collect(dir.path(), "https://api.example.com/v1", &[]));
    assert!(err.contains("no API key is set") && err.contains("$RALLY_FIRST_HOUR_KEY"), "{err}");
    assert!(err.contains("https://api.example.com/v1"), "{err}");
    // Nothing was written, so the same command works once the key is there.
    assert!(!dir.path().join("col/config.toml").exists());
}

#[test]
fn collect_gpt_against_an_endpoint_nothing_listens_on_stops_before_any_episode() {
    let dir = tempfile::tempdir().unwrap();
    let port = TcpListener::bind("127.0.0.1:0").unwrap().local_addr().unwrap().port();
    let url = format!("http://127.0.0.1:{port}/v1");
    let err = refused(&collect(dir.path(), &url, &[]));
    assert!(err.contains("cannot reach the endpoint") && err.contains(&format!("127.0.0.1:{port}")), "{err}");
    assert!(!dir.path().join("col/episodes").exists());
}

#[test]
fn collect_gpt_gives_up_after_a_run_of_failed_calls_and_resumes_once_the_server_answers() {
    let dir = tempfile::tempdir().unwrap();
    let healthy = Arc::new(AtomicBool::new(false));
    let h = Arc::clone(&healthy);
    let server = MockServer::start(move |_, seen| {
        if h.load(Ordering::SeqCst) {
            Behaviour::Reply(smart_answer(&seen.body))
        } else {
            Behaviour::Status(500, None)
        }
    });
    let url = server.url();
    let err = refused(&collect(dir.path(), &url, &["--set", "collect.max_consecutive_failures=6"]));
    assert!(err.contains("6 calls in a row got no answer") && err.contains("500"), "{err}");
    assert!(err.contains("rally collect-gpt --resume --out col"), "{err}");
    // Stopped within the first episode's first round (8 calls): far fewer than the 48 asked.
    assert!(server.hits() <= 8, "{} calls", server.hits());
    let report = json(&dir.path().join("col/collect.json"));
    assert_eq!(report["finished"].as_array().unwrap().len(), 0, "{report}");
    assert!(report["gave_up"].as_str().unwrap().contains("500"), "{report}");
    // The directory resumes once the server answers, and every episode finishes.
    healthy.store(true, Ordering::SeqCst);
    let out = command(dir.path(), ["collect-gpt", "--resume", "--out", "col", "--quiet"])
        .env_remove("RALLY_FIRST_HOUR_KEY")
        .output()
        .unwrap();
    let line = success(&out, "collect-gpt --resume");
    assert!(line.contains("3 episodes in col (3 new, 0 already there)"), "{line}");
    assert!(line.contains("48 calls (48 to the network, 0 failed)"), "{line}");
}

#[test]
fn out_refuses_a_foreign_or_other_command_s_directory_unless_forced() {
    let dir = tempfile::tempdir().unwrap();
    let eval = |out: &str, extra: &[&str]| {
        let mut args =
            vec!["eval", "--agents", "3", "--episodes", "1", "--set", "episode.steps=20", "--out", out, "-q"];
        args.extend_from_slice(extra);
        rally(dir.path(), &args)
    };
    // A directory with someone's files in it.
    fs::create_dir_all(dir.path().join("notes")).unwrap();
    fs::write(dir.path().join("notes/todo.txt"), "keep me").unwrap();
    let err = refused(&eval("notes", &[]));
    assert!(
        err.contains("notes is not empty and is not a rally run directory") && err.contains("--force"),
        "{err}"
    );
    assert!(!dir.path().join("notes/results.json").exists());
    success(&eval("notes", &["--force"]), "eval --force");
    assert_eq!(fs::read_to_string(dir.path().join("notes/todo.txt")).unwrap(), "keep me");
    // An eval run is an eval run: running eval into it again is fine, another command is not.
    success(&eval("run", &[]), "eval");
    success(&eval("run", &[]), "eval again");
    let out = rally(dir.path(), &["train-pursuer", "--steps", "100", "--out", "run", "-q"]);
    let err = refused(&out);
    assert!(err.contains("holds a `rally eval` run, not `rally train-pursuer`"), "{err}");
    // An empty directory is taken.
    fs::create_dir_all(dir.path().join("empty")).unwrap();
    success(&eval("empty", &[]), "eval into an empty directory");
}
