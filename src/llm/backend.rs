//! The seam between [`super::LlmService`] and whatever answers its calls: the [`Backend`] trait,
//! implemented by the built-in rules reasoner (`rules.rs`), the OpenAI-compatible servers
//! (`servers.rs`), the replay book (`replay.rs`) and the in-process GGUF model (`local/`), each
//! giving back an [`Answer`] per call (`answer.rs`).
//!
//! Nothing here fails a decision: a call that cannot be answered comes back as an [`Answer`]
//! without text, and is counted.

use super::answer::Answer;
use super::ask::Round;
use super::config::LlmConfig;
use super::efficiency::Footprint;
use super::prompt::PromptSet;
use super::stats::LlmStats;
use crate::reason::Ask;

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
