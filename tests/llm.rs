//! The LLM policies end to end on short seeded episodes: the offline `rules` backend, the
//! OpenAI-compatible client against well-behaved and hostile in-test servers on 127.0.0.1, the
//! response cache, routing, constrained decoding, replay, and the role fallbacks' counts.

use std::sync::{Arc, Mutex};
use std::time::{Duration, Instant};

use rally::config::Config;
use rally::decision::{Fallback, Role, Source, Stage, Verdict};
use rally::env::SwarmEnv;
use rally::llm::{BackendKind, CacheMode, Constrained, LlmConfig, LlmService, ReplayBook, Slot};
use rally::policy::{Decision, PolicyFactory, PolicyKind, RoleSource, make_policy, make_pursuer};
use rally::runner::{EpisodeObserver, EpisodeResult, run_episode};

use super::mock_server::{Behaviour, MockServer, smart_answer};
use crate::support::small_config;

/// Collects every decision round.
#[derive(Default)]
struct Rounds(Vec<(usize, Vec<Decision>)>);

impl EpisodeObserver for Rounds {
    fn on_decision(&mut self, env: &SwarmEnv, d: &[Decision]) {
        self.0.push((env.step_index(), d.to_vec()));
    }
}

/// `n` agents, `decisions` decision rounds of 50 steps, `kind`.
fn config(n: usize, decisions: usize, kind: PolicyKind) -> Config {
    small_config(3, n, 50 * decisions, kind)
}

/// An `openai` backend on `url` with fast failure settings and the cache off.
pub fn openai(url: &str) -> LlmConfig {
    LlmConfig {
        backend: BackendKind::Openai,
        endpoints: vec![url.to_string()],
        api_key_env: String::new(),
        cache: CacheMode::Off,
        connect_timeout: 1.0,
        request_timeout: 2.0,
        retries: 2,
        backoff: 0.01,
        backoff_max: 0.05,
        ..LlmConfig::default()
    }
}

fn run(cfg: &Config, llm: &LlmConfig) -> (EpisodeResult, Vec<(usize, Vec<Decision>)>) {
    let factory = PolicyFactory::new(&cfg.policy, llm, &cfg.env()).unwrap();
    run_with(cfg, &factory)
}

fn run_with(cfg: &Config, factory: &PolicyFactory) -> (EpisodeResult, Vec<(usize, Vec<Decision>)>) {
    let mut policy = factory.make();
    let mut pursuer = make_pursuer(&cfg.pursuer).unwrap();
    let mut rounds = Rounds::default();
    let r = run_episode(&cfg.env(), policy.as_mut(), pursuer.as_mut(), cfg.seed, &mut rounds);
    (r, rounds.0)
}

fn goals(rounds: &[(usize, Vec<Decision>)]) -> Vec<Vec<(usize, Role, usize)>> {
    rounds.iter().map(|(_, d)| d.iter().map(|d| (d.goal, d.role, d.intent)).collect()).collect()
}

#[test]
fn rally_with_the_rules_backend_decides_like_the_rules_policy() {
    // The rally pipeline with the built-in reasoner must reproduce the rules policy exactly:
    // the same sentences, parsed back through the tolerant readers, the same roles.
    let rules = config(8, 4, PolicyKind::Rules);
    let mut rally = config(8, 4, PolicyKind::Rally);
    rally.policy.roles_from = RoleSource::Rules;
    let (_, a) = run(&rules, &LlmConfig::default());
    let (r, b) = run(&rally, &LlmConfig::default());
    assert_eq!(goals(&a), goals(&b));
    assert_eq!((r.llm.calls, r.llm.parsed, r.llm.illegal, r.llm.failed), (64, 64, 0, 0));
    assert_eq!(r.llm.stages[&Stage::Init].calls, 32);
    assert_eq!(r.llm.total_fallbacks(), 0);
    assert!(
        b.iter()
            .all(|(_, d)| d.iter().all(|d| d.consensus_text.starts_with("I recommend going to target [")))
    );
}

