//! The embedded GGUF backend on this machine (run by `benches/llm_local.sh`, which puts llama.cpp
//! beside it): load time, prompt and generated tokens/s on a real stage-1 prompt (Q4_1 as stored,
//! and re-quantised to Q8_0), and the wall time of one decision round of 8 agents (stage 1 and
//! stage 2, 16 calls, constrained, greedy) with and without the prefix cache and lockstep batching.
//! Seeded scene, greedy decoding: two runs measure the same work. Needs `RALLY_GGUF`; writes the
//! prompt to `target/bench/llm_prompt.txt` for the llama.cpp side.

use std::path::PathBuf;
use std::time::Instant;

use rally::config::Config;
use rally::decision::{Role, Stage};
use rally::env::SwarmEnv;
use rally::llm::local::{LocalConfig, LocalEngine, Requantize, Request, Sampling};
use rally::llm::{
    Ask, BackendKind, LlmConfig, LlmService, LlmStats, NeighbourView, PromptSet, Round, RulesConfig,
    TaskFacts, render_messages,
};
use rally::rng::{Stream, substream};

const GREEDY: Sampling = Sampling { temperature: 0.0, top_p: 1.0 };

fn main() {
    let Some(gguf) = std::env::var("RALLY_GGUF").ok().filter(|p| !p.is_empty()).map(PathBuf::from) else {
        eprintln!("llm_local bench: set RALLY_GGUF to a GGUF file (benches/llm_local.sh does)");
        return;
    };
    let threads = std::env::var("CANDLE_NUM_THREADS").unwrap_or_else(|_| "unset".into());
    println!("llm_local bench: {} (CANDLE_NUM_THREADS={threads})", gguf.display());
    let mut cfg = Config { seed: 3, ..Config::default() };
    cfg.uav.count = 8;
    let env = SwarmEnv::new(cfg.env(), 3);
    let obs = env.observations();
    let round = Round {
        seed: 3,
        step: 0,
        observations: &obs,
        grid: env.goal_points(),
        half_width: env.config().world.arena.half_width,
        min_formation: 3,
        max_formation: 8,
        roles: 3,
        state: &[],
        facts: TaskFacts::default(),
    };
    let prompts = PromptSet::new("").unwrap();
    let messages = render_messages(&prompts, &round, &Ask::new(Stage::Init, 0)).unwrap();

    // Prompt and generation speed, whole prompt (no prefix cache), 32 free tokens.
    for requantize in [Requantize::Q8_0, Requantize::Off] {
        let t0 = Instant::now();
        let lc = LocalConfig { requantize, prefix_cache: false, ..LocalConfig::default() };
        let e = LocalEngine::load(&gguf, &lc).unwrap();
        let load = t0.elapsed().as_secs_f64();
        if requantize == Requantize::Q8_0 {
            let (text, _) = e.model().tokenizer().chat_prompt(&messages);
            let _ = std::fs::create_dir_all("target/bench");
            let _ = std::fs::write("target/bench/llm_prompt.txt", text);
        }
        let max_tokens = if requantize == Requantize::Off { 8 } else { 32 };
        let req = Request { messages: &messages, grammar: None, max_tokens, sampling: GREEDY };
        let mut best = (f64::INFINITY, f64::INFINITY, 0, 0);
        for _ in 0..if requantize == Requantize::Off { 1 } else { 3 } {
            let g = e.generate(&req, &mut substream(0, Stream::Policy, 0)).unwrap();
            let gen_per = g.gen_s / g.tokens.len().max(1) as f64;
            best = (best.0.min(g.prompt_s), best.1.min(gen_per), g.prompt_tokens, g.tokens.len());
        }
        println!(
            "candle {:<5} load {load:.2} s ({} tensors re-quantised) | prompt {} tok: {:.1} tok/s | generated {} tok: {:.1} tok/s",
            format!("{requantize:?}"),
            e.model().requantized(),
            best.2,
            best.2 as f64 / best.0,
            best.3,
            1.0 / best.1
        );
    }

    // One decision round of 8 agents, through the service (the path `rally eval` takes).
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
    for (prefix_cache, batch) in [(false, false), (true, false), (true, true)] {
        let llm = LlmConfig {
            backend: BackendKind::Local,
            model: gguf.display().to_string(),
            max_tokens: 64,
            local: LocalConfig { prefix_cache, batch, ..LocalConfig::default() },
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
        println!(
            "decision round, 8 agents (16 calls): prefix cache {prefix_cache:<5} batch {batch:<5} | first {:.2} s, warm {:.2} s",
            times[0], times[1]
        );
    }
}
