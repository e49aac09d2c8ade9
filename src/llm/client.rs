//! The OpenAI-compatible chat-completions client (the one place that names the HTTP crate, ureq,
//! and its TLS stack, rustls with ring): per-agent endpoint routing, the API key from an
//! environment variable (never printed), connect and request timeouts, bounded retries with
//! exponential backoff and jitter on 429 / 5xx / timeouts / connection errors (honouring
//! `Retry-After`), a concurrency limit that adapts to the server's 429s (halved on a refusal,
//! grown back by one per window of answers, never above `llm.max_concurrency`) and a rate limit,
//! both shared by every caller, and token usage and latency per call.
//!
//! ureq is synchronous: the calls of one stage run on worker threads (see `servers.rs`), which on
//! a handful of agents costs less than an async runtime and keeps the client a plain struct.

use std::collections::hash_map::RandomState;
use std::fmt;
use std::hash::BuildHasher;
use std::sync::atomic::{AtomicU64, Ordering};
use std::sync::{Arc, Condvar, Mutex};
use std::time::{Duration, Instant};

use serde::Serialize;
use serde_json::Value;

use super::ask::ChatMessage;
use super::config::{Constrained, LlmConfig};
use super::error::{CallError, LlmError};

/// How long an abandoned call's attempt may outlive its round's deadline. Long enough that the
/// round, not the attempt's own timeout, decides what is late (a reply cut off by the attempt
/// timeout would read as `timeout`), short enough to free the concurrency slot promptly.
pub(crate) const LATE_GRACE: Duration = Duration::from_millis(250);

/// The most attempts of one call: 429s within a round's deadline do not use up `llm.retries`,
/// so this bounds a call whatever the server says.
const THROTTLE_CAP: u32 = 64;

/// An API key: shown as `***` by `Debug`, so it never reaches a log or a report.
#[derive(Clone)]
struct Secret(String);

impl fmt::Debug for Secret {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str("***")
    }
}

/// The request body; its JSON is also the cache key, so the field order is fixed here.
#[derive(Clone, Debug, Serialize)]
pub struct ChatBody<'a> {
    /// Model name.
    pub model: &'a str,
    /// The messages.
    pub messages: &'a [ChatMessage],
    /// Sampling temperature.
    pub temperature: f64,
    /// Nucleus mass.
    pub top_p: f64,
    /// Token limit of the answer.
    pub max_tokens: u32,
    /// Sampling seed, when sent.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub seed: Option<i64>,
    /// llama.cpp GBNF grammar.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub grammar: Option<&'a str>,
    /// vLLM / SGLang regular expression.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub guided_regex: Option<&'a str>,
}

/// A server's answer.
#[derive(Clone, Debug, Default, PartialEq, Eq)]
pub struct ChatReply {
    /// The first choice's content.
    pub text: String,
    /// Why generation stopped (`stop`, `length`, ...), when the server said.
    pub finish_reason: Option<String>,
    /// Prompt tokens the server counted.
    pub prompt_tokens: u32,
    /// Completion tokens the server counted.
    pub completion_tokens: u32,
}

/// The outcome of one call, after retries.
#[derive(Clone, Debug, PartialEq)]
pub struct CallOutcome {
    /// The answer, or why there is none.
    pub result: Result<ChatReply, CallError>,
    /// HTTP attempts made (1 + retries used).
    pub attempts: u32,
    /// Wall time of the whole call, retries and backoff included.
    pub latency: Duration,
}

/// A counting semaphore whose limit adapts to the server (additive increase, multiplicative
/// decrease, as TCP does): it starts at `max` (`llm.max_concurrency`), halves when a request is
/// refused with 429 (once per window: a refusal of a request admitted before the last cut does
/// not cut again), and grows by one after a window's worth of answers, back up to `max`. So a
/// client asked for more concurrency than the server admits settles near what it admits.
#[derive(Debug)]
struct Gate {
    max: usize,
    state: Mutex<GateState>,
    freed: Condvar,
}

