//! The embedded LLM backend (`llm.backend = "local"`): a GGUF model run in-process by candle, with
//! its tokenizer rebuilt from the file's metadata, a KV cache of the static prompt prefix shared
//! by every call, and constrained decoding that masks the logits so an answer is always a legal
//! sentence with a point of G; and what the loaded model holds in memory (`footprint.rs`). No
//! network access of any kind.
//!
//! The config ([`LocalConfig`]) is always compiled; the engine needs the `local-llm` feature (on
//! by default). `model.rs` is the only file naming candle-transformers, `tokenizer.rs` the only one
//! naming `tokenizers`.

#[cfg(feature = "local-llm")]
mod ask;
#[cfg(feature = "local-llm")]
mod batch;
mod config;
#[cfg(feature = "local-llm")]
mod constrain;
#[cfg(feature = "local-llm")]
mod engine;
#[cfg(feature = "local-llm")]
mod footprint;
#[cfg(feature = "local-llm")]
mod model;
#[cfg(feature = "local-llm")]
mod sample;
#[cfg(feature = "local-llm")]
mod tokenizer;

#[cfg(feature = "local-llm")]
pub use ask::answer_local;
pub use config::{LocalConfig, Requantize};
#[cfg(feature = "local-llm")]
pub use constrain::{Grammar, State};
#[cfg(feature = "local-llm")]
pub use engine::{Generation, LocalEngine, Request};
#[cfg(feature = "local-llm")]
pub use footprint::{KvShape, tensor_bytes, weight_bytes};
#[cfg(feature = "local-llm")]
pub use model::{LocalModel, Session};
#[cfg(feature = "local-llm")]
pub use sample::{Sampling, pick};
#[cfg(feature = "local-llm")]
pub use tokenizer::{ChatFormat, GgufTokenizer};

/// Loading or running the local model failed.
#[derive(Debug, thiserror::Error)]
pub enum LocalError {
    /// The model file could not be read.
    #[error("cannot read {path}: {error}")]
    Io {
        /// The path.
        path: String,
        /// The I/O error, as text.
        error: String,
    },
    /// The file is not a usable GGUF file (missing or malformed metadata).
    #[error("GGUF: {0}")]
    Format(String),
    /// The file is GGUF, of a kind this backend does not run.
    #[error("unsupported {0}")]
    Unsupported(String),
    /// The tokenizer failed on a text.
    #[error("tokenizer: {0}")]
    Tokenizer(String),
    /// A tensor operation failed.
    #[error("candle: {0}")]
    Candle(String),
    /// The prompt does not fit the context.
    #[error("prompt of {tokens} tokens does not fit llm.local.context = {limit}")]
    Context {
        /// Prompt tokens.
        tokens: usize,
        /// The limit.
        limit: usize,
    },
}
