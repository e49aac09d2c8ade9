//! The `openai` backend ([`Servers`]): every call of a stage rendered to chat messages and looked
//! up in the response cache, then the calls the cache could not answer sent concurrently through
//! the [`ChatClient`] (the fan-out), and their replies stored back.
//!
//! ureq is synchronous, so the fan-out runs one worker thread per call up to
//! `llm.max_concurrency`; on a handful of agents that costs less than an async runtime. The
//! client's own gate and pacer bound what all episodes together send.
//!
//! A round waits at most `llm.round_timeout` for its calls. The workers are detached threads that
//! own what they send and report over a channel of this round only, so the round can walk away:
//! a call unanswered at the deadline becomes a [`CallError::Late`] answer, and a reply that comes
//! after it is dropped with the channel, never read by a later round nor stored in the cache.

use crate::decision::Source;
use std::sync::Arc;
use std::sync::atomic::{AtomicUsize, Ordering};
use std::sync::mpsc;
use std::time::{Duration, Instant};

use super::answer::Answer;
use super::ask::{ChatMessage, Round, Shape, render_messages};
use super::backend::{Backend, Shared};
use super::cache::{ResponseCache, cache_key};
use super::client::{CallOutcome, ChatClient};
use super::config::{CacheMode, Constrained, LlmConfig};
use super::error::{CallError, LlmError};
use super::parse::Reading;
use super::stats::LlmStats;
use crate::reason::Ask;

/// The `openai` backend's client and cache.
pub(crate) struct Servers {
    client: Arc<ChatClient>,
    cache: ResponseCache,
}

/// A call the cache could not answer: its ask, body JSON and cache key, and what goes to the
/// worker.
struct Pending {
    ask: usize,
    job: Job,
    json: String,
    key: String,
}

/// What a worker sends, owned: the worker may outlive the round.
#[derive(Clone)]
struct Job {
    agent: usize,
    messages: Vec<ChatMessage>,
    constraint: Option<String>,
}

impl Servers {
    /// The client for `cfg.endpoints` and the cache `cfg.cache` asks for.
    pub(crate) fn new(cfg: &LlmConfig) -> Result<Self, LlmError> {
        let cache = match cfg.cache {
            CacheMode::Off => ResponseCache::off(),
            mode => ResponseCache::open(std::path::Path::new(&cfg.cache_path), mode)?,
        };
        Ok(Self { client: Arc::new(ChatClient::new(cfg)?), cache })
    }
}

