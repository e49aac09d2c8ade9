//! The `[eval]` section (how many episodes, on how many threads) and the `[collect]` section
//! (what `rally collect-gpt`'s teacher calls cost).

use crate::check::{Check, config_section, int_in, non_negative};
use serde::{Deserialize, Serialize};

/// Most episodes of one run (`eval.episodes`, `--episodes`).
pub const MAX_EPISODES: u64 = 1_000_000;
/// Most worker threads (`eval.jobs`, `--jobs`).
pub const MAX_JOBS: u64 = 1024;

config_section! {
    /// The `[eval]` section.
    #[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
    #[serde(default, deny_unknown_fields)]
    pub struct EvalConfig {
        /// Episodes per evaluation; episode k runs with seed `seed + k`.
        pub episodes: usize = 30 => int_in(1, MAX_EPISODES as usize),
        /// Worker threads; 0 = one per core.
        pub jobs: usize = 0 => int_in(0, MAX_JOBS as usize),
    }
}

config_section! {
    /// The `[collect]` section: prices of the teacher model, for the spend `rally collect-gpt` shows.
    /// Only calls that went to the network count (cache hits are free). Episodes and threads are
    /// `[eval]`'s.
    #[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
    #[serde(default, deny_unknown_fields)]
    pub struct CollectConfig {
        /// Price of prompt tokens, in USD per million. Default (GPT-4o's list price).
        pub price_prompt_per_mtok: f64 = 2.5,
        /// Price of completion tokens, in USD per million. Default (GPT-4o's list price).
        pub price_completion_per_mtok: f64 = 10.0,
        /// Stop the collection (exit 2, resumable) after this many calls in a row got no answer; 0 =
        /// never. Default (one decision round of 8 agents).
        pub max_consecutive_failures: usize = 16,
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
        self.check_fields()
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
