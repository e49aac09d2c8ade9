//! The seam between [`super::LlmService`] and whatever answers its calls: the [`Backend`] trait,
//! implemented by the built-in rules reasoner (`rules.rs`), the OpenAI-compatible servers
//! (`servers.rs`), the replay book (`replay.rs`) and the in-process GGUF model (`local/`); and
//! what a backend gives back for one call, an [`Answer`] with its [`Source`].
//!
//! Nothing here fails a decision: a call that cannot be answered comes back as an [`Answer`]
//! without text, and is counted.

use crate::decision::Source;

use super::ask::{Ask, ChatMessage, Round};
use super::config::LlmConfig;
use super::efficiency::Footprint;
use super::error::CallError;
use super::prompt::PromptSet;
use super::stats::LlmStats;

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

/// What every backend of a service may read: the `[llm]` section and the prompt templates.
pub(crate) struct Shared {
    /// The configuration (with `backend` set to what actually answers).
    pub cfg: LlmConfig,
    /// The templates, few-shot examples included.
    pub prompts: PromptSet,
}

/// Answers the calls of one stage. One backend serves every episode of a run from many threads,
/// hence `Send + Sync`; what it needs to keep between calls (a cache, a model) is its own.
pub(crate) trait Backend: Send + Sync {
    /// One answer per ask, in ask order (never fewer: a call without an answer is an
    /// [`Answer::failed`]); the run-dependent figures (cache hits, requests, retries, latencies,
    /// errors) go into `stats`. The calling policy counts the verdicts and tokens.
    fn answer(&self, shared: &Shared, round: &Round<'_>, asks: &[Ask], stats: &mut LlmStats) -> Vec<Answer>;

    /// The memory the backend's model holds, for a backend that holds one (`local`).
    fn footprint(&self) -> Option<Footprint> {
        None
    }
}
