//! The `[eval]` section (how many episodes, on how many threads) and the `[collect]` section
//! (what `rally collect-gpt`'s teacher calls cost).

use crate::check::{Check, int_in, non_negative};
use serde::{Deserialize, Serialize};

/// Most episodes of one run (`eval.episodes`, `--episodes`).
pub const MAX_EPISODES: u64 = 1_000_000;
/// Most worker threads (`eval.jobs`, `--jobs`).
pub const MAX_JOBS: u64 = 1024;

/// The `[eval]` section.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct EvalConfig {
    /// Episodes per evaluation; episode k runs with seed `seed + k`. Default 30.
    pub episodes: usize,
    /// Worker threads; 0 = one per core. Default 0.
    pub jobs: usize,
}

impl Default for EvalConfig {
    fn default() -> Self {
        Self { episodes: 30, jobs: 0 }
    }
}

/// The `[collect]` section: prices of the teacher model, for the spend `rally collect-gpt` shows.
/// Only calls that went to the network count (cache hits are free). Episodes and threads are
/// `[eval]`'s.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct CollectConfig {
    /// Price of prompt tokens, in USD per million. Default 2.5 (GPT-4o's list price).
    pub price_prompt_per_mtok: f64,
    /// Price of completion tokens, in USD per million. Default 10 (GPT-4o's list price).
    pub price_completion_per_mtok: f64,
    /// Stop the collection (exit 2, resumable) after this many calls in a row got no answer; 0 =
    /// never. Default 16 (one decision round of 8 agents).
    pub max_consecutive_failures: usize,
}

impl Default for CollectConfig {
    fn default() -> Self {
        Self { price_prompt_per_mtok: 2.5, price_completion_per_mtok: 10.0, max_consecutive_failures: 16 }
    }
}

impl CollectConfig {
    /// The cost of `prompt` and `completion` tokens, in USD.
    pub fn spend(&self, prompt: u64, completion: u64) -> f64 {
        (prompt as f64 * self.price_prompt_per_mtok + completion as f64 * self.price_completion_per_mtok)
            / 1e6
    }
}

impl EvalConfig {
    /// The first value outside its range (keys inside `[eval]`).
    pub fn check(&self) -> Check {
        int_in("episodes", self.episodes, 1, MAX_EPISODES as usize)?;
        int_in("jobs", self.jobs, 0, MAX_JOBS as usize)
    }
}

impl CollectConfig {
    /// The first value outside its range (keys inside `[collect]`).
    pub fn check(&self) -> Check {
        non_negative("price_prompt_per_mtok", self.price_prompt_per_mtok)?;
        non_negative("price_completion_per_mtok", self.price_completion_per_mtok)?;
        int_in("max_consecutive_failures", self.max_consecutive_failures, 0, 1_000_000)
    }
}
