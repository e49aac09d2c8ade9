//! Runs episodes: the hierarchical loop, parallel evaluation, episode recording, statistics,
//! run directories, and the PPO pursuer's training loop.
//!
//! Rank 8: uses everything above it, and the resolved [`crate::config::Config`].

mod config;
mod episode;
mod eval;
mod policies;
mod pursuer_rollout;
mod recording;
mod run_dir;
mod stats;
mod train_pursuer;

pub use config::EvalConfig;
pub use episode::{EpisodeObserver, EpisodeResult, PursuerFactory, make_pursuer, run_episode};
pub use eval::{EvalOptions, EvalReport, RecordOptions, evaluate, evaluate_with, results_hash};
pub use policies::{load_replay_book, policy_factory};
pub use pursuer_rollout::{RewardTracker, collect_rollout, training_episode};
pub use recording::{RecordingObserver, episode_log_path, episode_meta, fallback_name, llm_call};
pub use run_dir::{RunDir, default_run_dir, to_json, write_atomic};
pub use stats::{METRICS, MetricSummary, metric_values, summarize};
pub use train_pursuer::{
    METRICS_HEADER, MetricsRow, PURSUER_CHECKPOINT, TrainOptions, TrainReport, train_pursuer,
};
