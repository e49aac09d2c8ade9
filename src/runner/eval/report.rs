//! [`EvalReport`]: what an evaluation's `results.json` holds, shared by the evaluation that
//! writes it ([`crate::runner::evaluate`]) and the merge of shards ([`crate::runner::merge_reports`]).

use std::path::PathBuf;

use serde::{Deserialize, Serialize};

use super::stats::MetricSummary;
use crate::runner::run::episode::EpisodeResult;

/// The outcome of an evaluation: what `results.json` holds.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct EvalReport {
    /// High-level policy name (`policy.kind`).
    pub policy: String,
    /// Swarm size (`uav.count`).
    pub agents: usize,
    /// Number of episodes run (`eval.episodes`); the list itself is [`EvalReport::episodes`].
    pub episode_count: usize,
    /// Base seed; episode k ran with seed `seed + k`.
    pub seed: u64,
    /// Steps per episode (`episode.steps`).
    pub steps: usize,
    /// [`crate::config::Config::results_hash`] of the resolved config with `eval.jobs` cleared: the thread count never
    /// changes results, so runs that differ only in it share a hash.
    pub config_hash: String,
    /// Wall-clock duration, in s; not serialised, so reruns stay byte-identical.
    #[serde(skip)]
    pub wall_seconds: f64,
    /// Worker threads used; not serialised, for the same reason.
    #[serde(skip)]
    pub threads: usize,
    /// The episode logs written, in episode order (empty without [`crate::runner::RecordOptions::dir`]).
    #[serde(skip)]
    pub logs: Vec<PathBuf>,
    /// One row per metric of [`crate::runner::METRICS`], in that order.
    pub summary: Vec<MetricSummary>,
    /// Every episode's result, in episode (= seed) order.
    pub episodes: Vec<EpisodeResult>,
}

impl EvalReport {
    /// The summary row of `metric`, if it is one of [`crate::runner::METRICS`].
    pub fn metric(&self, metric: &str) -> Option<&MetricSummary> {
        self.summary.iter().find(|s| s.metric == metric)
    }
}
