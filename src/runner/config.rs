//! The `[eval]` section: how many episodes, on how many threads.

use serde::{Deserialize, Serialize};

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
