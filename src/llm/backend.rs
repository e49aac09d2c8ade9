//! [`LlmService`]: answers the calls of one stage for every agent at once, from the configured
//! backend: `rules` (the built-in reasoner writes the sentences), `openai` (rendered prompts, the
//! response cache, then concurrent HTTP calls on scoped threads), or `replay` (recorded answers).
//! One service is shared by every episode of a run, so the client's concurrency and rate limits
//! hold for the whole run.
//!
//! Nothing here fails a decision: a call that cannot be answered comes back as an [`Answer`]
//! without text, and is counted.

use std::sync::Mutex;
use std::sync::atomic::{AtomicUsize, Ordering};
use std::time::Instant;

use crate::env::Role;
use crate::math::{Real, Vec2};

use super::ask::{Ask, ChatMessage, Round, Shape, Stage, render_messages};
use super::cache::{ResponseCache, cache_key};
use super::client::{CallOutcome, ChatClient};
use super::config::{BackendKind, CacheMode, Constrained, LlmConfig};
use super::error::{CallError, LlmError};
use super::prompt::PromptSet;
use super::replay::{ReplayBook, Slot};
use super::rules::{Intent, Message, RulesConfig, RulesReasoner};
use super::sentence::format_point;
use super::stats::LlmStats;

/// Where an answer came from.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Source {
    /// The built-in rules reasoner.
    Rules,
    /// The response cache.
    Cache,
    /// A server.
    Network,
    /// A recorded decision.
    Replay,
    /// The in-process GGUF model.
    Local,
}

/// One call's answer.
#[derive(Clone, Debug, PartialEq)]
pub struct Answer {
    /// The reply text; `None` when the call got no answer.
    pub text: Option<String>,
    /// Why there is no answer.
    pub error: Option<CallError>,
    /// Where it came from.
    pub source: Source,
    /// The messages sent (empty for `rules` and `replay`).
    pub messages: Vec<ChatMessage>,
    /// Prompt tokens.
    pub prompt_tokens: u32,
    /// Completion tokens.
    pub completion_tokens: u32,
    /// Why generation stopped, when a server said.
    pub finish_reason: Option<String>,
    /// Wall time of the call, in ms.
    pub latency_ms: f64,
    /// HTTP attempts (0 when no request was sent).
    pub attempts: u32,
}

impl Answer {
    pub(crate) fn text(text: String, source: Source) -> Self {
        Self {
            text: Some(text),
            error: None,
            source,
            messages: Vec::new(),
            prompt_tokens: 0,
            completion_tokens: 0,
            finish_reason: None,
            latency_ms: 0.0,
            attempts: 0,
        }
    }

    pub(crate) fn failed(error: CallError, source: Source) -> Self {
        Self { text: None, error: Some(error), ..Self::text(String::new(), source) }
    }
}

enum Backend {
    Rules(RulesReasoner),
    Openai(Box<Servers>),
    Replay(ReplayBook),
    #[cfg(feature = "local-llm")]
    Local(Box<super::local::LocalEngine>),
}

/// The `openai` backend's client and cache.
struct Servers {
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

/// The LLM backend of a run.
pub struct LlmService {
    cfg: LlmConfig,
    prompts: PromptSet,
    rules: RulesReasoner,
    backend: Backend,
}

impl std::fmt::Debug for LlmService {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("LlmService")
            .field("backend", &self.cfg.backend)
            .field("model", &self.cfg.model)
            .finish()
    }
}

impl LlmService {
    /// The service `cfg` describes; `rules` are the reasoner's weights (for the `rules` backend
    /// and the rules CoNavGPT planner). Backend `replay` needs [`LlmService::with_replay`].
    pub fn new(cfg: &LlmConfig, rules: &RulesConfig) -> Result<Self, LlmError> {
        if cfg.backend == BackendKind::Replay {
            return Err(LlmError::Replay(
                "the replay backend needs recorded decisions (a ReplayBook)".into(),
            ));
        }
        Self::build(cfg, rules, None)
    }

