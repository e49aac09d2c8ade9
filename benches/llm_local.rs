//! The embedded GGUF backend on this machine (run by `benches/llm_local.sh`, which puts
//! llama-cpp-python beside it on the same prompts): for 1 and 2 threads, the load time, prompt
//! and generated tokens/s on a real stage-1 prompt, one constrained call, and the wall time of one
//! decision round of 8 agents (stage 1 and stage 2, 16 calls, constrained, greedy) cold (first
//! round after the load) and warm, one call after another and one batch per stage. Also the
//! token counts of each prompt template. Seeded scene, greedy decoding: repeated runs measure the
//! same work. Needs `RALLY_GGUF`; writes the prompts it measured to `target/bench/` for the
//! llama.cpp side.

use std::path::PathBuf;
use std::time::Instant;

use rally::config::Config;
use rally::decision::{DecisionContext, Role, Stage};
use rally::env::SwarmEnv;
use rally::llm::local::{Grammar, LocalConfig, LocalEngine, Request, Sampling};
use rally::llm::{
    Ask, BackendKind, LlmConfig, LlmService, LlmStats, PromptSet, Round, Shape, TaskFacts, render_messages,
};
use rally::reason::{NeighbourView, RulesConfig};
use rally::rng::{Stream, substream};

const GREEDY: Sampling = Sampling { temperature: 0.0, top_p: 1.0 };

/// The asks of one decision round of 8 agents: stage 1, then stage 2 with two neighbours each.
fn round_asks(obs: &[rally::env::Observation]) -> (Vec<Ask>, Vec<Ask>) {
    let init: Vec<Ask> = (0..8).map(|i| Ask::new(Stage::Init, i)).collect();
    let cons: Vec<Ask> = (0..8)
        .map(|i| Ask {
            role: Some([Role::Commander, Role::Coordinator, Role::Executor][i % 3]),
            intent: Some((Some(i % 9), 0.5)),
            neighbours: [(i + 1) % 8, (i + 7) % 8]
                .iter()
                .map(|&j| NeighbourView {
                    agent: j,
                    position: obs[j].position,
                    velocity: obs[j].velocity,
                    intent: Some(j % 9),
                    role: Role::Executor,
                    score: 0.5,
                })
                .collect(),
            ..Ask::new(Stage::Cons, i)
        })
        .collect();
    (init, cons)
}

