//! The `local` backend's side of [`crate::llm::LlmService`]: the calls of one stage rendered to chat
//! messages, each given the grammar of its answer shape (when constrained) and its own seeded
//! sampling stream, answered as one batch (`llm.local.batch`) or one after another.
//!
//! `llm.round_timeout` does not apply here: a llama.cpp forward pass is not cut short, and
//! stopping between calls would make the seeded answers depend on the machine's speed.

use crate::decision::Source;
use crate::llm::backend::{Backend, Shared};
use crate::llm::{Answer, Ask, CallError, LlmConfig, LlmStats, PromptSet, Round, Shape, render_messages};
use crate::rng::{Rng, Stream, substream};

use super::batch::Generation;
use super::constrain::Grammar;
use super::engine::{LocalEngine, Request};
use super::sample::Sampling;

/// The sampling stream of one call: the episode seed and `llm.seed`, split by step, stage and
/// agent, so an answer does not depend on which other calls ran or in what order.
fn call_rng(cfg: &LlmConfig, round: &Round<'_>, ask: &Ask) -> Rng {
    let seed = round.seed ^ (cfg.seed.max(0) as u64).rotate_left(32);
    let index = (1u64 << 63)
        | ((round.ctx.step as u64) << 24)
        | ((ask.stage.index() as u64) << 16)
        | ask.agent as u64;
    substream(seed, Stream::Policy, index)
}

fn answer(
    g: Result<Generation, super::LocalError>,
    messages: Vec<crate::llm::ChatMessage>,
    ms: f64,
) -> Answer {
    match g {
        Ok(g) => Answer {
            messages,
            prompt_tokens: g.prompt_tokens as u32,
            completion_tokens: g.tokens.len() as u32,
            finish_reason: Some(g.finish.to_string()),
            latency_ms: ms,
            ..Answer::text(g.text, Source::Local)
        },
        Err(e) => Answer {
            messages,
            latency_ms: ms,
            ..Answer::failed(CallError::Local(e.to_string()), Source::Local)
        },
    }
}

impl Backend for LocalEngine {
    fn answer(&self, shared: &Shared, round: &Round<'_>, asks: &[Ask], stats: &mut LlmStats) -> Vec<Answer> {
        answer_local(self, &shared.cfg, &shared.prompts, round, asks, stats)
    }

    fn footprint(&self) -> Option<crate::llm::Footprint> {
        Some(LocalEngine::footprint(self))
    }
}

/// Answers every ask of one stage with the local model, in ask order.
pub fn answer_local(
    engine: &LocalEngine,
    cfg: &LlmConfig,
    prompts: &PromptSet,
    round: &Round<'_>,
    asks: &[Ask],
    stats: &mut LlmStats,
) -> Vec<Answer> {
    let sampling = Sampling { temperature: cfg.temperature, top_p: cfg.top_p };
    let mut out: Vec<Option<Answer>> = vec![None; asks.len()];
    let mut todo: Vec<(usize, Vec<crate::llm::ChatMessage>, Option<Grammar>)> = Vec::new();
    for (k, ask) in asks.iter().enumerate() {
        match render_messages(prompts, round, ask) {
            Ok(m) => {
                let grammar =
                    cfg.local.constrain.then(|| Grammar::new(&Shape::of(ask, round), round.ctx.goal_points));
                todo.push((k, m, grammar));
            }
            Err(e) => {
                out[k] = Some(Answer::failed(CallError::BadResponse(format!("prompt: {e}")), Source::Local));
            }
        }
    }
    let reqs: Vec<Request<'_>> = todo
        .iter()
        .map(|(_, m, g)| Request {
            messages: m,
            grammar: g.as_ref(),
            max_tokens: cfg.max_tokens as usize,
            sampling,
        })
        .collect();
    let mut rngs: Vec<Rng> = todo.iter().map(|(k, _, _)| call_rng(cfg, round, &asks[*k])).collect();
    let t0 = std::time::Instant::now();
    let results: Vec<Result<Generation, super::LocalError>> = if cfg.local.batch && reqs.len() > 1 {
        match engine.generate_batch(&reqs, &mut rngs) {
            Ok(v) => v.into_iter().map(Ok).collect(),
            Err(e) => reqs.iter().map(|_| Err(super::LocalError::Engine(e.to_string()))).collect(),
        }
    } else {
        reqs.iter().zip(rngs.iter_mut()).map(|(r, g)| engine.generate(r, g)).collect()
    };
    let per_call = t0.elapsed().as_secs_f64() * 1e3 / reqs.len().max(1) as f64;
    if let Some((k, _, _)) = todo.first() {
        let cost = stats.costs.entry(asks[*k].stage).or_default();
        for g in results.iter().flatten() {
            cost.calls += 1;
            cost.own_prompt_tokens += (g.prompt_tokens - g.cached_tokens) as u64;
            cost.cached_prompt_tokens += g.cached_tokens as u64;
            cost.decoded_tokens += g.fed_tokens as u64;
            if g.first_in_batch {
                cost.batches += 1;
                cost.decode_steps += g.steps as u64;
                cost.prefill_s += g.prompt_s;
                cost.decode_s += g.gen_s;
            }
        }
    }
    for ((k, messages, _), g) in todo.into_iter().zip(results) {
        let ms = g
            .as_ref()
            .map_or(per_call, |g| if cfg.local.batch { per_call } else { (g.prompt_s + g.gen_s) * 1e3 });
        stats.latencies_ms.push(ms);
        if let Err(e) = &g {
            *stats.errors.entry(CallError::Local(e.to_string()).label()).or_default() += 1;
        }
        out[k] = Some(answer(g, messages, ms));
    }
    out.into_iter()
        .map(|a| a.unwrap_or_else(|| Answer::failed(CallError::NotRecorded, Source::Local)))
        .collect()
}