#[test]
fn every_llm_policy_runs_offline_with_the_rules_backend() {
    for (kind, per_round) in [
        (PolicyKind::Rally, 12),
        (PolicyKind::OneStage, 6),
        (PolicyKind::Ditto, 6),
        (PolicyKind::Conavgpt, 1),
    ] {
        let cfg = config(6, 2, kind);
        let mut p = make_policy(&cfg.policy).unwrap();
        assert_eq!(p.name(), kind.name());
        let r = run_episode(&cfg.env(), p.as_mut(), make_pursuer(&cfg.pursuer).unwrap().as_mut(), 3, &mut ());
        assert_eq!(r.decisions, 2, "{kind:?}");
        assert_eq!((r.llm.calls, r.llm.parsed), (2 * per_round, 2 * per_round), "{kind:?}: {:?}", r.llm);
        assert_eq!(r.llm.total_fallbacks() + r.llm.role_fallbacks, 0, "{kind:?}");
        assert!(p.last_calls().iter().all(|c| c.source == Source::Rules));
    }
}

#[test]
fn a_well_behaved_server_is_parsed_then_served_from_the_cache() {
    let server = MockServer::start(|_, req| Behaviour::Reply(smart_answer(&req.body)));
    let dir = tempfile::tempdir().unwrap();
    let cfg = config(4, 2, PolicyKind::Rally);
    let llm = LlmConfig {
        cache: CacheMode::Readwrite,
        cache_path: dir.path().join("cache.sqlite").display().to_string(),
        ..openai(&server.url())
    };
    let (first, rounds) = run(&cfg, &llm);
    assert_eq!((first.llm.calls, first.llm.parsed, first.llm.failed), (16, 16, 0), "{:?}", first.llm);
    assert_eq!((server.hits(), first.llm.cache_hits, first.llm.requests), (16, 0, 16));
    assert_eq!((first.llm.prompt_tokens, first.llm.completion_tokens), (1600, 192));
    assert!(rounds.iter().all(|(_, d)| d.iter().all(|d| d.fallback.is_none())));
    // The same seeds at temperature 0 again: no network call, identical results.
    let (again, rounds2) = run(&cfg, &llm);
    assert_eq!(server.hits(), 16, "a cached re-run went to the server");
    assert_eq!(again.llm.cache_hits, 16);
    assert_eq!(serde_json::to_string(&first).unwrap(), serde_json::to_string(&again).unwrap());
    assert_eq!(goals(&rounds), goals(&rounds2));
    // Read-only mode on the same file still hits; a different sampling setting misses.
    let hot = LlmConfig { temperature: 0.7, cache: CacheMode::Read, ..llm.clone() };
    let (_, _) = run(&cfg, &hot);
    assert_eq!(server.hits(), 32, "temperature is part of the key");
}

#[test]
fn prompts_put_the_static_part_first_and_carry_z_i() {
    let server = MockServer::start(|_, req| Behaviour::Reply(smart_answer(&req.body)));
    let mut cfg = config(4, 1, PolicyKind::Rally);
    cfg.control.max_group = 6;
    run(&cfg, &openai(&server.url()));
    let bodies: Vec<serde_json::Value> =
        server.seen().iter().map(|s| serde_json::from_str(&s.body).unwrap()).collect();
    assert_eq!(bodies.len(), 8);
    let system: Vec<&str> = bodies.iter().map(|b| b["messages"][0]["content"].as_str().unwrap()).collect();
    assert!(system.windows(2).all(|w| w[0] == w[1]), "the system part differs between calls");
    assert!(
        system[0].contains("The candidate target points are: [-8, -8], [0, -8]")
            && system[0].contains("Think step")
    );
    let users: Vec<&str> = bodies.iter().map(|b| b["messages"][1]["content"].as_str().unwrap()).collect();
    let cons: Vec<&&str> =
        users.iter().filter(|u| u.contains("I recommend going to target [x, y]")).collect();
    assert_eq!(cons.len(), 4);
    assert!(
        cons.iter().all(|u| u.starts_with("Your role is") && u.contains("At most 6 UAVs")),
        "{}",
        cons[0]
    );
    assert!(
        cons.iter().any(|u| u.contains("- UAV ") && u.contains("intends [") && u.contains(", role ")),
        "{}",
        cons[0]
    );
    assert!(bodies.iter().all(|b| b["temperature"] == 0.0 && b.get("grammar").is_none()));
}

