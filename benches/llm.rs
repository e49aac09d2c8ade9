//! Criterion benches of the LLM backend against in-test servers on 127.0.0.1 (seeded scenes):
//! the client's own cost per call against an instant server, a cache hit, and a whole RALLY
//! decision round of 11 agents (two stages) against a server with a fixed 200 ms latency, whose
//! target is under 3 x 200 ms of wall time (the calls of a stage run concurrently).

#![allow(missing_docs)] // criterion_group! generates undocumented items

#[path = "../tests/mock_server.rs"]
mod mock_server;

use std::hint::black_box;
use std::time::Duration;

use criterion::{Criterion, criterion_group, criterion_main};
use rally::config::Config;
use rally::decision::Stage;
use rally::env::SwarmEnv;
use rally::llm::{
    Ask, BackendKind, CacheMode, ChatClient, LlmConfig, LlmService, LlmStats, ResponseCache, Round,
    TaskFacts, cache_key, render_messages,
};
use rally::policy::{DecisionContext, PolicyFactory, PolicyKind};

use mock_server::{Behaviour, MockServer, smart_answer};

fn openai(url: &str) -> LlmConfig {
    LlmConfig {
        backend: BackendKind::Openai,
        endpoints: vec![url.to_string()],
        api_key_env: String::new(),
        cache: CacheMode::Off,
        ..LlmConfig::default()
    }
}

/// The first decision's inputs of a seeded 11-agent scene.
struct Scene {
    cfg: Config,
    obs: Vec<rally::env::Observation>,
    reach: Vec<Vec<usize>>,
    grid: Vec<rally::math::Vec2>,
    state: Vec<f32>,
}

fn scene(agents: usize) -> Scene {
    let mut cfg = Config::default();
    cfg.uav.count = agents;
    cfg.policy.kind = PolicyKind::Rally;
    let env = SwarmEnv::new(cfg.env(), 7);
    let mut state = Vec::new();
    env.state_vector(&mut state);
    Scene {
        obs: env.observations(),
        reach: (0..agents).map(|i| env.reachable(i, 1)).collect(),
        grid: env.goal_points().to_vec(),
        state,
        cfg,
    }
}

/// The backends' round of `ctx`.
fn round_of<'a>(ctx: &'a DecisionContext<'a>) -> Round<'a> {
    Round { seed: 7, ctx, roles: 3, facts: TaskFacts::default() }
}

impl Scene {
    fn ctx(&self) -> DecisionContext<'_> {
        DecisionContext {
            step: 0,
            observations: &self.obs,
            reach: &self.reach,
            goal_points: &self.grid,
            max_formation: self.cfg.control.max_group,
            min_formation: self.cfg.targets.min_members,
            half_width: self.cfg.arena.half_width,
            state: &self.state,
        }
    }
}

fn client_overhead(c: &mut Criterion) {
    let server = MockServer::always(Behaviour::Reply("I recommend going to target [8, 8]".into()));
    let s = scene(11);
    let client = ChatClient::new(&openai(&server.url())).unwrap();
    let service = LlmService::new(&openai(&server.url()), &s.cfg.policy.rules).unwrap();
    let messages =
        render_messages(service.prompts(), &round_of(&s.ctx()), &Ask::new(Stage::Init, 3)).unwrap();
    let mut g = c.benchmark_group("llm_client");
    g.bench_function("call_instant_server", |b| {
        b.iter(|| {
            let out = client.call(3, &client.body(&messages, None));
            assert!(out.result.is_ok());
            black_box(out)
        })
    });
    g.bench_function("render_call_parse_one_ask", |b| {
        let asks = [Ask::new(Stage::Init, 3)];
        b.iter(|| {
            let mut stats = LlmStats::default();
            black_box(service.answer_all(&round_of(&s.ctx()), &asks, &mut stats))
        })
    });
    g.finish();
}

fn cache_hit(c: &mut Criterion) {
    let dir = tempfile_dir();
    let path = dir.join("bench-cache.sqlite");
    let _ = std::fs::remove_file(&path);
    let server = MockServer::start(|_, req| Behaviour::Reply(smart_answer(&req.body)));
    let s = scene(11);
    let llm = LlmConfig {
        cache: CacheMode::Readwrite,
        cache_path: path.display().to_string(),
        ..openai(&server.url())
    };
    let service = LlmService::new(&llm, &s.cfg.policy.rules).unwrap();
    let asks: Vec<Ask> = (0..11).map(|i| Ask::new(Stage::Init, i)).collect();
    service.answer_all(&round_of(&s.ctx()), &asks, &mut LlmStats::default());
    let cache = ResponseCache::open(&path, CacheMode::Read).unwrap();
    let key = cache_key(b"not there");
    let mut g = c.benchmark_group("llm_cache");
    g.bench_function("stage_of_11_all_hits", |b| {
        b.iter(|| {
            let mut stats = LlmStats::default();
            let a = service.answer_all(&round_of(&s.ctx()), &asks, &mut stats);
            assert_eq!(stats.cache_hits, 11);
            black_box(a)
        })
    });
    g.bench_function("lookup_miss", |b| b.iter(|| black_box(cache.get(&key))));
    g.finish();
    drop(server);
}

fn decision_round(c: &mut Criterion) {
    let server =
        MockServer::start(|_, req| Behaviour::Stall(Duration::from_millis(200), smart_answer(&req.body)));
    let s = scene(11);
    let factory = PolicyFactory::new(&s.cfg.policy, &openai(&server.url()), &s.cfg.env()).unwrap();
    let mut policy = factory.make();
    let mut g = c.benchmark_group("llm_round");
    g.sample_size(10).warm_up_time(Duration::from_secs(1)).measurement_time(Duration::from_secs(6));
    g.bench_function("rally_11_agents_server_200ms", |b| b.iter(|| black_box(policy.decide(&s.ctx()))));
    g.finish();
}

fn tempfile_dir() -> std::path::PathBuf {
    let d = std::env::temp_dir().join(format!("rally-bench-{}", std::process::id()));
    let _ = std::fs::create_dir_all(&d);
    d
}

criterion_group!(benches, client_overhead, cache_hit, decision_round);
criterion_main!(benches);
