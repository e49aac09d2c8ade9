//! [`Answer`]: what a backend gives back for one call: the reply text or why there is none,
//! the goal that text names (its [`Reading`]), where it came from ([`Source`]), the messages
//! sent, the token counts and the call's wall time.
//! The figures of `efficiency.rs` and `stats.rs` are counted from these.

use crate::decision::Source;

use super::ask::ChatMessage;
use super::error::CallError;
use super::parse::Reading;

/// One call's answer.
#[derive(Clone, Debug, PartialEq)]
pub struct Answer {
    /// The reply text; `None` when the call got no answer.
    pub text: Option<String>,
    /// The goal the text names, read once by the service for the call's stage
    /// ([`super::read_answer`]); `NoAnswer` without a text and for the central plan.
    pub reading: Reading,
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
            reading: Reading::NoAnswer,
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
