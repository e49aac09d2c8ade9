//! What the test modules share: running the real `rally` binary in a temp directory ([`rally`],
//! [`ok`], [`command`], [`success`]), reading what it wrote ([`json`], [`jsonl`], [`text`]), the
//! small seeded [`Config`] most episode tests start from ([`small_config`]), and the environment
//! variables of the tests that need a model or a server ([`need_env`]).
//!
//! Tests that need `RALLY_GGUF` or `RALLY_LLM_URL` are `#[ignore = "needs ..."]`, so a bare
//! `cargo test --release` lists them as ignored; `tests/run.sh` runs them with
//! `--include-ignored`, and run that way without the variable they fail, saying how to run them.

use std::ffi::OsStr;
use std::fs;
use std::path::Path;
use std::process::{Command, Output, Stdio};

use rally::config::Config;
use rally::policy::PolicyKind;
use serde_json::Value;

/// `rally ARGS` in `dir` with a closed stdin, not yet started (add env vars, pipes, ...).
pub fn command<I, S>(dir: &Path, args: I) -> Command
where
    I: IntoIterator<Item = S>,
    S: AsRef<OsStr>,
{
    let mut c = Command::new(env!("CARGO_BIN_EXE_rally"));
    c.args(args).current_dir(dir).stdin(Stdio::null());
    c
}

/// Runs `rally ARGS` in `dir` with a closed stdin.
pub fn rally(dir: &Path, args: &[&str]) -> Output {
    command(dir, args).output().expect("cannot start the rally binary")
}

/// Runs `rally ARGS`, asserts success, and returns stdout.
pub fn ok(dir: &Path, args: &[&str]) -> String {
    success(&rally(dir, args), &format!("rally {args:?}"))
}

/// Asserts that `out` (of `what`) succeeded, printing both streams if not; returns stdout.
pub fn success(out: &Output, what: &str) -> String {
    assert!(
        out.status.success(),
        "{what} failed ({:?})\n--- stdout\n{}\n--- stderr\n{}",
        out.status,
        text(&out.stdout),
        text(&out.stderr)
    );
    String::from_utf8(out.stdout.clone()).expect("stdout is not UTF-8")
}

/// Runs `rally ARGS` in `dir`, killed after `limit`: its exit code (`None` for a signal) and
/// stderr, or `Err` naming a hang. Stderr is read while it runs, so a long panic message cannot
/// fill the pipe and pass for a hang.
pub fn run_limited(
    dir: &Path,
    args: &[&str],
    limit: std::time::Duration,
) -> Result<(Option<i32>, String), String> {
    use std::io::Read;
    let mut child = command(dir, args)
        .stdout(Stdio::null())
        .stderr(Stdio::piped())
        .spawn()
        .map_err(|e| format!("{args:?}: cannot start rally: {e}"))?;
    let mut pipe = child.stderr.take().expect("stderr is piped");
    let reader = std::thread::spawn(move || {
        let mut buf = Vec::new();
        let _ = pipe.read_to_end(&mut buf);
        buf
    });
    let start = std::time::Instant::now();
    let status = loop {
        match child.try_wait() {
            Ok(Some(status)) => break status,
            Ok(None) if start.elapsed() > limit => {
                let _ = child.kill();
                let _ = child.wait();
                return Err(format!("{args:?}: still running after {} s (a hang)", limit.as_secs()));
            }
            Ok(None) => std::thread::sleep(std::time::Duration::from_millis(5)),
            Err(e) => return Err(format!("{args:?}: cannot wait: {e}")),
        }
    };
    let stderr = text(&reader.join().unwrap_or_default());
    Ok((status.code(), stderr))
}

/// Bytes as text (lossy: a test failure must still show what was there).
pub fn text(b: &[u8]) -> String {
    String::from_utf8_lossy(b).into_owned()
}

/// Both streams of `o`, labelled, for assertion messages.
pub fn streams(o: &Output) -> String {
    format!("stdout:\n{}\nstderr:\n{}", text(&o.stdout), text(&o.stderr))
}

/// A JSON file, parsed.
pub fn json(path: &Path) -> Value {
    let bytes = fs::read(path).unwrap_or_else(|e| panic!("cannot read {}: {e}", path.display()));
    serde_json::from_slice(&bytes).unwrap_or_else(|e| panic!("{} is not JSON: {e}", path.display()))
}

/// A JSON-lines file, one value per line.
pub fn jsonl(path: &Path) -> Vec<Value> {
    fs::read_to_string(path)
        .unwrap_or_else(|e| panic!("cannot read {}: {e}", path.display()))
        .lines()
        .map(|l| serde_json::from_str(l).unwrap())
        .collect()
}

/// The defaults with `seed`, `agents` UAVs, `steps`-step episodes and the policy `kind`.
pub fn small_config(seed: u64, agents: usize, steps: usize, kind: PolicyKind) -> Config {
    let mut cfg = Config { seed, ..Config::default() };
    cfg.uav.count = agents;
    cfg.episode.steps = steps;
    cfg.policy.kind = kind;
    cfg
}

/// The value of the environment variable `var`, or a failing test that says `how` to get one.
/// (The tests calling this are `#[ignore = "needs ..."]`: only `--include-ignored` runs them.)
pub fn need_env(var: &str, how: &str) -> String {
    match std::env::var(var) {
        Ok(v) if !v.trim().is_empty() => v,
        _ => panic!("{var} is not set: this test needs it. {how}"),
    }
}

/// The llama.cpp threads of the embedded-backend tests: `RALLY_LLM_THREADS` (tests/run.sh gives
/// them both cores once the real-LLM server is idle), else 1 (a server may share the cores).
/// Only the embedded-backend tests (feature `local-llm`) read it.
#[cfg_attr(not(feature = "local-llm"), allow(dead_code))]
pub fn llm_threads() -> usize {
    std::env::var("RALLY_LLM_THREADS")
        .ok()
        .and_then(|v| v.trim().parse().ok())
        .filter(|&n| n >= 1)
        .unwrap_or(1)
}

/// `cfg` under the reward's readings before the calibration (configs/presets/reward-v1.toml:
/// depth summed over the agents, E per UAV) with `navigation`: a reward whose gradient a short
/// training follows within a test's budget (under the calibrated reward, uniformly random goals
/// score near a short-trained network on RALLY's and CIHRL's tasks alike).
pub fn reward_v1(
    mut cfg: rally::config::Config,
    navigation: rally::env::Navigation,
) -> rally::config::Config {
    use rally::env::{AgentSum, DangerTime, EnemyForm};
    cfg.reward.navigation = navigation;
    cfg.reward.enemy_form = EnemyForm::Depth;
    cfg.reward.enemy_agents = AgentSum::Sum;
    cfg.reward.danger_time = DangerTime::PerUav;
    cfg
}
