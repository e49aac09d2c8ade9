//! The embedded LLM backend (`llm.backend = "local"`): a GGUF model run in-process by llama.cpp
//! (built from source by `llama-cpp-2`), on a thread of its own. The calls of a stage are decoded
//! as one batch of sequences over a shared, once-computed prompt prefix; constrained decoding
//! masks the logits so an answer is always a legal sentence with a point of G, and feeds the bytes
//! the grammar forces without decoding them one by one. What the loaded model holds in memory is
//! in `footprint.rs`. No network access of any kind.
//!
//! The config ([`LocalConfig`]) is always compiled; the engine needs the `local-llm` feature (off
//! by default: it builds llama.cpp, which needs cmake and libclang). `model.rs` is the only file
//! naming `llama_cpp_2`.

#[cfg(feature = "local-llm")]
mod ask;
#[cfg(feature = "local-llm")]
mod batch;
mod config;
#[cfg(feature = "local-llm")]
mod constrain;
#[cfg(feature = "local-llm")]
mod decode;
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
#[cfg(feature = "local-llm")]
pub use batch::Generation;
pub use config::{LocalConfig, Weights};
#[cfg(feature = "local-llm")]
pub use constrain::{Grammar, State};
#[cfg(feature = "local-llm")]
pub use engine::{LocalEngine, Request};
#[cfg(feature = "local-llm")]
pub use footprint::KvShape;
#[cfg(feature = "local-llm")]
pub use sample::{Sampling, pick};
#[cfg(feature = "local-llm")]
pub use tokenizer::{ChatFormat, TokenTable, chat_prompt};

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
    /// llama.cpp failed (context, KV cache, decode) or the engine's thread stopped.
    #[error("llama.cpp: {0}")]
    Engine(String),
    /// The prompt does not fit the context.
    #[error("prompt of {tokens} tokens does not fit llm.local.context = {limit}")]
    Context {
        /// Prompt tokens.
        tokens: usize,
        /// The limit.
        limit: usize,
    },
}
