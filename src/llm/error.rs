//! [`LlmError`]: what can go wrong setting up an LLM backend (templates, cache, replay book), and
//! [`CallError`]: why one call got no answer. A call error is data: it is counted and the agent
//! falls back by its role; it never stops an episode.

use std::fmt;

/// Setting up an LLM backend failed.
#[derive(Debug, thiserror::Error)]
pub enum LlmError {
    /// A prompt template is malformed, names an unknown placeholder, or lacks a value.
    #[error("prompt template `{template}`: {message}")]
    Template {
        /// The template name (`y_init`, ...).
        template: String,
        /// What is wrong.
        message: String,
    },
    /// A file could not be read.
    #[error("cannot read {path}: {error}")]
    Io {
        /// The path.
        path: String,
        /// The I/O error, as text.
        error: String,
    },
    /// The response cache could not be opened or used.
    #[error("LLM response cache {path}: {message}")]
    Cache {
        /// The SQLite file.
        path: String,
        /// SQLite's description.
        message: String,
    },
    /// The HTTP client could not be built.
    #[error("LLM client: {0}")]
    Client(String),
    /// The `replay` backend has nothing to answer from.
    #[error("LLM replay: {0}")]
    Replay(String),
    /// The `local` backend could not load its model (or this build lacks the backend).
    #[error("local LLM: {0}")]
    Local(String),
}

/// Why one call got no answer (after retries).
#[derive(Clone, Debug, PartialEq, Eq)]
pub enum CallError {
    /// The request timed out (connect or whole-request timeout).
    Timeout,
    /// The connection failed or dropped.
    Connection(String),
    /// The server answered with an HTTP error status.
    Status(u16),
    /// The body was not a chat completion (not JSON, no `choices`, no content).
    BadResponse(String),
    /// The replay book has no answer for this call.
    NotRecorded,
    /// The in-process model failed (prompt past the context, tensor error).
    Local(String),
    /// Still unanswered when its decision round stopped waiting (`llm.round_timeout`): the call
    /// was abandoned, and whatever it gets later is dropped.
    Late,
}

impl CallError {
    /// Whether a retry may help (429, 5xx, timeouts, connection errors).
    pub fn retryable(&self) -> bool {
        match self {
            CallError::Timeout | CallError::Connection(_) => true,
            CallError::Status(s) => *s == 429 || (500..600).contains(s),
            CallError::BadResponse(_) | CallError::NotRecorded | CallError::Local(_) | CallError::Late => {
                false
            }
        }
    }

    /// A short stable label for counters and logs (`timeout`, `connection`, `http-503`, ...).
    pub fn label(&self) -> String {
        match self {
            CallError::Timeout => "timeout".into(),
            CallError::Connection(_) => "connection".into(),
            CallError::Status(s) => format!("http-{s}"),
            CallError::BadResponse(_) => "bad-response".into(),
            CallError::NotRecorded => "not-recorded".into(),
            CallError::Local(_) => "local".into(),
            CallError::Late => "late".into(),
        }
    }
}

impl fmt::Display for CallError {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            CallError::Timeout => f.write_str("timed out"),
            CallError::Connection(m) => write!(f, "connection failed: {m}"),
            CallError::Status(s) => write!(f, "HTTP status {s}"),
            CallError::BadResponse(m) => write!(f, "bad response: {m}"),
            CallError::NotRecorded => f.write_str("no recorded answer"),
            CallError::Local(m) => write!(f, "local model: {m}"),
            CallError::Late => f.write_str("late: no answer within llm.round_timeout"),
        }
    }
}

impl std::error::Error for CallError {}
