//! The `[llm]` section: which backend answers the prompts, where the servers are, how calls are
//! paced and retried, the sampling settings, the response cache and constrained decoding.

use serde::{Deserialize, Serialize};

use crate::check::{Check, config_section, fail, require, within};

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

config_section! {
    /// The `[llm]` section.
    #[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
    #[serde(default, deny_unknown_fields)]
    pub struct LlmConfig {
        /// Backend. Default (offline).
        pub backend: BackendKind = BackendKind::Rules,
        /// Model name sent to the server; for backend `local`, the GGUF file. Default
        /// (the paper's deployed model).
        pub model: String = "qwen2.5-1.5b-instruct".to_string(),
        /// Base URLs of the servers (up to and including `/v1`); agent i uses `endpoints[i mod k]`.
        pub endpoints: Vec<String> = vec!["http://127.0.0.1:8000/v1".to_string()],
        /// Name of the environment variable holding the API key; `""` or an unset variable sends
        /// no key. The key itself is never stored, printed or logged.
        pub api_key_env: String = "OPENAI_API_KEY".to_string(),
        /// TCP connect timeout, in s.
        pub connect_timeout: f64 = 5.0 => positive,
        /// Timeout of one whole request (connect, send, wait, read), in s.
        pub request_timeout: f64 = 60.0 => positive,
        /// Longest a decision round waits for the concurrent calls of one stage (RALLY's two stages
        /// wait at most twice this), in s. Calls still running then are abandoned: each is a failed
        /// call counted as `late`, and its agent falls back by role. Backend `openai` only (the
        /// `local` model is not cut short, so its seeded answers stay reproducible). The default:
        /// longer than the default request settings allow a call (4 attempts of 60 s plus backoff);
        /// the wait for a free slot or the rate limit counts too, so a wide run against a slow
        /// server can meet it.
        pub round_timeout: f64 = 300.0 => positive,
        /// Retries after the first attempt, on 429, 5xx, timeouts and connection errors.
        pub retries: u32 = 3 => int_in(0, 10),
        /// Backoff before the first retry, in s; doubles each retry, with +-50% jitter.
        pub backoff: f64 = 0.5 => non_negative,
        /// Longest backoff, in s; also caps a server's `Retry-After`.
        pub backoff_max: f64 = 8.0,
        /// Most requests in flight at once, over all agents and episodes.
        pub max_concurrency: usize = 16 => int_in(1, 1024),
        /// Most requests started per second, over all agents and episodes; 0 = unlimited.
        pub rate_limit_per_s: f64 = 0.0,
        /// Sampling temperature; 0 = greedy (with the cache: exact re-runs).
        pub temperature: f64 = 0.0 => float_in(0.0, 2.0, false),
        /// Nucleus sampling mass, in (0, 1].
        pub top_p: f64 = 1.0,
        /// Most tokens per answer (a chain of thought needs room).
        pub max_tokens: u32 = 256 => int_in(1, 32_768),
        /// Sampling seed sent with every request; -1 sends none.
        pub seed: i64 = 0,
        /// Response cache mode.
        pub cache: CacheMode = CacheMode::Readwrite,
        /// SQLite file of the response cache (created on first use).
        pub cache_path: String = "runs/llm-cache.sqlite".to_string(),
        /// Constrained decoding.
        pub constrained: Constrained = Constrained::Off,
        /// Directory with prompt templates overriding the built-in ones (same file names as
        /// `prompts/`); `""` = built in.
        pub prompt_dir: String = String::new(),
        /// A point in an answer names a goal of G when within this distance of it, in m.
        pub goal_tolerance: f64 = 0.5 => positive,
        /// For backend `replay`: an episode log (.mcap) or a directory of them.
        pub replay: String = String::new(),
        /// Few-shot examples (the paper's rho) from `few_shot.md` shown before each stage-1 and
        /// stage-2 question, in [0, 8]. Default; `rally collect-gpt` uses 1, as the paper does.
        pub few_shot: usize = 0 => int_in(0, 8),
        /// With backend `rules`: the offline teacher. Write the chain of thought the rules follow
        /// (threat, targets, goal scores, teammates, clusters) before the answer sentence, and record
        /// the prompts an LLM would be sent, so the calls are fine-tuning samples; the decisions do
        /// not change. Default; `rally collect-gpt` sets `true`.
        pub rules_reasoning: bool = false,
        /// The embedded GGUF backend.
        pub local: LocalConfig = LocalConfig::default(),
    }
}

impl LlmConfig {
    /// The endpoint index agent `agent` is routed to (the paper's one model per GPU).
    pub fn route(&self, agent: usize) -> usize {
        agent % self.endpoints.len().max(1)
    }

    /// Checks what serde cannot: the first value outside its range (keys inside `[llm]`).
    pub fn check(&self) -> Check {
        self.check_fields()?;
        let quoted = |v: &str| format!("{v:?}");
        require(
            !self.endpoints.is_empty(),
            "endpoints",
            "[]",
            "a non-empty list of http:// or https:// URLs",
        )?;
        if let Some(e) =
            self.endpoints.iter().find(|e| !(e.starts_with("http://") || e.starts_with("https://")))
        {
            return fail("endpoints", quoted(e), "URLs starting with http:// or https://");
        }
        let name_ok = self.api_key_env.chars().all(|c| c.is_ascii_alphanumeric() || c == '_')
            && !self.api_key_env.starts_with(|c: char| c.is_ascii_digit());
        require(
            name_ok,
            "api_key_env",
            quoted(&self.api_key_env),
            "an environment variable name ([A-Za-z_][A-Za-z0-9_]*) or \"\"",
        )?;
        require(!self.model.trim().is_empty(), "model", "\"\"", "a non-empty model name")?;
        require(
            self.backoff_max.is_finite() && self.backoff_max >= self.backoff,
            "backoff_max",
            self.backoff_max,
            "finite and >= llm.backoff",
        )?;
        require(
            self.rate_limit_per_s.is_finite() && self.rate_limit_per_s >= 0.0,
            "rate_limit_per_s",
            self.rate_limit_per_s,
            "finite and >= 0 (0 = unlimited)",
        )?;
        require(self.top_p > 0.0 && self.top_p <= 1.0, "top_p", self.top_p, "in (0, 1]")?;
        require(self.seed >= -1, "seed", self.seed, "-1 (none) or >= 0")?;
        require(
            self.cache == CacheMode::Off || !self.cache_path.trim().is_empty(),
            "cache_path",
            "\"\"",
            "a file path when llm.cache is not \"off\"",
        )?;
        require(
            self.backend != BackendKind::Local || self.model.to_ascii_lowercase().ends_with(".gguf"),
            "model",
            quoted(&self.model),
            "a .gguf file when llm.backend = \"local\"",
        )?;
        within("local", self.local.check())?;
        require(
            self.backend != BackendKind::Replay || !self.replay.trim().is_empty(),
            "replay",
            "\"\"",
            "an episode log or a directory of them when llm.backend = \"replay\"",
        )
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
