//! Runs episodes: the hierarchical loop, parallel evaluation, episode recording, statistics, run
//! directories, and sharding a run over batch jobs (`--shard K/N`, `rally merge`).
//!
//! Rank 8: uses everything above it, and the resolved [`crate::config::Config`].

mod config;
mod episode;
mod eval;
mod policies;
mod recording;
mod run_dir;
mod shard;
mod stats;

pub use config::EvalConfig;
pub use episode::{EpisodeObserver, EpisodeResult, make_pursuer, run_episode};
pub use eval::{
    EvalOptions, EvalReport, RecordOptions, evaluate, evaluate_shard, evaluate_with, results_hash,
};
pub use policies::{load_replay_book, policy_factory};
pub use recording::{RecordingObserver, episode_log_path, episode_meta, fallback_name, llm_call};
pub use run_dir::{RunDir, default_run_dir, to_json, write_atomic};
pub use shard::{Shard, ShardError, merge_reports};
pub use stats::{METRICS, MetricSummary, metric_values, summarize};