/// The gate's counters.
#[derive(Debug)]
struct GateState {
    /// Requests in flight.
    used: usize,
    /// Requests allowed in flight now, in [1, max].
    limit: usize,
    /// Answers since the limit last changed.
    calm: usize,
    /// Cuts so far: a pass remembers the count it entered at.
    cuts: u64,
}

/// Holds a gate slot until dropped; says how its request ended with [`Pass::answered`] or
/// [`Pass::throttled`].
struct Pass<'a> {
    gate: &'a Gate,
    cuts: u64,
}

impl Gate {
    fn new(max: usize) -> Self {
        let max = max.max(1);
        Self {
            max,
            state: Mutex::new(GateState { used: 0, limit: max, calm: 0, cuts: 0 }),
            freed: Condvar::new(),
        }
    }

    fn lock(&self) -> std::sync::MutexGuard<'_, GateState> {
        self.state.lock().unwrap_or_else(|e| e.into_inner())
    }

    fn enter(&self) -> Pass<'_> {
        let mut st = self.lock();
        while st.used >= st.limit {
            st = self.freed.wait(st).unwrap_or_else(|e| e.into_inner());
        }
        st.used += 1;
        Pass { gate: self, cuts: st.cuts }
    }

    /// The limit now (for tests and reports).
    #[cfg(test)]
    fn limit(&self) -> usize {
        self.lock().limit
    }
}

impl Pass<'_> {
    /// The server answered: after a window's worth of answers the limit grows by one.
    fn answered(&self) {
        let mut st = self.gate.lock();
        st.calm += 1;
        if st.calm >= st.limit && st.limit < self.gate.max {
            st.limit += 1;
            st.calm = 0;
            self.gate.freed.notify_one();
        }
    }

    /// The server refused with 429: the limit halves, unless it was cut since this request
    /// was admitted (the refusals of one burst cut once).
    fn throttled(&self) {
        let mut st = self.gate.lock();
        if st.cuts == self.cuts {
            st.limit = (st.limit / 2).max(1);
            st.calm = 0;
            st.cuts += 1;
        }
    }
}

impl Drop for Pass<'_> {
    fn drop(&mut self) {
        let mut st = self.gate.lock();
        st.used -= 1;
        self.gate.freed.notify_one();
    }
}

/// Spaces request starts at least `1 / rate` apart (0 = unlimited).
#[derive(Debug)]
struct Pacer {
    interval: Option<Duration>,
    next: Mutex<Instant>,
}

impl Pacer {
    fn wait(&self) {
        let Some(interval) = self.interval else { return };
        let at = {
            let mut next = self.next.lock().unwrap_or_else(|e| e.into_inner());
            let at = (*next).max(Instant::now());
            *next = at + interval;
            at
        };
        std::thread::sleep(at.saturating_duration_since(Instant::now()));
    }
}

/// The chat-completions client; cheap to share (`Arc`) between episodes and threads.
#[derive(Debug)]
pub struct ChatClient {
    agent: ureq::Agent,
    urls: Vec<String>,
    key: Option<Secret>,
    cfg: LlmConfig,
    gate: Gate,
    pacer: Pacer,
    jitter: AtomicU64,
}