    /// A `replay` service answering from `book` (whatever `cfg.backend` says).
    pub fn with_replay(cfg: &LlmConfig, rules: &RulesConfig, book: ReplayBook) -> Result<Self, LlmError> {
        Self::build(cfg, rules, Some(book))
    }

    fn build(cfg: &LlmConfig, rules: &RulesConfig, book: Option<ReplayBook>) -> Result<Self, LlmError> {
        let mut prompts = PromptSet::new(&cfg.prompt_dir)?;
        prompts.set_few_shot(cfg.few_shot);
        let reasoner = RulesReasoner::new(rules.clone());
        let backend = match (book, cfg.backend) {
            (Some(book), _) => Backend::Replay(book),
            (None, BackendKind::Openai) => {
                let cache = match cfg.cache {
                    CacheMode::Off => ResponseCache::off(),
                    mode => ResponseCache::open(std::path::Path::new(&cfg.cache_path), mode)?,
                };
                Backend::Openai(Box::new(Servers { client: ChatClient::new(cfg)?, cache }))
            }
            (None, BackendKind::Local) => local_backend(cfg)?,
            (None, _) => Backend::Rules(reasoner.clone()),
        };
        let mut cfg = cfg.clone();
        if matches!(backend, Backend::Replay(_)) {
            cfg.backend = BackendKind::Replay;
        }
        Ok(Self { cfg, prompts, rules: reasoner, backend })
    }

    /// The backend in use.
    pub fn backend(&self) -> BackendKind {
        self.cfg.backend
    }

    /// The configuration.
    pub fn config(&self) -> &LlmConfig {
        &self.cfg
    }

    /// The prompt templates.
    pub fn prompts(&self) -> &PromptSet {
        &self.prompts
    }

    /// Answers every ask of one stage (concurrently for `openai`), in ask order, and counts the
    /// run-dependent figures (cache hits, requests, retries, latencies, errors) into `stats`.
    pub fn answer_all(&self, round: &Round<'_>, asks: &[Ask], stats: &mut LlmStats) -> Vec<Answer> {
        match &self.backend {
            Backend::Rules(r) => {
                asks.iter().map(|a| Answer::text(rules_answer(r, round, a), Source::Rules)).collect()
            }
            Backend::Replay(book) => asks
                .iter()
                .map(|a| match book.get(round.seed, round.step, a.agent, Slot::of(a.stage)) {
                    Some(t) => Answer::text(t.to_string(), Source::Replay),
                    None => Answer::failed(CallError::NotRecorded, Source::Replay),
                })
                .collect(),
            Backend::Openai(s) => self.ask_servers(&s.client, &s.cache, round, asks, stats),
            #[cfg(feature = "local-llm")]
            Backend::Local(e) => super::local::answer_local(e, &self.cfg, &self.prompts, round, asks, stats),
        }
    }