/// Runs rally with `n` agents against a server that always does `b`; every call fails.
fn all_fail(
    b: Behaviour,
    llm: impl Fn(&str) -> LlmConfig,
) -> (EpisodeResult, Vec<(usize, Vec<Decision>)>, usize) {
    let server = MockServer::always(b);
    let cfg = config(4, 2, PolicyKind::Rally);
    let (r, rounds) = run(&cfg, &llm(&server.url()));
    assert_eq!(r.decisions, 2);
    assert_eq!((r.llm.calls, r.llm.failed, r.llm.parsed), (16, 16, 0), "{:?}", r.llm);
    // Stage 1 failed everywhere: intents are the goals flown to; stage 2 too: role fallbacks,
    // and with no valid intent in reach every role keeps its own.
    assert_eq!(r.llm.intent_fallbacks, 8);
    assert_eq!(r.llm.fallbacks.total(), 8);
    for (_, d) in &rounds {
        assert!(d.iter().all(|d| d.fallback == Some(Fallback::OwnIntent) && d.goal == d.intent));
    }
    let by_role: u64 = rounds.iter().flat_map(|(_, d)| d).filter(|d| d.role == Role::Executor).count() as u64;
    assert_eq!(r.llm.fallbacks.executor, by_role);
    (r, rounds, server.hits())
}

#[test]
fn garbage_is_a_counted_failure_without_retries() {
    let (r, _, hits) = all_fail(Behaviour::Garbage, openai);
    assert_eq!((hits, r.llm.retries), (16, 0));
    assert_eq!(r.llm.errors.get("bad-response"), Some(&16));
}

#[test]
fn empty_choices_are_a_counted_failure() {
    let (r, _, _) = all_fail(Behaviour::EmptyChoices, openai);
    assert_eq!(r.llm.errors.get("bad-response"), Some(&16));
}

#[test]
fn server_errors_are_retried_a_bounded_number_of_times() {
    let (r, _, hits) = all_fail(Behaviour::Status(500, None), openai);
    assert_eq!((hits, r.llm.requests, r.llm.retries), (48, 48, 32));
    assert_eq!(r.llm.errors.get("http-500"), Some(&16));
    // A 4xx other than 429 is not retried.
    let (r, _, hits) = all_fail(Behaviour::Status(400, None), openai);
    assert_eq!((hits, r.llm.retries), (16, 0));
    assert_eq!(r.llm.errors.get("http-400"), Some(&16));
}

#[test]
fn dropped_connections_are_retried_then_fall_back() {
    let (r, _, hits) = all_fail(Behaviour::Drop, openai);
    assert_eq!(hits, 48);
    assert_eq!(r.llm.errors.get("connection"), Some(&16));
}

#[test]
fn a_stalled_server_times_out_within_a_bounded_time() {
    let start = Instant::now();
    let llm = |url: &str| LlmConfig { request_timeout: 0.3, retries: 1, ..openai(url) };
    let (r, _, _) = all_fail(Behaviour::Stall(Duration::from_secs(3), "late".into()), llm);
    assert_eq!(r.llm.errors.get("timeout"), Some(&16));
    // 4 stages, each 2 attempts of 0.3 s run concurrently for all agents, plus backoff.
    let took = start.elapsed();
    assert!(took < Duration::from_secs(6), "took {took:?}");
}

#[test]
fn rate_limited_calls_honour_retry_after_then_succeed() {
    // Every first attempt of a call is refused with 429 and Retry-After: 0.2 s.
    let server = MockServer::start(|k, req| {
        if k % 2 == 0 {
            Behaviour::Status(429, Some("0.2".into()))
        } else {
            Behaviour::Reply(smart_answer(&req.body))
        }
    });
    let cfg = config(1, 2, PolicyKind::Rally);
    let llm = LlmConfig { backoff: 0.0, backoff_max: 1.0, ..openai(&server.url()) };
    let start = Instant::now();
    let (r, _) = run(&cfg, &llm);
    assert_eq!((r.llm.calls, r.llm.parsed, r.llm.retries, r.llm.requests), (4, 4, 4, 8), "{:?}", r.llm);
    assert!(start.elapsed() >= Duration::from_millis(800), "Retry-After was not waited for");
}

