//! The `openai` backend ([`Servers`]): every call of a stage rendered to chat messages and looked
//! up in the response cache, then the calls the cache could not answer sent concurrently through
//! the [`ChatClient`] (the fan-out), and their replies stored back.
//!
//! ureq is synchronous, so the fan-out runs one worker thread per call up to
//! `llm.max_concurrency`; on a handful of agents that costs less than an async runtime. The
//! client's own gate and pacer bound what all episodes together send.

use std::sync::Mutex;
use std::sync::atomic::{AtomicUsize, Ordering};
use std::time::Instant;

use super::ask::{Ask, ChatMessage, Round, Shape, render_messages};
use super::backend::{Answer, Backend, Shared, Source};
use super::cache::{ResponseCache, cache_key};
use super::client::{CallOutcome, ChatClient};
use super::config::{CacheMode, Constrained, LlmConfig};
use super::error::{CallError, LlmError};
use super::stats::LlmStats;

/// The `openai` backend's client and cache.
pub(crate) struct Servers {
    client: ChatClient,
    cache: ResponseCache,
}

/// A call the cache could not answer: its ask, messages, constraint, body JSON and cache key.
struct Pending {
    ask: usize,
    messages: Vec<ChatMessage>,
    constraint: Option<String>,
    json: String,
    key: String,
}

impl Servers {
    /// The client for `cfg.endpoints` and the cache `cfg.cache` asks for.
    pub(crate) fn new(cfg: &LlmConfig) -> Result<Self, LlmError> {
        let cache = match cfg.cache {
            CacheMode::Off => ResponseCache::off(),
            mode => ResponseCache::open(std::path::Path::new(&cfg.cache_path), mode)?,
        };
        Ok(Self { client: ChatClient::new(cfg)?, cache })
    }
}

impl Backend for Servers {
    fn answer(&self, shared: &Shared, round: &Round<'_>, asks: &[Ask], stats: &mut LlmStats) -> Vec<Answer> {
        let (client, cache, cfg) = (&self.client, &self.cache, &shared.cfg);
        let mut out: Vec<Option<Answer>> = vec![None; asks.len()];
        let mut todo: Vec<Pending> = Vec::new();
        for (k, ask) in asks.iter().enumerate() {
            let messages = match render_messages(&shared.prompts, round, ask) {
                Ok(m) => m,
                Err(e) => {
                    out[k] =
                        Some(Answer::failed(CallError::BadResponse(format!("prompt: {e}")), Source::Network));
                    continue;
                }
            };
            let shape = Shape::of(ask, round);
            let constraint = match cfg.constrained {
                Constrained::Off => None,
                Constrained::LlamaGrammar => Some(shape.gbnf(round.grid)),
                Constrained::GuidedRegex => Some(shape.regex(round.grid)),
            };
            let json =
                serde_json::to_string(&client.body(&messages, constraint.as_deref())).unwrap_or_default();
            let key = cache_key(json.as_bytes());
            let t0 = Instant::now();
            match cache.get(&key) {
                Ok(Some(reply)) => {
                    stats.cache_hits += 1;
                    out[k] = Some(Answer {
                        text: Some(reply.text),
                        error: None,
                        source: Source::Cache,
                        messages,
                        prompt_tokens: reply.prompt_tokens,
                        completion_tokens: reply.completion_tokens,
                        finish_reason: reply.finish_reason,
                        latency_ms: t0.elapsed().as_secs_f64() * 1e3,
                        attempts: 0,
                    });
                    continue;
                }
                Ok(None) => {}
                Err(_) => stats.cache_errors += 1,
            }
            todo.push(Pending { ask: k, messages, constraint, json, key });
        }
        let outcomes = run_concurrently(todo.len(), cfg.max_concurrency, |t| {
            let p = &todo[t];
            client.call(asks[p.ask].agent, &client.body(&p.messages, p.constraint.as_deref()))
        });
        for (Pending { ask: k, messages, json, key, .. }, outcome) in todo.into_iter().zip(outcomes) {
            stats.requests += outcome.attempts as u64;
            stats.retries += outcome.attempts.saturating_sub(1) as u64;
            stats.latencies_ms.push(outcome.latency.as_secs_f64() * 1e3);
            let latency_ms = outcome.latency.as_secs_f64() * 1e3;
            out[k] = Some(match outcome.result {
                Ok(reply) => {
                    if cache.put(&key, &cfg.model, &json, &reply).is_err() {
                        stats.cache_errors += 1;
                    }
                    Answer {
                        text: Some(reply.text),
                        error: None,
                        source: Source::Network,
                        messages,
                        prompt_tokens: reply.prompt_tokens,
                        completion_tokens: reply.completion_tokens,
                        finish_reason: reply.finish_reason,
                        latency_ms,
                        attempts: outcome.attempts,
                    }
                }
                Err(e) => {
                    *stats.errors.entry(e.label()).or_default() += 1;
                    Answer {
                        messages,
                        latency_ms,
                        attempts: outcome.attempts,
                        ..Answer::failed(e, Source::Network)
                    }
                }
            });
        }
        out.into_iter()
            .map(|a| a.unwrap_or_else(|| Answer::failed(CallError::NotRecorded, Source::Network)))
            .collect()
    }
}

/// Runs `call(0..n)` on up to `limit` scoped threads and returns the results in index order.
fn run_concurrently(n: usize, limit: usize, call: impl Fn(usize) -> CallOutcome + Sync) -> Vec<CallOutcome> {
    if n == 0 {
        return Vec::new();
    }
    if n == 1 {
        return vec![call(0)];
    }
    let next = AtomicUsize::new(0);
    let results: Mutex<Vec<Option<CallOutcome>>> = Mutex::new(vec![None; n]);
    std::thread::scope(|s| {
        for _ in 0..n.min(limit.max(1)) {
            s.spawn(|| {
                loop {
                    let t = next.fetch_add(1, Ordering::Relaxed);
                    if t >= n {
                        break;
                    }
                    let r = call(t);
                    results.lock().unwrap_or_else(|e| e.into_inner())[t] = Some(r);
                }
            });
        }
    });
    let results = results.into_inner().unwrap_or_else(|e| e.into_inner());
    results
        .into_iter()
        .map(|r| {
            r.unwrap_or_else(|| CallOutcome {
                result: Err(CallError::Connection("worker thread stopped".into())),
                attempts: 0,
                latency: std::time::Duration::ZERO,
            })
        })
        .collect()
}
