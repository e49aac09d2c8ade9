//! `llm.round_timeout` against an in-test server that stalls every tenth request far beyond it:
//! each stalled call is abandoned at its round's deadline, counted as failed and late, and its
//! agent falls back by role; the episode's wall time is bounded by the round timeout, not by the
//! stalls.

use std::time::{Duration, Instant};

use rally::config::{Config, Layers, resolve};
use rally::decision::Stage;
use rally::llm::{BackendKind, CacheMode, LlmConfig};
use rally::policy::{PolicyFactory, PolicyKind, make_pursuer};
use rally::runner::run_episode;

use super::mock_server::{Behaviour, MockServer, smart_answer};

/// The round timeout of the test, in s.
const ROUND: f64 = 0.5;
/// How long a stalled request hangs: far past the round timeout, well inside the request timeout.
const STALL: Duration = Duration::from_secs(30);

#[test]
fn stalled_calls_are_late_and_the_episode_is_bounded_by_the_round_timeout() {
    // A decision round used to wait for its slowest call: one stalled request held the whole
    // swarm for the request timeout (60 s), and every retry of it.
    // The server counts requests from 0 as they arrive; requests 9, 19, ..., 159 stall.
    let server = MockServer::start(|k, req| {
        let text = smart_answer(&req.body);
        if k % 10 == 9 { Behaviour::Stall(STALL, text) } else { Behaviour::Reply(text) }
    });
    let mut cfg = Config { seed: 5, ..Config::default() };
    cfg.uav.count = 4;
    cfg.episode.steps = 50 * 20;
    cfg.policy.kind = PolicyKind::Rally;
    let llm = LlmConfig {
        backend: BackendKind::Openai,
        endpoints: vec![server.url()],
        api_key_env: String::new(),
        cache: CacheMode::Off,
        request_timeout: 60.0,
        round_timeout: ROUND,
        ..LlmConfig::default()
    };
    let factory = PolicyFactory::new(&cfg.policy, &llm, &cfg.env()).unwrap();
    let mut policy = factory.make();
    let start = Instant::now();
    let r = run_episode(
        &cfg.env(),
        policy.as_mut(),
        make_pursuer(&cfg.pursuer).unwrap().as_mut(),
        cfg.seed,
        &mut (),
    );
    let wall = start.elapsed().as_secs_f64();

    // 20 rounds x 2 stages x 4 agents, each sent once: a late call is never retried.
    assert_eq!((r.decisions, r.llm.calls, server.hits()), (20, 160, 160), "{:?}", r.llm);
    // 16 stalled requests, each in its own stage (they are 10 apart, a stage holds 4).
    let l = &r.llm;
    assert_eq!((l.late, l.failed, l.parsed, l.illegal), (16, 16, 144, 0), "{l:?}");
    assert_eq!(l.calls, l.parsed + l.illegal + l.failed, "late calls are among the failed ones");
    assert_eq!(l.errors.get("late"), Some(&16), "{:?}", l.errors);
    assert_eq!(l.errors.values().sum::<u64>(), 16, "nothing failed but the stalls: {:?}", l.errors);
    // Request k is in stage k / 4 of the episode (even: stage 1, odd: stage 2): stalls at
    // stages 2, 4, 7, 9, 12, 14, 17, 19, ..., 39, eight of each kind.
    assert_eq!((l.stages[&Stage::Init].failed, l.stages[&Stage::Cons].failed), (8, 8));
    // The fallbacks by role: a late stage-1 answer flies the agent's intent, a late stage-2
    // answer takes its role's fallback.
    assert_eq!((l.intent_fallbacks, l.fallbacks.total()), (8, 8), "{l:?}");
    // 16 stages waited out their round timeout (8 s); the other 24 are quick. Waiting for a
    // single stall would take 30 s.
    let bound = 20.0 * ROUND + 15.0;
    assert!(wall <= bound, "the episode took {wall:.1} s, over {bound} s");
    assert!(wall >= 16.0 * ROUND, "{wall:.1} s: the stalled rounds did not wait their timeout");
    drop(server);
}

#[test]
fn a_round_timeout_that_is_not_positive_and_finite_is_a_one_line_error_naming_it() {
    for bad in ["0", "-1.5", "nan", "inf"] {
        let set = format!("llm.round_timeout={bad}");
        let layers = Layers { sets: vec![set.clone()], ..Layers::default() };
        let e = resolve(&layers).expect_err(&set).to_string();
        assert!(!e.contains('\n'), "not one line: {e:?}");
        // NaN and inf meet the generic finiteness check first; both rules name the key.
        assert!(e.contains("llm.round_timeout = ") && e.contains("finite"), "{e}");
        assert!(e.contains(&format!("(from --set {set})")), "{e}");
    }
    assert_eq!(resolve(&Layers::default()).unwrap().llm.round_timeout, 300.0);
}
