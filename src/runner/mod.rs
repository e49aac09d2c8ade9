//! Runs episodes: the hierarchical loop, parallel evaluation, statistics and run directories.
//!
//! Rank 8: uses everything above it, and the resolved [`crate::config::Config`].

mod config;
mod episode;
mod eval;
mod run_dir;
mod stats;

pub use config::EvalConfig;
pub use episode::{EpisodeObserver, EpisodeResult, make_pursuer, run_episode};
pub use eval::{EvalOptions, EvalReport, evaluate, results_hash};
pub use run_dir::{RunDir, default_run_dir, to_json, write_atomic};
pub use stats::{METRICS, MetricSummary, metric_values, summarize};