/// Checks, before any call, what would make every call of a run fail: an endpoint that is not on
/// this machine while no API key is set (`llm.api_key_env`), and an endpoint nothing listens on
/// (a TCP connection within `llm.connect_timeout`; no request is sent). The first problem found
/// is the error, naming the endpoint or the variable.
pub fn preflight(cfg: &LlmConfig) -> Result<(), LlmError> {
    let key_set =
        !cfg.api_key_env.is_empty() && std::env::var(&cfg.api_key_env).is_ok_and(|k| !k.trim().is_empty());
    for e in &cfg.endpoints {
        let uri: ureq::http::Uri =
            e.parse().map_err(|err| LlmError::Client(format!("endpoint {e:?} is not a URL: {err}")))?;
        let host = uri.host().unwrap_or_default().trim_start_matches('[').trim_end_matches(']').to_string();
        let local = host == "localhost" || host.parse::<std::net::IpAddr>().is_ok_and(|ip| ip.is_loopback());
        if !local && !key_set {
            let var = if cfg.api_key_env.is_empty() {
                "(none)".to_string()
            } else {
                format!("${}", cfg.api_key_env)
            };
            return Err(LlmError::Client(format!(
                "endpoint {e} is not on this machine and no API key is set (llm.api_key_env: {var} is unset or empty)"
            )));
        }
        let https = uri.scheme_str() == Some("https");
        let port = uri.port_u16().unwrap_or(if https { 443 } else { 80 });
        let timeout = Duration::from_secs_f64(cfg.connect_timeout);
        let addrs: Vec<std::net::SocketAddr> =
            std::net::ToSocketAddrs::to_socket_addrs(&(host.as_str(), port))
                .map_err(|err| LlmError::Client(format!("cannot resolve the endpoint {e}: {err}")))?
                .collect();
        let reached = addrs.iter().any(|a| std::net::TcpStream::connect_timeout(a, timeout).is_ok());
        if !reached {
            return Err(LlmError::Client(format!(
                "cannot reach the endpoint {e} (nothing accepted a connection to {host}:{port} within {} s)",
                cfg.connect_timeout
            )));
        }
    }
    Ok(())
}

/// `base` + `/chat/completions`, unless it already ends so.
fn completions_url(base: &str) -> String {
    let b = base.trim_end_matches('/');
    if b.ends_with("/chat/completions") { b.to_string() } else { format!("{b}/chat/completions") }
}

impl ChatClient {
    /// A client for `cfg`'s endpoints; reads the API key from `cfg.api_key_env` once.
    pub fn new(cfg: &LlmConfig) -> Result<Self, LlmError> {
        // ring rather than aws-lc-rs: no C/cmake build of aws-lc. Its provider is deprecated
        // only for lacking post-quantum key exchange, which a chat API does not need yet.
        #[allow(deprecated)]
        let provider = rustls::crypto::ring::default_provider();
        let tls = ureq::tls::TlsConfig::builder()
            .provider(ureq::tls::TlsProvider::Rustls)
            .root_certs(ureq::tls::RootCerts::WebPki)
            .unversioned_rustls_crypto_provider(Arc::new(provider))
            .build();
        let agent = ureq::Agent::config_builder()
            .http_status_as_error(false)
            .timeout_connect(Some(Duration::from_secs_f64(cfg.connect_timeout)))
            .timeout_global(Some(Duration::from_secs_f64(cfg.request_timeout)))
            .max_idle_connections(cfg.max_concurrency.max(10))
            .max_idle_connections_per_host(cfg.max_concurrency)
            .user_agent(concat!("rally/", env!("CARGO_PKG_VERSION")))
            .tls_config(tls)
            .build()
            .new_agent();
        let key = if cfg.api_key_env.is_empty() {
            None
        } else {
            std::env::var(&cfg.api_key_env)
                .ok()
                .filter(|k| !k.trim().is_empty())
                .map(|k| Secret(k.trim().to_string()))
        };
        if cfg.endpoints.is_empty() {
            return Err(LlmError::Client("no endpoints configured (llm.endpoints)".into()));
        }
        let interval =
            (cfg.rate_limit_per_s > 0.0).then(|| Duration::from_secs_f64(1.0 / cfg.rate_limit_per_s));
        Ok(Self {
            agent,
            urls: cfg.endpoints.iter().map(|e| completions_url(e)).collect(),
            key,
            cfg: cfg.clone(),
            gate: Gate::new(cfg.max_concurrency),
            pacer: Pacer { interval, next: Mutex::new(Instant::now()) },
            jitter: AtomicU64::new(RandomState::new().hash_one(0u64)),
        })
    }