fn main() {
    let Some(gguf) = std::env::var("RALLY_GGUF").ok().filter(|p| !p.is_empty()).map(PathBuf::from) else {
        eprintln!("llm_local bench: set RALLY_GGUF to a GGUF file (benches/llm_local.sh does)");
        return;
    };
    println!("llm_local bench: {}", gguf.display());
    let mut cfg = Config { seed: 3, ..Config::default() };
    cfg.uav.count = 8;
    let env = SwarmEnv::new(cfg.env(), 3);
    let obs = env.observations();
    let ctx = DecisionContext {
        step: 0,
        observations: &obs,
        reach: &[],
        goal_points: env.goal_points(),
        max_formation: 8,
        min_formation: 3,
        half_width: env.config().world.arena.half_width,
        state: &[],
    };
    let round = Round { seed: 3, ctx: &ctx, roles: 3, facts: TaskFacts::default() };
    let prompts = PromptSet::new("").unwrap();
    let (init, cons) = round_asks(&obs);
    let messages = render_messages(&prompts, &round, &init[0]).unwrap();
    let _ = std::fs::create_dir_all("target/bench");

    // The prompts: tokens per stage (all, static prefix), and the texts for the llama.cpp side.
    let e = LocalEngine::load(&gguf, &LocalConfig { threads: 1, ..LocalConfig::default() }).unwrap();
    let mut texts = Vec::new();
    for (name, asks) in [("stage 1 (intent)", &init), ("stage 2 (consensus)", &cons)] {
        let mut lens = Vec::new();
        for a in asks.iter() {
            let m = render_messages(&prompts, &round, a).unwrap();
            let text = e.chat_prompt(&m);
            lens.push(e.encode(&text).unwrap().len());
            texts.push(text);
        }
        let m = render_messages(&prompts, &round, &asks[0]).unwrap();
        let g = e
            .generate(
                &Request { messages: &m, grammar: None, max_tokens: 1, sampling: GREEDY },
                &mut substream(0, Stream::Policy, 0),
            )
            .unwrap();
        println!(
            "prompt {name}: {}-{} tokens over the 8 agents, static prefix {} tokens (system {} bytes, user {} bytes)",
            lens.iter().min().unwrap(),
            lens.iter().max().unwrap(),
            g.cached_tokens,
            m[0].content.len(),
            m.last().map_or(0, |x| x.content.len())
        );
    }
    let _ = std::fs::write("target/bench/llm_prompt.txt", e.chat_prompt(&messages));
    let _ = std::fs::write("target/bench/llm_round.json", serde_json::to_string(&texts).unwrap());
    drop(e);

    let grammar = Grammar::new(&Shape::of(&init[0], &round), round.ctx.goal_points);
    for threads in [1, 2] {
        // Prompt and generation speed, whole prompt (no prefix cache), 32 free tokens (or
        // LLM_LOCAL_GEN), with flash attention (the default) and without.
        let n_gen = std::env::var("LLM_LOCAL_GEN").ok().and_then(|v| v.parse().ok()).unwrap_or(32);
        for flash_attention in [true, false] {
            let t0 = Instant::now();
            let lc = LocalConfig { threads, prefix_cache: false, flash_attention, ..LocalConfig::default() };
            let e = LocalEngine::load(&gguf, &lc).unwrap();
            let load = t0.elapsed().as_secs_f64();
            let req = Request { messages: &messages, grammar: None, max_tokens: n_gen, sampling: GREEDY };
            let mut best = (f64::INFINITY, f64::INFINITY, 0, 0);
            for _ in 0..3 {
                let g = e.generate(&req, &mut substream(0, Stream::Policy, 0)).unwrap();
                let gen_per = g.gen_s / g.tokens.len().max(1) as f64;
                best = (best.0.min(g.prompt_s), best.1.min(gen_per), g.prompt_tokens, g.tokens.len());
            }
            let fa = if flash_attention { "on " } else { "off" };
            println!(
                "rally local   threads {threads} | flash attention {fa} | load {load:.2} s | prompt {} tok: {:.1} tok/s | generated {} tok: {:.1} tok/s",
                best.2,
                best.2 as f64 / best.0,
                best.3,
                1.0 / best.1
            );
        }
        if std::env::var_os("LLM_LOCAL_SPEED_ONLY").is_some() {
            continue;
        }
        // One constrained stage-1 call, prefix cached (the second of two).
        let e = LocalEngine::load(&gguf, &LocalConfig { threads, ..LocalConfig::default() }).unwrap();
        let req = Request { messages: &messages, grammar: Some(&grammar), max_tokens: 64, sampling: GREEDY };
        let mut one = Vec::new();
        for _ in 0..2 {
            let t0 = Instant::now();
            let g = e.generate(&req, &mut substream(0, Stream::Policy, 0)).unwrap();
            one.push((t0.elapsed().as_secs_f64(), g));
        }
        println!(
            "rally local   threads {threads} | one constrained call: cold {:.2} s, prefix cached {:.2} s ({} of {} prompt tokens cached, {} answer tokens: {:?})",
            one[0].0,
            one[1].0,
            one[1].1.cached_tokens,
            one[1].1.prompt_tokens,
            one[1].1.tokens.len(),
            one[1].1.text
        );
        drop(e);

        // One decision round of 8 agents, through the service (the path `rally eval` takes).
        for (prefix_cache, batch) in [(false, false), (true, false), (true, true)] {
            let llm = LlmConfig {
                backend: BackendKind::Local,
                model: gguf.display().to_string(),
                max_tokens: 64,
                local: LocalConfig { threads, prefix_cache, batch, ..LocalConfig::default() },
                ..LlmConfig::default()
            };
            let service = LlmService::new(&llm, &RulesConfig::default()).unwrap();
            let mut times = Vec::new();
            let mut stats = LlmStats::default();
            for _ in 0..2 {
                let t0 = Instant::now();
                let a = service.answer_all(&round, &init, &mut stats);
                let b = service.answer_all(&round, &cons, &mut stats);
                times.push(t0.elapsed().as_secs_f64());
                assert!(a.iter().chain(&b).all(|x| x.text.is_some()), "a call failed: {a:?}");
            }
            let warm = times[1];
            println!(
                "rally local   threads {threads} | round of 8 agents (16 calls): prefix cache {prefix_cache:<5} batch {batch:<5} | cold {:.2} s, warm {warm:.2} s",
                times[0]
            );
        }
    }
}