#[test]
fn illegal_answers_take_the_role_fallbacks() {
    // Stage 1 answers legally ([8, 8]... whatever target is listed first); stage 2 says
    // something off the grid, so every agent falls back by its role.
    let server = MockServer::start(|_, req| {
        if req.body.contains("I recommend going to target [x, y]") {
            Behaviour::Reply("I recommend going to target [3, 3]".into())
        } else {
            Behaviour::Reply(smart_answer(&req.body))
        }
    });
    let cfg = config(6, 2, PolicyKind::Rally);
    let (r, rounds) = run(&cfg, &openai(&server.url()));
    assert_eq!((r.llm.parsed, r.llm.illegal, r.llm.intent_fallbacks), (12, 12, 0));
    assert_eq!(r.llm.fallbacks.total(), 12);
    let count = |role: Role| rounds.iter().flat_map(|(_, d)| d).filter(|d| d.role == role).count() as u64;
    assert_eq!(r.llm.fallbacks.commander, count(Role::Commander));
    assert_eq!(r.llm.fallbacks.coordinator, count(Role::Coordinator));
    assert_eq!(r.llm.fallbacks.executor, count(Role::Executor));
    for (_, d) in &rounds {
        for d in d {
            match d.role {
                Role::Commander => assert_eq!((d.fallback, d.goal), (Some(Fallback::OwnIntent), d.intent)),
                Role::Coordinator => {
                    assert!(matches!(d.fallback, Some(Fallback::Commander | Fallback::OwnIntent)))
                }
                Role::Executor => assert!(matches!(d.fallback, Some(Fallback::Leader | Fallback::OwnIntent))),
                Role::Decoy => unreachable!("three roles"),
            }
        }
    }
}

#[test]
fn one_round_costs_about_two_latencies_not_2n() {
    let server =
        MockServer::start(|_, req| Behaviour::Stall(Duration::from_millis(200), smart_answer(&req.body)));
    let cfg = config(11, 1, PolicyKind::Rally);
    let (r, _) = run(&cfg, &openai(&server.url()));
    assert_eq!(r.llm.parsed, 22);
    let round = r.llm.rounds_ms[0];
    assert!(round < 1500.0, "a round of 11 agents took {round:.0} ms (sequential would be 4400 ms)");
}

#[test]
fn agents_are_routed_to_endpoint_i_mod_k() {
    let a = MockServer::start(|_, req| Behaviour::Reply(smart_answer(&req.body)));
    let b = MockServer::start(|_, req| Behaviour::Reply(smart_answer(&req.body)));
    let cfg = config(5, 1, PolicyKind::OneStage);
    let llm = LlmConfig { endpoints: vec![a.url(), b.url()], ..openai(&a.url()) };
    run(&cfg, &llm);
    // Agents 0, 2, 4 -> a; 1, 3 -> b.
    assert_eq!((a.hits(), b.hits()), (3, 2));
    let ids = |s: &MockServer| {
        let first = |q: &super::mock_server::Seen| {
            let user = super::mock_server::user_message(&q.body);
            user.lines().find(|l| l.starts_with("You are UAV")).unwrap_or("").to_string()
        };
        s.seen().iter().map(first).collect::<Vec<_>>()
    };
    assert!(
        ids(&b).iter().all(|u| u.starts_with("You are UAV 1") || u.starts_with("You are UAV 3")),
        "{:?}",
        ids(&b)
    );
}

