//! RALLY's two-stage consensus against a real local LLM: a llama.cpp server (llama-cpp-python)
//! with SmolLM2-135M-Instruct on 127.0.0.1, which `tests/run.sh` prepares and names in
//! `RALLY_LLM_URL`; `rally eval` and a two-arm `rally experiment` sweep go through it too. A
//! model this small often answers illegally: the test asserts that every call got an answer,
//! that every answer was parsed or fell back by its role, and that the run finished; with
//! constrained decoding (a GBNF grammar) every answer must parse.
//!
//! The tests are `#[ignore = "needs ..."]` (a bare `cargo test` lists them as ignored); `tests/run.sh` runs
//! them with `--include-ignored`, and run so without `RALLY_LLM_URL` they FAIL, saying how to run
//! them.

use rally::config::Config;
use rally::decision::{Fallback, Role, Stage};
use rally::env::SwarmEnv;
use rally::llm::{BackendKind, CacheMode, Constrained, LlmConfig, LlmSummary, Reading, read_recommendation};
use rally::policy::{Decision, PolicyFactory, PolicyKind, make_pursuer};
use rally::runner::{EpisodeObserver, EpisodeResult, run_episode};

use crate::support::{command, json, need_env, small_config, streams};

/// The server URL, or a failing test that says how to get one.
fn server() -> String {
    let url = need_env(
        "RALLY_LLM_URL",
        "The real-LLM tests need an OpenAI-compatible server on 127.0.0.1. Run `bash tests/run.sh` (it \
         builds a llama.cpp server with SmolLM2-135M, starts it on 127.0.0.1 and sets RALLY_LLM_URL), \
         or set RALLY_LLM_URL=http://127.0.0.1:PORT/v1",
    );
    assert!(url.starts_with("http://127.0.0.1:"), "RALLY_LLM_URL must be a server on 127.0.0.1, not {url}");
    url
}

#[derive(Default)]
struct Rounds(Vec<Vec<Decision>>);

impl EpisodeObserver for Rounds {
    fn on_decision(&mut self, _env: &SwarmEnv, d: &[Decision]) {
        self.0.push(d.to_vec());
    }
}

/// One rally episode of 4 agents and 2 decision rounds against `url`.
fn play(url: &str, constrained: Constrained) -> (Config, EpisodeResult, Vec<Vec<Decision>>) {
    let cfg = small_config(1, 4, 100, PolicyKind::Rally);
    let llm = LlmConfig {
        backend: BackendKind::Openai,
        model: "smollm2-135m-instruct".into(),
        endpoints: vec![url.to_string()],
        api_key_env: String::new(),
        cache: CacheMode::Off,
        request_timeout: 300.0,
        retries: 1,
        max_tokens: 64,
        constrained,
        ..LlmConfig::default()
    };
    let factory = PolicyFactory::new(&cfg.policy, &llm, &cfg.env()).unwrap();
    let mut policy = factory.make();
    let mut rounds = Rounds::default();
    let r = run_episode(
        &cfg.env(),
        policy.as_mut(),
        make_pursuer(&cfg.pursuer).unwrap().as_mut(),
        1,
        &mut rounds,
    );
    (cfg, r, rounds.0)
}

/// What the run did (`tests/run.sh` runs these tests with `--nocapture`, so it shows).
fn report(name: &str, r: &EpisodeResult, rounds: &[Vec<Decision>]) {
    let s = LlmSummary::of([&r.llm]);
    let mut text = format!("real LLM ({name}): {} decision rounds\n{}", r.decisions, s.render());
    for (k, d) in rounds.iter().enumerate() {
        for (i, d) in d.iter().enumerate() {
            text.push_str(&format!(
                "round {k} agent {i} {:<11} intent {} goal {} fallback {:?}\n    stage 1: {:?}\n    stage 2: {:?}\n",
                d.role.name(),
                d.intent,
                d.goal,
                d.fallback,
                d.initial_text,
                d.consensus_text
            ));
        }
    }
    eprintln!("{text}");
}

/// Every answer was parsed, or the decision took the fallback of its role.
fn check_fallbacks(cfg: &Config, r: &EpisodeResult, rounds: &[Vec<Decision>]) {
    let grid = SwarmEnv::new(cfg.env(), cfg.seed).goal_points().to_vec();
    let mut by_role = [0u64; 4];
    for d in rounds.iter().flatten() {
        let legal = Reading::of(read_recommendation(&d.consensus_text), &grid, cfg.llm.goal_tolerance).goal();
        match legal {
            Some(g) => assert_eq!((d.goal, d.fallback), (g, None), "{d:?}"),
            None => {
                by_role[d.role.index()] += 1;
                let ok = match d.role {
                    Role::Commander | Role::Decoy => {
                        d.fallback == Some(Fallback::OwnIntent) && d.goal == d.intent
                    }
                    Role::Coordinator => {
                        matches!(d.fallback, Some(Fallback::Commander | Fallback::OwnIntent))
                    }
                    Role::Executor => matches!(d.fallback, Some(Fallback::Leader | Fallback::OwnIntent)),
                };
                assert!(ok, "wrong fallback for {d:?}");
            }
        }
    }
    let f = &r.llm.fallbacks;
    assert_eq!([f.commander, f.coordinator, f.executor, f.decoy], by_role);
}