    fn ask_servers(
        &self,
        client: &ChatClient,
        cache: &ResponseCache,
        round: &Round<'_>,
        asks: &[Ask],
        stats: &mut LlmStats,
    ) -> Vec<Answer> {
        let mut out: Vec<Option<Answer>> = vec![None; asks.len()];
        let mut todo: Vec<Pending> = Vec::new();
        for (k, ask) in asks.iter().enumerate() {
            let messages = match render_messages(&self.prompts, round, ask) {
                Ok(m) => m,
                Err(e) => {
                    out[k] =
                        Some(Answer::failed(CallError::BadResponse(format!("prompt: {e}")), Source::Network));
                    continue;
                }
            };
            let shape = Shape::of(ask, round);
            let constraint = match self.cfg.constrained {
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
        let outcomes = run_concurrently(todo.len(), self.cfg.max_concurrency, |t| {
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
                    if cache.put(&key, &self.cfg.model, &json, &reply).is_err() {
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

    /// The rules reasoner (the role seam's stand-in for RMIX uses its scores).
    pub fn reasoner(&self) -> &RulesReasoner {
        &self.rules
    }
}

/// The `local` backend: the GGUF file `cfg.model` loaded once.
#[cfg(feature = "local-llm")]
fn local_backend(cfg: &LlmConfig) -> Result<Backend, LlmError> {
    let engine = super::local::LocalEngine::load(std::path::Path::new(&cfg.model), &cfg.local)
        .map_err(|e| LlmError::Local(format!("{}: {e}", cfg.model)))?;
    Ok(Backend::Local(Box::new(engine)))
}

#[cfg(not(feature = "local-llm"))]
fn local_backend(_cfg: &LlmConfig) -> Result<Backend, LlmError> {
    Err(LlmError::Local(
        "this build has no local backend (rebuild with the cargo feature `local-llm`)".into(),
    ))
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

/// What the rules reasoner answers to `ask`: the same sentences an LLM is asked for.
fn rules_answer(r: &RulesReasoner, round: &Round<'_>, ask: &Ask) -> String {
    let Some(o) = round.observations.get(ask.agent) else { return String::new() };
    let (grid, hw) = (round.grid, round.half_width);
    match ask.stage {
        Stage::Init | Stage::OneStage => r.intent(o, grid, hw).text,
        Stage::Ditto => {
            // Self-cognition without neighbours: lead when leading is a choice (DITTO's greed).
            let roles = Role::set(round.roles);
            let role = if roles.contains(&Role::Commander) { Role::Commander } else { roles[0] };
            format!("My role is {}. {}", role.name(), r.intent(o, grid, hw).text)
        }
        Stage::Cons => {
            let (goal, score) = ask.intent.unwrap_or((None, 0.0));
            let own = Intent { goal: goal.unwrap_or(o.goal), score, priority: "", text: String::new() };
            let msgs: Vec<Message> = ask
                .neighbours
                .iter()
                .filter_map(|n| {
                    Some(Message {
                        agent: n.agent,
                        position: n.position,
                        velocity: n.velocity,
                        intent: n.intent?,
                        role: n.role,
                        score: n.score,
                    })
                })
                .collect();
            let role = ask.role.unwrap_or(Role::Executor);
            r.consensus(&own, role, &msgs, grid, round.min_formation).1
        }
        Stage::Central => central_plan(r, round),
    }
}

/// The rules CoNavGPT planner: active targets by urgency, each filled with the nearest agents up
/// to `max(C_min, ceil(n / K))` (at most C_max); the rest join their nearest target.
fn central_plan(r: &RulesReasoner, round: &Round<'_>) -> String {
    let obs = round.observations;
    let n = obs.len();
    let targets: Vec<(usize, Vec2)> = obs.first().map_or_else(Vec::new, |o| {
        let mut t: Vec<_> = o.targets.iter().map(|t| (t.goal, t.position, t.urgency)).collect();
        t.sort_by(|a, b| b.2.total_cmp(&a.2).then(a.0.cmp(&b.0)));
        t.into_iter().map(|(g, p, _)| (g, p)).collect()
    });
    let mut goal: Vec<Option<usize>> = vec![None; n];
    if !targets.is_empty() {
        let cap = n.div_ceil(targets.len()).max(round.min_formation).min(round.max_formation.max(1));
        let mut pairs: Vec<(Real, usize, usize)> = Vec::new();
        for (i, o) in obs.iter().enumerate() {
            for (t, (_, p)) in targets.iter().enumerate() {
                pairs.push(((p - o.position).norm(), i, t));
            }
        }
        pairs.sort_by(|a, b| a.0.total_cmp(&b.0).then(a.1.cmp(&b.1)).then(a.2.cmp(&b.2)));
        let mut load = vec![0usize; targets.len()];
        for &(_, i, t) in &pairs {
            if goal[i].is_none() && load[t] < cap {
                goal[i] = Some(targets[t].0);
                load[t] += 1;
            }
        }
        for &(_, i, t) in &pairs {
            if goal[i].is_none() {
                goal[i] = Some(targets[t].0);
            }
        }
    }
    let lines: Vec<String> = obs
        .iter()
        .enumerate()
        .map(|(i, o)| {
            let g = goal[i].unwrap_or_else(|| r.intent(o, round.grid, round.half_width).goal);
            format!("UAV {i}: {}", format_point(round.grid[g]))
        })
        .collect();
    lines.join("\n")
}
