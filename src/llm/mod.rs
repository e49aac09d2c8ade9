//! Language-level reasoning: the answer sentences the prompts ask for, and the built-in `rules`
//! reasoner that writes them without an LLM.
//!
//! Rank 5: uses `env` (observation types). The OpenAI-compatible client, prompt templates and the
//! response cache join here.

mod rules;
mod sentence;

pub use rules::{Intent, Message, RulesConfig, RulesReasoner};
pub use sentence::{
    format_point, goal_of, intent_sentence, parse_intent, parse_recommendation, recommend_sentence,
};
