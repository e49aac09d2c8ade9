//! The `[llm]` section: which backend answers the prompts, where the servers are, how calls are
//! paced and retried, the sampling settings, the response cache and constrained decoding.

use serde::{Deserialize, Serialize};

use crate::check::{Check, fail, within};

use super::local::LocalConfig;

/// Which backend answers the prompts of the LLM policies.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum BackendKind {
    /// The built-in rules reasoner writes the answers (offline, instant, deterministic).
    Rules,
    /// Any OpenAI-compatible `/v1/chat/completions` server (GPT-4o, vLLM, SGLang, llama.cpp, Ollama).
    Openai,
    /// Answers from decisions recorded in episode logs (exact re-runs without a server).
    Replay,
    /// A GGUF model run in-process by llama.cpp (`llm.model` is the file; see `[llm.local]`).
    Local,
}

impl BackendKind {
    /// The name used by `--llm` and in reports.
    pub fn name(self) -> &'static str {
        match self {
            BackendKind::Rules => "rules",
            BackendKind::Openai => "openai",
            BackendKind::Replay => "replay",
            BackendKind::Local => "local",
        }
    }
}

/// How the persistent response cache is used.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum CacheMode {
    /// No cache: every call goes to the server.
    Off,
    /// Answers found in the cache are used; new answers are not stored.
    Read,
    /// Answers found are used and new ones are stored.
    Readwrite,
}

impl CacheMode {
    /// The name used by `--llm-cache`.
    pub fn name(self) -> &'static str {
        match self {
            CacheMode::Off => "off",
            CacheMode::Read => "read",
            CacheMode::Readwrite => "readwrite",
        }
    }
}

/// Constrained decoding: the server only samples answers of the expected shape with legal points.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum Constrained {
    /// Free text (GPT-4o has no grammar support); illegal answers go to the role fallbacks.
    Off,
    /// llama.cpp server: a GBNF `grammar` field.
    LlamaGrammar,
    /// vLLM / SGLang: a `guided_regex` field.
    GuidedRegex,
}

/// The `[llm]` section.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct LlmConfig {
    /// Backend. Default `rules` (offline).
    pub backend: BackendKind,
    /// Model name sent to the server; for backend `local`, the GGUF file. Default
    /// `qwen2.5-1.5b-instruct` (the paper's deployed model).
    pub model: String,
    /// Base URLs of the servers (up to and including `/v1`); agent i uses `endpoints[i mod k]`.
    /// Default `["http://127.0.0.1:8000/v1"]`.
    pub endpoints: Vec<String>,
    /// Name of the environment variable holding the API key; `""` or an unset variable sends
    /// no key. The key itself is never stored, printed or logged. Default `OPENAI_API_KEY`.
    pub api_key_env: String,
    /// TCP connect timeout, in s. Default 5.
    pub connect_timeout: f64,
    /// Timeout of one whole request (connect, send, wait, read), in s. Default 60.
    pub request_timeout: f64,
    /// Longest a decision round waits for the concurrent calls of one stage (RALLY's two stages
    /// wait at most twice this), in s. Calls still running then are abandoned: each is a failed
    /// call counted as `late`, and its agent falls back by role. Backend `openai` only (the
    /// `local` model is not cut short, so its seeded answers stay reproducible). Default 300:
    /// longer than the default request settings allow a call (4 attempts of 60 s plus backoff);
    /// the wait for a free slot or the rate limit counts too, so a wide run against a slow
    /// server can meet it.
    pub round_timeout: f64,
    /// Retries after the first attempt, on 429, 5xx, timeouts and connection errors. Default 3.
    pub retries: u32,
    /// Backoff before the first retry, in s; doubles each retry, with +-50% jitter. Default 0.5.
    pub backoff: f64,
    /// Longest backoff, in s; also caps a server's `Retry-After`. Default 8.
    pub backoff_max: f64,
    /// Most requests in flight at once, over all agents and episodes. Default 16.
    pub max_concurrency: usize,
    /// Most requests started per second, over all agents and episodes; 0 = unlimited. Default 0.
    pub rate_limit_per_s: f64,
    /// Sampling temperature; 0 = greedy (with the cache: exact re-runs). Default 0.
    pub temperature: f64,
    /// Nucleus sampling mass, in (0, 1]. Default 1.
    pub top_p: f64,
    /// Most tokens per answer (a chain of thought needs room). Default 256.
    pub max_tokens: u32,
    /// Sampling seed sent with every request; -1 sends none. Default 0.
    pub seed: i64,
    /// Response cache mode. Default `readwrite`.
    pub cache: CacheMode,
    /// SQLite file of the response cache (created on first use). Default `runs/llm-cache.sqlite`.
    pub cache_path: String,
    /// Constrained decoding. Default `off`.
    pub constrained: Constrained,
    /// Directory with prompt templates overriding the built-in ones (same file names as
    /// `prompts/`); `""` = built in. Default `""`.
    pub prompt_dir: String,
    /// A point in an answer names a goal of G when within this distance of it, in m. Default 0.5.
    pub goal_tolerance: f64,
    /// For backend `replay`: an episode log (.mcap) or a directory of them. Default `""`.
    pub replay: String,
    /// Few-shot examples (the paper's rho) from `few_shot.md` shown before each stage-1 and
    /// stage-2 question, in [0, 8]. Default 0; `rally collect-gpt` uses 1, as the paper does.
    pub few_shot: usize,
    /// With backend `rules`: the offline teacher. Write the chain of thought the rules follow
    /// (threat, targets, goal scores, teammates, clusters) before the answer sentence, and record
    /// the prompts an LLM would be sent, so the calls are fine-tuning samples; the decisions do
    /// not change. Default `false`; `rally collect-gpt` sets `true`.
    pub rules_reasoning: bool,
    /// The embedded GGUF backend.
    pub local: LocalConfig,
}