#[test]
fn the_api_key_is_sent_but_never_shown() {
    // HOME stands in for a key variable: tests may not set variables (no unsafe code).
    let home = std::env::var("HOME").unwrap_or_default();
    let server = MockServer::start(|_, req| Behaviour::Reply(smart_answer(&req.body)));
    let cfg = config(2, 1, PolicyKind::Rally);
    let llm = LlmConfig { api_key_env: "HOME".into(), ..openai(&server.url()) };
    let factory = PolicyFactory::new(&cfg.policy, &llm, &cfg.env()).unwrap();
    let (r, rounds) = run_with(&cfg, &factory);
    if !home.is_empty() {
        let auth: Vec<String> = server
            .seen()
            .iter()
            .filter_map(|s| s.headers.iter().find(|h| h.0 == "authorization").map(|h| h.1.clone()))
            .collect();
        assert_eq!(auth, vec![format!("Bearer {home}"); 4]);
        let shown = format!("{factory:?} {:?} {}", r, serde_json::to_string(&r).unwrap());
        assert!(!shown.contains(&format!("Bearer {home}")), "the key leaked");
        assert!(rounds.iter().all(|(_, d)| d.iter().all(|d| !d.initial_text.contains(&home))));
    }
}

#[test]
fn constrained_decoding_sends_a_grammar_or_a_regex() {
    for (mode, field) in [(Constrained::LlamaGrammar, "grammar"), (Constrained::GuidedRegex, "guided_regex")]
    {
        let server = MockServer::start(|_, req| Behaviour::Reply(smart_answer(&req.body)));
        let cfg = config(2, 1, PolicyKind::Rally);
        run(&cfg, &LlmConfig { constrained: mode, ..openai(&server.url()) });
        let (mut intents, mut recommends) = (0, 0);
        for s in server.seen() {
            let v: serde_json::Value = serde_json::from_str(&s.body).unwrap();
            let c = v[field].as_str().unwrap_or_else(|| panic!("no {field} in {v}"));
            assert!(c.contains("8, 8") && c.contains("-8, 0"), "{c}");
            intents += usize::from(c.contains("next target point is"));
            recommends += usize::from(c.contains("I recommend going to target"));
        }
        assert_eq!((intents, recommends), (2, 2), "{mode:?}");
    }
}

#[test]
fn replay_reproduces_a_recorded_run_without_a_server() {
    let server = MockServer::start(|k, req| {
        // Some answers illegal, so the replay must reproduce fallbacks too.
        if k % 5 == 0 {
            Behaviour::Reply("region 8".into())
        } else {
            Behaviour::Reply(smart_answer(&req.body))
        }
    });
    let cfg = config(4, 3, PolicyKind::Rally);
    let (r, rounds) = run(&cfg, &openai(&server.url()));
    let mut book = ReplayBook::new();
    for (step, d) in &rounds {
        for (i, d) in d.iter().enumerate() {
            book.insert(cfg.seed, *step, i, Slot::Initial, d.initial_text.clone());
            book.insert(cfg.seed, *step, i, Slot::Consensus, d.consensus_text.clone());
        }
    }
    let replay =
        LlmConfig { backend: BackendKind::Replay, replay: "in-memory".into(), ..LlmConfig::default() };
    let service = Arc::new(LlmService::with_replay(&replay, &cfg.policy.rules, book).unwrap());
    let factory = PolicyFactory::with_service(&cfg.policy, service, &cfg.env()).unwrap();
    let hits = server.hits();
    let (again, rounds2) = run_with(&cfg, &factory);
    assert_eq!(server.hits(), hits);
    assert_eq!(goals(&rounds), goals(&rounds2));
    assert_eq!(
        (again.reward, again.llm.illegal, again.llm.fallbacks),
        (r.reward, r.llm.illegal, r.llm.fallbacks)
    );
}

#[test]
fn ditto_and_conavgpt_read_their_answers_from_a_server() {
    let server = MockServer::start(|_, req| Behaviour::Reply(smart_answer(&req.body)));
    let (r, rounds) = run(&config(4, 1, PolicyKind::Ditto), &openai(&server.url()));
    assert_eq!((r.llm.parsed, r.llm.role_fallbacks), (4, 0));
    assert!(rounds[0].1.iter().all(|d| d.role == Role::Coordinator));
    let (r, rounds) = run(&config(4, 1, PolicyKind::Conavgpt), &openai(&server.url()));
    assert_eq!((r.llm.calls, r.llm.parsed, r.llm.fallbacks.total()), (1, 1, 0));
    let first = rounds[0].1[0].goal;
    assert!(rounds[0].1.iter().all(|d| d.goal == first && d.fallback.is_none()));
}