    /// Whether an API key was found in the environment (the key itself is not exposed).
    pub fn has_key(&self) -> bool {
        self.key.is_some()
    }

    /// The body for `messages`, with `constraint` (a grammar or regex for `llm.constrained`).
    pub fn body<'a>(&'a self, messages: &'a [ChatMessage], constraint: Option<&'a str>) -> ChatBody<'a> {
        let c = &self.cfg;
        ChatBody {
            model: &c.model,
            messages,
            temperature: c.temperature,
            top_p: c.top_p,
            max_tokens: c.max_tokens,
            seed: (c.seed >= 0).then_some(c.seed),
            grammar: constraint.filter(|_| c.constrained == Constrained::LlamaGrammar),
            guided_regex: constraint.filter(|_| c.constrained == Constrained::GuidedRegex),
        }
    }

    /// The endpoint index agent `agent` talks to.
    pub fn route(&self, agent: usize) -> usize {
        agent % self.urls.len()
    }

    /// Sends `body` to agent `agent`'s endpoint, retrying what may pass; never panics.
    pub fn call(&self, agent: usize, body: &ChatBody<'_>) -> CallOutcome {
        self.call_until(agent, body, None)
    }

    /// [`ChatClient::call`] for a caller that stops waiting at `deadline` (its decision round's
    /// `llm.round_timeout`): no attempt starts after it (the outcome is then
    /// [`CallError::Late`]), no backoff sleeps past it, and an attempt's timeout ends
    /// 250 ms (`LATE_GRACE`) after it. So an abandoned call gives its `llm.max_concurrency` slot back
    /// soon after its round gave up on it, and never sends a retry nobody waits for.
    pub fn call_until(&self, agent: usize, body: &ChatBody<'_>, deadline: Option<Instant>) -> CallOutcome {
        let start = Instant::now();
        let url = &self.urls[self.route(agent)];
        let bytes = match serde_json::to_vec(body) {
            Ok(b) => b,
            Err(e) => {
                let result = Err(CallError::BadResponse(format!("cannot encode the request: {e}")));
                return CallOutcome { result, attempts: 0, latency: start.elapsed() };
            }
        };
        let past = || deadline.is_some_and(|d| Instant::now() >= d);
        let mut attempts = 0;
        let mut throttled = 0;
        loop {
            // A call already late takes no rate slot (it would delay the next round's calls).
            if past() {
                return CallOutcome { result: Err(CallError::Late), attempts, latency: start.elapsed() };
            }
            self.pacer.wait();
            let (result, retry_after) = {
                let pass = self.gate.enter();
                // Waiting for the pacer or a free slot may have used up the round.
                if past() {
                    return CallOutcome { result: Err(CallError::Late), attempts, latency: start.elapsed() };
                }
                attempts += 1;
                let (result, retry_after) = self.once(url, &bytes, self.attempt_timeout(deadline));
                match &result {
                    Ok(_) => pass.answered(),
                    Err(CallError::Status(429)) => {
                        pass.throttled();
                        throttled += 1;
                    }
                    Err(_) => {}
                }
                (result, retry_after)
            };
            // A 429 is the server asking to wait, not a failure: within a round's deadline it does
            // not use up `llm.retries` (the deadline and THROTTLE_CAP bound it instead).
            let counted = if deadline.is_some() { attempts - throttled } else { attempts };
            match result {
                Err(e)
                    if e.retryable() && counted <= self.cfg.retries && attempts < THROTTLE_CAP && !past() =>
                {
                    let pause = self.backoff(attempts - 1, retry_after);
                    let left = deadline.map_or(pause, |d| d.saturating_duration_since(Instant::now()));
                    std::thread::sleep(pause.min(left));
                }
                result => return CallOutcome { result, attempts, latency: start.elapsed() },
            }
        }
    }

    /// The timeout of an attempt started now: `llm.request_timeout`, or less when the round's
    /// deadline (plus [`LATE_GRACE`]) comes first; `None` for the agent's own setting.
    fn attempt_timeout(&self, deadline: Option<Instant>) -> Option<Duration> {
        let left = deadline?.saturating_duration_since(Instant::now()) + LATE_GRACE;
        (left.as_secs_f64() < self.cfg.request_timeout).then_some(left)
    }

    /// Delay before retry `k` (0-based): `backoff * 2^k` times a jitter in [0.5, 1.5), or the
    /// server's `Retry-After`; both capped at `backoff_max`.
    fn backoff(&self, k: u32, retry_after: Option<f64>) -> Duration {
        let c = &self.cfg;
        let secs = match retry_after {
            Some(s) => s,
            None => {
                // splitmix64 over a shared counter: jitter only, never part of a result.
                let mut z = self.jitter.fetch_add(0x9E37_79B9_7F4A_7C15, Ordering::Relaxed);
                z = (z ^ (z >> 30)).wrapping_mul(0xBF58_476D_1CE4_E5B9);
                z = (z ^ (z >> 27)).wrapping_mul(0x94D0_49BB_1331_11EB);
                let u = ((z ^ (z >> 31)) >> 11) as f64 / (1u64 << 53) as f64;
                c.backoff * 2f64.powi(k.min(30) as i32) * (0.5 + u)
            }
        };
        Duration::from_secs_f64(secs.clamp(0.0, c.backoff_max))
    }

    /// One HTTP exchange, within `timeout` when given (else `llm.request_timeout`): the reply,
    /// or the error and the server's `Retry-After` in s.
    fn once(
        &self,
        url: &str,
        bytes: &[u8],
        timeout: Option<Duration>,
    ) -> (Result<ChatReply, CallError>, Option<f64>) {
        let mut req = self.agent.post(url).header("content-type", "application/json");
        if let Some(key) = &self.key {
            req = req.header("authorization", format!("Bearer {}", key.0));
        }
        if let Some(t) = timeout {
            req = req.config().timeout_global(Some(t)).build();
        }
        let mut resp = match req.send(bytes) {
            Ok(r) => r,
            Err(e) => return (Err(transport_error(e)), None),
        };
        let status = resp.status().as_u16();
        let retry_after = resp
            .headers()
            .get("retry-after")
            .and_then(|v| v.to_str().ok())
            .and_then(|v| v.trim().parse::<f64>().ok())
            .filter(|s| s.is_finite() && *s >= 0.0);
        let body = resp.body_mut().with_config().limit(16 << 20).read_to_string();
        if !(200..300).contains(&status) {
            return (Err(CallError::Status(status)), retry_after);
        }
        match body {
            Ok(text) => (parse_reply(&text), None),
            Err(e) => (Err(transport_error(e)), None),
        }
    }
}