impl Backend for Servers {
    fn answer(&self, shared: &Shared, round: &Round<'_>, asks: &[Ask], stats: &mut LlmStats) -> Vec<Answer> {
        let (client, cache, cfg) = (&self.client, &self.cache, &shared.cfg);
        let start = Instant::now();
        // No deadline when `round_timeout` is too large for the clock (the wait is then unbounded).
        let deadline = Duration::try_from_secs_f64(cfg.round_timeout).ok().and_then(|d| start.checked_add(d));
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
                Constrained::LlamaGrammar => Some(shape.gbnf(round.ctx.goal_points)),
                Constrained::GuidedRegex => Some(shape.regex(round.ctx.goal_points)),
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
                        reading: Reading::NoAnswer,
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
            let job = Job { agent: ask.agent, messages, constraint };
            todo.push(Pending { ask: k, job, json, key });
        }
        let jobs: Vec<Job> = todo.iter().map(|p| p.job.clone()).collect();
        let outcomes = fan_out(client, jobs, cfg.max_concurrency, deadline);
        for (Pending { ask: k, job, json, key }, outcome) in todo.into_iter().zip(outcomes) {
            let outcome = outcome.unwrap_or_else(|| CallOutcome {
                result: Err(CallError::Late),
                attempts: 0,
                latency: start.elapsed(),
            });
            let messages = job.messages;
            // A late call's attempts are not known (it may still be running) and its latency
            // is only the round's wait: neither is counted.
            if matches!(outcome.result, Err(CallError::Late)) {
                stats.late += 1;
            } else {
                stats.requests += outcome.attempts as u64;
                stats.retries += outcome.attempts.saturating_sub(1) as u64;
                stats.latencies_ms.push(outcome.latency.as_secs_f64() * 1e3);
            }
            let latency_ms = outcome.latency.as_secs_f64() * 1e3;
            out[k] = Some(match outcome.result {
                Ok(reply) => {
                    if cache.put(&key, &cfg.model, &json, &reply).is_err() {
                        stats.cache_errors += 1;
                    }
                    Answer {
                        text: Some(reply.text),
                        reading: Reading::NoAnswer,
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

/// Sends `jobs` on up to `limit` detached worker threads and collects their outcomes until
/// `deadline` (or all came back): in job order, `None` for a call still unanswered then (running,
/// or never started because the round was over). No deadline waits for every call.
fn fan_out(
    client: &Arc<ChatClient>,
    jobs: Vec<Job>,
    limit: usize,
    deadline: Option<Instant>,
) -> Vec<Option<CallOutcome>> {
    let n = jobs.len();
    let mut out: Vec<Option<CallOutcome>> = vec![None; n];
    if n == 0 {
        return out;
    }
    let jobs = Arc::new(jobs);
    let next = Arc::new(AtomicUsize::new(0));
    let (tx, rx) = mpsc::channel::<(usize, CallOutcome)>();
    for _ in 0..n.min(limit.max(1)) {
        let (client, jobs, next, tx) = (client.clone(), jobs.clone(), next.clone(), tx.clone());
        let worker = move || {
            loop {
                let t = next.fetch_add(1, Ordering::Relaxed);
                let Some(job) = jobs.get(t) else { break };
                if deadline.is_some_and(|d| Instant::now() >= d) {
                    break;
                }
                let body = client.body(&job.messages, job.constraint.as_deref());
                let outcome = client.call_until(job.agent, &body, deadline);
                // A closed channel: the round is over, and this late reply goes nowhere.
                if tx.send((t, outcome)).is_err() {
                    break;
                }
            }
        };
        // A worker that cannot start leaves its share to the others (or, with none, to the
        // disconnected channel below).
        let _ = std::thread::Builder::new().name("rally-llm".into()).spawn(worker);
    }
    drop(tx);
    let stopped = || CallOutcome {
        result: Err(CallError::Connection("worker thread stopped".into())),
        attempts: 0,
        latency: Duration::ZERO,
    };
    for _ in 0..n {
        let got = match deadline {
            Some(d) => rx.recv_timeout(d.saturating_duration_since(Instant::now())),
            None => rx.recv().map_err(|_| mpsc::RecvTimeoutError::Disconnected),
        };
        match got {
            Ok((t, outcome)) => out[t] = Some(outcome),
            // The deadline: whatever is missing is late.
            Err(mpsc::RecvTimeoutError::Timeout) => break,
            // Every worker is gone: past the deadline they stop taking calls (those are late);
            // before it, none could start or they died.
            Err(mpsc::RecvTimeoutError::Disconnected) => {
                if deadline.is_some_and(|d| Instant::now() >= d) {
                    break;
                }
                for o in out.iter_mut().filter(|o| o.is_none()) {
                    *o = Some(stopped());
                }
                break;
            }
        }
    }
    out
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_silent_server_makes_every_call_late_at_the_deadline() {
        // A listener that accepts connections (the kernel does) but never answers: without the
        // round deadline the fan-out would wait out the request timeout and its retries.
        let listener = std::net::TcpListener::bind("127.0.0.1:0").unwrap();
        let url = format!("http://{}/v1", listener.local_addr().unwrap());
        let cfg = LlmConfig { endpoints: vec![url], api_key_env: String::new(), ..LlmConfig::default() };
        let client = Arc::new(ChatClient::new(&cfg).unwrap());
        let msg = vec![ChatMessage::new("user", "hello")];
        let jobs: Vec<Job> =
            (0..3).map(|agent| Job { agent, messages: msg.clone(), constraint: None }).collect();
        let start = Instant::now();
        let out = fan_out(&client, jobs, 2, Some(start + Duration::from_millis(300)));
        let waited = start.elapsed();
        assert!(out.iter().all(Option::is_none), "{out:?}");
        assert!(waited >= Duration::from_millis(300) && waited < Duration::from_secs(5), "{waited:?}");
        // Without jobs there is nothing to wait for.
        assert!(fan_out(&client, Vec::new(), 2, Some(Instant::now())).is_empty());
    }

    #[test]
    fn a_call_that_starts_after_its_deadline_is_late_and_sends_nothing() {
        let listener = std::net::TcpListener::bind("127.0.0.1:0").unwrap();
        listener.set_nonblocking(true).unwrap();
        let url = format!("http://{}/v1", listener.local_addr().unwrap());
        let cfg = LlmConfig { endpoints: vec![url], api_key_env: String::new(), ..LlmConfig::default() };
        let client = ChatClient::new(&cfg).unwrap();
        let msg = vec![ChatMessage::new("user", "hello")];
        let o = client.call_until(0, &client.body(&msg, None), Some(Instant::now()));
        assert_eq!((o.result, o.attempts), (Err(CallError::Late), 0));
        assert!(listener.accept().is_err(), "a late call connected");
    }
}