#[test]
fn a_broken_cache_path_fails_before_any_episode() {
    let cfg = config(2, 1, PolicyKind::Rally);
    let dir = tempfile::tempdir().unwrap();
    std::fs::write(dir.path().join("file"), "x").unwrap();
    let llm = LlmConfig {
        cache: CacheMode::Readwrite,
        cache_path: dir.path().join("file/cache.sqlite").display().to_string(),
        ..openai("http://127.0.0.1:9/v1")
    };
    let e = PolicyFactory::new(&cfg.policy, &llm, &cfg.env()).unwrap_err().to_string();
    assert!(e.contains("cache") && e.contains("file"), "{e}");
}

#[test]
fn the_concurrency_and_rate_limits_hold() {
    use std::sync::atomic::{AtomicUsize, Ordering};
    let (now, peak) = (Arc::new(AtomicUsize::new(0)), Arc::new(AtomicUsize::new(0)));
    let (n2, p2) = (now.clone(), peak.clone());
    let server = MockServer::start(move |_, req| {
        let inside = n2.fetch_add(1, Ordering::SeqCst) + 1;
        p2.fetch_max(inside, Ordering::SeqCst);
        std::thread::sleep(Duration::from_millis(100));
        n2.fetch_sub(1, Ordering::SeqCst);
        Behaviour::Reply(smart_answer(&req.body))
    });
    let cfg = config(6, 1, PolicyKind::OneStage);
    let (r, _) = run(&cfg, &LlmConfig { max_concurrency: 2, ..openai(&server.url()) });
    assert_eq!(r.llm.parsed, 6);
    assert_eq!(peak.load(Ordering::SeqCst), 2, "max_concurrency = 2 was not the peak");
    assert!(r.llm.rounds_ms[0] >= 300.0, "6 calls of 100 ms, 2 at a time: {} ms", r.llm.rounds_ms[0]);
    // 10 starts per second: 6 calls take at least 5 intervals.
    let start = Instant::now();
    let (r, _) = run(&cfg, &LlmConfig { rate_limit_per_s: 10.0, ..openai(&server.url()) });
    assert_eq!(r.llm.parsed, 6);
    assert!(start.elapsed() >= Duration::from_millis(500), "rate limit not applied: {:?}", start.elapsed());
}

#[test]
fn observers_see_every_llm_call_with_prompt_reply_and_verdict() {
    #[derive(Default)]
    struct Calls(Vec<rally::llm::CallTrace>);
    impl EpisodeObserver for Calls {
        fn on_llm_calls(&mut self, _env: &SwarmEnv, calls: &[rally::llm::CallTrace]) {
            self.0.extend_from_slice(calls);
        }
    }
    let server = MockServer::start(|_, req| Behaviour::Reply(smart_answer(&req.body)));
    let cfg = config(3, 2, PolicyKind::Rally);
    let factory = PolicyFactory::new(&cfg.policy, &openai(&server.url()), &cfg.env()).unwrap();
    let mut policy = factory.make();
    let mut calls = Calls::default();
    run_episode(&cfg.env(), policy.as_mut(), make_pursuer(&cfg.pursuer).unwrap().as_mut(), 3, &mut calls);
    assert_eq!(calls.0.len(), 12);
    for c in &calls.0 {
        assert_eq!((c.source, c.verdict, c.attempts), (Source::Network, Verdict::Parsed, 1));
        assert_eq!(c.messages.len(), 2);
        assert!(
            c.reply.as_deref().is_some_and(|r| r.contains("["))
                && c.prompt_tokens == 100
                && c.latency_ms > 0.0
        );
    }
    assert_eq!(calls.0.iter().filter(|c| c.stage == Stage::Cons).count(), 6);
}