impl Default for LlmConfig {
    fn default() -> Self {
        Self {
            backend: BackendKind::Rules,
            model: "qwen2.5-1.5b-instruct".to_string(),
            endpoints: vec!["http://127.0.0.1:8000/v1".to_string()],
            api_key_env: "OPENAI_API_KEY".to_string(),
            connect_timeout: 5.0,
            request_timeout: 60.0,
            round_timeout: 300.0,
            retries: 3,
            backoff: 0.5,
            backoff_max: 8.0,
            max_concurrency: 16,
            rate_limit_per_s: 0.0,
            temperature: 0.0,
            top_p: 1.0,
            max_tokens: 256,
            seed: 0,
            cache: CacheMode::Readwrite,
            cache_path: "runs/llm-cache.sqlite".to_string(),
            constrained: Constrained::Off,
            prompt_dir: String::new(),
            goal_tolerance: 0.5,
            replay: String::new(),
            few_shot: 0,
            rules_reasoning: false,
            local: LocalConfig::default(),
        }
    }
}

impl LlmConfig {
    /// The endpoint index agent `agent` is routed to (the paper's one model per GPU).
    pub fn route(&self, agent: usize) -> usize {
        agent % self.endpoints.len().max(1)
    }

    /// Checks what serde cannot: the first value outside its range (keys inside `[llm]`).
    pub fn check(&self) -> Check {
        let bad = |key: &str, value: String, rule: &str| fail(key, value, rule);
        if self.endpoints.is_empty() {
            return bad("endpoints", "[]".into(), "a non-empty list of http:// or https:// URLs");
        }
        if let Some(e) =
            self.endpoints.iter().find(|e| !(e.starts_with("http://") || e.starts_with("https://")))
        {
            return bad("endpoints", format!("{e:?}"), "URLs starting with http:// or https://");
        }
        let name_ok = self.api_key_env.chars().all(|c| c.is_ascii_alphanumeric() || c == '_')
            && !self.api_key_env.starts_with(|c: char| c.is_ascii_digit());
        if !name_ok {
            return bad(
                "api_key_env",
                format!("{:?}", self.api_key_env),
                "an environment variable name ([A-Za-z_][A-Za-z0-9_]*) or \"\"",
            );
        }
        if self.model.trim().is_empty() {
            return bad("model", "\"\"".into(), "a non-empty model name");
        }
        let pos = |key: &str, v: f64| {
            if v.is_finite() && v > 0.0 { Ok(()) } else { bad(key, v.to_string(), "finite and > 0") }
        };
        pos("connect_timeout", self.connect_timeout)?;
        pos("request_timeout", self.request_timeout)?;
        pos("round_timeout", self.round_timeout)?;
        pos("goal_tolerance", self.goal_tolerance)?;
        if self.retries > 10 {
            return bad("retries", self.retries.to_string(), "in [0, 10]");
        }
        if !(self.backoff.is_finite() && self.backoff >= 0.0) {
            return bad("backoff", self.backoff.to_string(), "finite and >= 0");
        }
        if !(self.backoff_max.is_finite() && self.backoff_max >= self.backoff) {
            return bad("backoff_max", self.backoff_max.to_string(), "finite and >= llm.backoff");
        }
        if !(1..=1024).contains(&self.max_concurrency) {
            return bad("max_concurrency", self.max_concurrency.to_string(), "in [1, 1024]");
        }
        if !(self.rate_limit_per_s.is_finite() && self.rate_limit_per_s >= 0.0) {
            return bad(
                "rate_limit_per_s",
                self.rate_limit_per_s.to_string(),
                "finite and >= 0 (0 = unlimited)",
            );
        }
        if !(0.0..=2.0).contains(&self.temperature) {
            return bad("temperature", self.temperature.to_string(), "in [0, 2]");
        }
        if !(self.top_p > 0.0 && self.top_p <= 1.0) {
            return bad("top_p", self.top_p.to_string(), "in (0, 1]");
        }
        if !(1..=32_768).contains(&self.max_tokens) {
            return bad("max_tokens", self.max_tokens.to_string(), "in [1, 32768]");
        }
        if self.few_shot > 8 {
            return bad("few_shot", self.few_shot.to_string(), "in [0, 8]");
        }
        if self.seed < -1 {
            return bad("seed", self.seed.to_string(), "-1 (none) or >= 0");
        }
        if self.cache != CacheMode::Off && self.cache_path.trim().is_empty() {
            return bad("cache_path", "\"\"".into(), "a file path when llm.cache is not \"off\"");
        }
        if self.backend == BackendKind::Local && !self.model.to_ascii_lowercase().ends_with(".gguf") {
            return bad("model", format!("{:?}", self.model), "a .gguf file when llm.backend = \"local\"");
        }
        within("local", self.local.check())?;
        if self.backend == BackendKind::Replay && self.replay.trim().is_empty() {
            return bad(
                "replay",
                "\"\"".into(),
                "an episode log or a directory of them when llm.backend = \"replay\"",
            );
        }
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn defaults_pass_and_agents_route_round_robin() {
        let mut c = LlmConfig::default();
        assert_eq!(c.check(), Ok(()));
        c.endpoints = vec!["http://a/v1".into(), "http://b/v1".into(), "http://c/v1".into()];
        assert_eq!((0..7).map(|i| c.route(i)).collect::<Vec<_>>(), vec![0, 1, 2, 0, 1, 2, 0]);
    }

    #[test]
    fn bad_values_name_their_key() {
        let key = |f: &dyn Fn(&mut LlmConfig)| {
            let mut c = LlmConfig::default();
            f(&mut c);
            c.check().unwrap_err().key
        };
        assert_eq!(key(&|c| c.endpoints.clear()), "endpoints");
        assert_eq!(key(&|c| c.endpoints = vec!["127.0.0.1:8000".into()]), "endpoints");
        assert_eq!(key(&|c| c.api_key_env = "MY KEY".into()), "api_key_env");
        assert_eq!(key(&|c| c.temperature = 3.0), "temperature");
        assert_eq!(key(&|c| c.top_p = 0.0), "top_p");
        assert_eq!(key(&|c| c.backoff_max = 0.1), "backoff_max");
        assert_eq!(key(&|c| c.max_concurrency = 0), "max_concurrency");
        assert_eq!(key(&|c| c.request_timeout = 0.0), "request_timeout");
        for bad in [0.0, -1.0, f64::NAN, f64::INFINITY] {
            assert_eq!(key(&|c| c.round_timeout = bad), "round_timeout", "{bad}");
        }
        assert_eq!(key(&|c| c.seed = -2), "seed");
        assert_eq!(key(&|c| c.few_shot = 9), "few_shot");
        assert_eq!(key(&|c| c.backend = BackendKind::Replay), "replay");
        assert_eq!(key(&|c| c.backend = BackendKind::Local), "model");
        assert_eq!(key(&|c| c.local.context = 1), "local.context");
    }
}
