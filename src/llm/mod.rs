//! Language-level reasoning: the answer sentences the prompts ask for and their tolerant
//! parsers, the prompt templates, and [`LlmService`], which answers a stage's calls from one of
//! the backends behind the crate-private `Backend` trait: the built-in `rules` reasoner (with the
//! rules CoNavGPT planner) that writes the sentences without an LLM, the OpenAI-compatible client
//! with its response cache and concurrent fan-out, the recorded answers of the `replay` backend,
//! and the in-process GGUF model (`local`). Also the LLM figures of an episode, and the paper's
//! efficiency figures (AIT, the local model's memory footprint).
//!
//! Rank 5: uses `env` (observation types), `decision` (roles, stages, verdicts, sources) and
//! `check`. `client.rs` is the only file naming the HTTP crate,
//! `cache.rs` the only one naming SQLite.

mod answer;
mod ask;
mod backend;
mod cache;
mod client;
mod config;
mod cost;
mod efficiency;
mod error;
mod few_shot;
pub mod local;
mod parse;
mod prompt;
mod replay;
mod rules;
mod servers;
mod service;
mod stats;

pub use crate::reason::Ask;
pub use answer::Answer;
pub use ask::{ChatMessage, Round, Shape, TaskFacts, render_messages};
pub use cache::{ResponseCache, cache_key};
pub use client::{CallOutcome, ChatBody, ChatClient, ChatReply, parse_reply, preflight};
pub use config::{BackendKind, CacheMode, Constrained, LlmConfig};
pub use cost::StageCost;
pub use efficiency::{Ait, Answers, Footprint};
pub use error::{CallError, LlmError};
pub use few_shot::{FewShot, FewShotSet};
pub use parse::{Reading, read_answer, read_assignments, read_intent, read_recommendation, read_role};
pub use prompt::{PromptSet, STATIC_VARS, Template, Vars};
pub use replay::{ReplayBook, Slot};
pub use rules::teacher_answer;
pub use service::LlmService;
pub use stats::{Agreement, CallTrace, LlmStats, LlmSummary, RoleCounts, StageCounts};