/// A transport failure as a [`CallError`].
fn transport_error(e: ureq::Error) -> CallError {
    match e {
        ureq::Error::Timeout(_) => CallError::Timeout,
        ureq::Error::Io(io)
            if matches!(io.kind(), std::io::ErrorKind::TimedOut | std::io::ErrorKind::WouldBlock) =>
        {
            CallError::Timeout
        }
        ureq::Error::StatusCode(s) => CallError::Status(s),
        other => CallError::Connection(crate::check::one_line(&other.to_string())),
    }
}

/// Reads a chat-completions body: the first choice's content, finish reason and usage.
pub fn parse_reply(text: &str) -> Result<ChatReply, CallError> {
    let v: Value =
        serde_json::from_str(text).map_err(|e| CallError::BadResponse(format!("not JSON: {e}")))?;
    let choice = v
        .get("choices")
        .and_then(Value::as_array)
        .and_then(|c| c.first())
        .ok_or_else(|| CallError::BadResponse("no choices".into()))?;
    let content = choice
        .pointer("/message/content")
        .and_then(Value::as_str)
        .or_else(|| choice.get("text").and_then(Value::as_str))
        .ok_or_else(|| CallError::BadResponse("the choice has no content".into()))?;
    let tokens = |k: &str| {
        v.pointer(&format!("/usage/{k}")).and_then(Value::as_u64).map_or(0, |t| t.min(u32::MAX as u64) as u32)
    };
    Ok(ChatReply {
        text: content.to_string(),
        finish_reason: choice.get("finish_reason").and_then(Value::as_str).map(str::to_string),
        prompt_tokens: tokens("prompt_tokens"),
        completion_tokens: tokens("completion_tokens"),
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_gate_halves_once_per_burst_of_429s_and_grows_back_by_one_per_window() {
        let gate = Gate::new(64);
        let burst: Vec<Pass<'_>> = (0..64).map(|_| gate.enter()).collect();
        // The whole window refused: one cut, 64 -> 32, not 64 -> 1.
        for p in &burst {
            p.throttled();
        }
        assert_eq!(gate.limit(), 32);
        drop(burst);
        // A refusal of a request admitted after the cut cuts again.
        gate.enter().throttled();
        assert_eq!(gate.limit(), 16);
        // 16 answers grow it to 17, then 17 more to 18.
        for _ in 0..16 {
            gate.enter().answered();
        }
        assert_eq!(gate.limit(), 17);
        for _ in 0..17 {
            gate.enter().answered();
        }
        assert_eq!(gate.limit(), 18);
        // Never below 1, never above max.
        for _ in 0..10 {
            gate.enter().throttled();
        }
        assert_eq!(gate.limit(), 1);
        let small = Gate::new(2);
        for _ in 0..10 {
            small.enter().answered();
        }
        assert_eq!(small.limit(), 2);
    }

    #[test]
    fn replies_parse_and_bad_ones_say_why() {
        let ok = r#"{"choices":[{"message":{"role":"assistant","content":"I recommend going to target [8, 8]"},
            "finish_reason":"stop"}],"usage":{"prompt_tokens":120,"completion_tokens":9}}"#;
        let r = parse_reply(ok).unwrap();
        assert_eq!(r.text, "I recommend going to target [8, 8]");
        assert_eq!(
            (r.prompt_tokens, r.completion_tokens, r.finish_reason.as_deref()),
            (120, 9, Some("stop"))
        );
        assert!(matches!(parse_reply("<html>"), Err(CallError::BadResponse(m)) if m.contains("not JSON")));
        assert!(
            matches!(parse_reply(r#"{"choices":[]}"#), Err(CallError::BadResponse(m)) if m == "no choices")
        );
        let null = r#"{"choices":[{"message":{"content":null}}]}"#;
        assert!(matches!(parse_reply(null), Err(CallError::BadResponse(_))));
    }

    #[test]
    fn the_key_is_never_in_debug_output_and_urls_join() {
        assert_eq!(format!("{:?}", Secret("sk-123".into())), "***");
        assert_eq!(completions_url("http://127.0.0.1:8000/v1/"), "http://127.0.0.1:8000/v1/chat/completions");
        assert_eq!(completions_url("http://h/v1/chat/completions"), "http://h/v1/chat/completions");
    }

    #[test]
    fn backoff_doubles_with_jitter_and_respects_the_cap() {
        let cfg = LlmConfig { backoff: 0.1, backoff_max: 0.5, ..LlmConfig::default() };
        let c = ChatClient::new(&cfg).unwrap();
        for k in 0..3 {
            let d = c.backoff(k, None).as_secs_f64();
            let base = 0.1 * 2f64.powi(k as i32);
            assert!(d >= 0.5 * base - 1e-9 && d <= (1.5 * base).min(0.5) + 1e-9, "retry {k}: {d}");
        }
        assert_eq!(c.backoff(10, None).as_secs_f64(), 0.5);
        assert_eq!(c.backoff(0, Some(0.2)).as_secs_f64(), 0.2);
        assert_eq!(c.backoff(0, Some(60.0)).as_secs_f64(), 0.5, "Retry-After is capped");
    }
}