#[test]
#[ignore = "needs RALLY_LLM_URL (an OpenAI-compatible server on 127.0.0.1; tests/run.sh starts one)"]
fn a_real_llm_plays_a_short_rally_episode() {
    let url = server();
    let (cfg, r, rounds) = play(&url, Constrained::Off);
    report("free text", &r, &rounds);
    assert_eq!(r.decisions, 2, "the run did not finish");
    assert_eq!(r.llm.calls, 16);
    assert_eq!(r.llm.failed, 0, "calls without an answer: {:?}", r.llm.errors);
    assert_eq!(r.llm.parsed + r.llm.illegal, 16);
    assert_eq!(r.llm.stages[&Stage::Init].calls + r.llm.stages[&Stage::Cons].calls, 16);
    assert!(r.llm.prompt_tokens > 16 * 200, "the server reported no usage");
    check_fallbacks(&cfg, &r, &rounds);
}

#[test]
#[ignore = "needs RALLY_LLM_URL (an OpenAI-compatible server on 127.0.0.1; tests/run.sh starts one)"]
fn a_real_llm_under_a_grammar_only_answers_legally() {
    let url = server();
    let (cfg, r, rounds) = play(&url, Constrained::LlamaGrammar);
    report("llama grammar", &r, &rounds);
    assert_eq!((r.decisions, r.llm.calls, r.llm.failed), (2, 16, 0));
    assert_eq!((r.llm.parsed, r.llm.illegal), (16, 0), "a grammar-constrained answer did not parse");
    assert_eq!(r.llm.total_fallbacks(), 0);
    check_fallbacks(&cfg, &r, &rounds);
}

#[test]
#[ignore = "needs RALLY_LLM_URL (an OpenAI-compatible server on 127.0.0.1; tests/run.sh starts one)"]
fn rally_eval_plays_a_short_episode_through_llm_openai() {
    let url = server();
    let tmp = tempfile::tempdir().unwrap();
    let out = command(tmp.path(), ["eval", "--policy", "rally", "--llm", "openai", "--endpoint", &url])
        .args(["--model", "smollm2", "--agents", "3", "--episodes", "1", "--llm-cache", "off"])
        .args(["--out", "run", "--quiet", "--set", "episode.steps=100", "--set", "llm.max_tokens=64"])
        .args(["--set", "llm.request_timeout=300", "--set", "llm.api_key_env=\"\""])
        .output()
        .unwrap();
    eprintln!("rally eval --llm openai against the real LLM:\n{}", streams(&out));
    assert!(out.status.success(), "rally eval failed");
    let llm = json(&tmp.path().join("run/llm.json"));
    let t = &llm["total"];
    assert_eq!((t["calls"].as_u64(), t["failed"].as_u64()), (Some(12), Some(0)), "{llm}");
    assert_eq!(t["parsed"].as_u64().unwrap() + t["illegal"].as_u64().unwrap(), 12);
    let f = &t["fallbacks"];
    let fallbacks: u64 =
        ["commander", "coordinator", "executor", "decoy"].iter().map(|r| f[r].as_u64().unwrap()).sum();
    assert_eq!(
        fallbacks,
        6 - t["stages"]["cons"]["parsed"].as_u64().unwrap(),
        "one fallback per unusable stage-2 answer"
    );
    assert!(llm["latency_p50_ms"].as_f64().unwrap() > 0.0);
}

#[test]
#[ignore = "needs RALLY_LLM_URL (an OpenAI-compatible server on 127.0.0.1; tests/run.sh starts one)"]
fn rally_experiment_runs_a_sweep_through_llm_openai() {
    let url = server();
    let tmp = tempfile::tempdir().unwrap();
    let sweep = r#"
name = "real-llm"
description = "the two-stage policy against a real model, and the rules reasoner beside it"
episodes = 1
seed = 7
baseline = "rally"
metrics = ["reward", "llm_calls", "llm_failed"]
set = ["uav.count=3", "episode.steps=50"]

[[arms]]
name = "rally"
policy = "rally"

[[arms]]
name = "rules"
policy = "rules"
"#;
    std::fs::write(tmp.path().join("sweep.toml"), sweep).unwrap();
    let out = command(tmp.path(), ["experiment", "sweep.toml", "--out", "run", "--jobs", "1", "--quiet"])
        .args(["--llm", "openai", "--endpoint", &url, "--model", "smollm2", "--llm-cache", "off"])
        .args(["--set", "llm.max_tokens=64", "--set", "llm.request_timeout=300"])
        .args(["--set", "llm.api_key_env=\"\""])
        .output()
        .unwrap();
    eprintln!("rally experiment --llm openai against the real LLM:\n{}", streams(&out));
    assert!(out.status.success(), "rally experiment failed");
    let results = json(&tmp.path().join("run/results.json"));
    let mean = |arm: &str, metric: &str| {
        let a = results["arms"].as_array().unwrap().iter().find(|a| a["name"] == arm).unwrap();
        let m = a["metrics"].as_array().unwrap().iter().find(|m| m["metric"] == metric).unwrap();
        m["mean"].as_f64().unwrap()
    };
    // One decision round of 3 agents, two stages: 6 calls, all answered; the rules arm calls none.
    assert_eq!((mean("rally", "llm_calls"), mean("rally", "llm_failed")), (6.0, 0.0), "{results}");
    assert_eq!(mean("rules", "llm_calls"), 0.0);
    assert!(tmp.path().join("run/report.md").is_file());
}