/// issue 37: 256 agents against a server that admits 16 requests at a time (50 ms each) and
/// answers 429 with `Retry-After` beyond. With `llm.max_concurrency = 64` the client used to
/// lose 61 of 1,024 calls to its retries; adapting its concurrency to the 429s, it answers every
/// call (none lost, none sent twice once answered), within the rounds' deadline.
#[test]
fn a_client_asked_for_more_concurrency_than_the_server_admits_adapts_and_answers_every_call() {
    let admitted = 16;
    let in_flight = Arc::new(std::sync::atomic::AtomicUsize::new(0));
    let peak = Arc::new(std::sync::atomic::AtomicUsize::new(0));
    let (answered, refused) =
        (Arc::new(Mutex::new(Vec::new())), Arc::new(std::sync::atomic::AtomicUsize::new(0)));
    let server = {
        let (in_flight, peak, answered, refused) =
            (in_flight.clone(), peak.clone(), answered.clone(), refused.clone());
        MockServer::start(move |_, req| {
            use std::sync::atomic::Ordering::SeqCst;
            let now = in_flight.fetch_add(1, SeqCst) + 1;
            if now > admitted {
                in_flight.fetch_sub(1, SeqCst);
                refused.fetch_add(1, SeqCst);
                return Behaviour::Status(429, Some("0.05".into()));
            }
            peak.fetch_max(now, SeqCst);
            std::thread::sleep(Duration::from_millis(50));
            answered.lock().unwrap().push(req.body.clone());
            in_flight.fetch_sub(1, SeqCst);
            Behaviour::Reply(smart_answer(&req.body))
        })
    };
    let layers = rally::config::Layers {
        scenario: Some("scale256".into()),
        sets: vec!["episode.steps=100".into(), "policy.kind=\"rally\"".into()],
        ..Default::default()
    };
    let cfg = rally::config::resolve(&layers).unwrap();
    assert_eq!((cfg.uav.count, cfg.episode.steps / cfg.episode.decision_interval), (256, 2));
    let llm = LlmConfig {
        max_concurrency: 64,
        backoff: 0.05,
        backoff_max: 1.0,
        round_timeout: 60.0,
        ..openai(&server.url())
    };
    // The test process's peak resident memory (VmHWM), in MB: other tests share the process,
    // so it is an upper bound.
    let peak_rss = || {
        let status = std::fs::read_to_string("/proc/self/status").unwrap_or_default();
        status.lines().find_map(|l| l.strip_prefix("VmHWM:")).map(|v| v.trim().to_string())
    };
    let start = Instant::now();
    let (r, _) = run(&cfg, &llm);
    let took = start.elapsed();
    let s = &r.llm;
    let rounds: Vec<String> = s.rounds_ms.iter().map(|ms| format!("{:.1} s", ms / 1e3)).collect();
    eprintln!(
        "256 agents, 2 rounds, max_concurrency 64, server admits {admitted}: {} calls, {} answered, {} failed, \
         {} requests, {} retries, {} 429s, server peak {} in flight, rounds {rounds:?}, {took:.1?} in all, \
         peak RSS {:?}",
        s.calls,
        s.parsed + s.illegal,
        s.failed,
        s.requests,
        s.retries,
        refused.load(std::sync::atomic::Ordering::SeqCst),
        peak.load(std::sync::atomic::Ordering::SeqCst),
        peak_rss(),
    );
    assert_eq!(s.calls, 1024, "256 agents x 2 rounds x 2 stages");
    assert_eq!((s.failed, s.late), (0, 0), "calls lost: {:?}", s.errors);
    // Every call was answered exactly once (a 429 is a refusal, not an answer).
    let answered = answered.lock().unwrap();
    assert_eq!(answered.len(), 1024, "answers sent: {}", answered.len());
    assert_eq!(s.requests as usize, answered.len() + refused.load(std::sync::atomic::Ordering::SeqCst));
    assert!(peak.load(std::sync::atomic::Ordering::SeqCst) <= admitted);
}
