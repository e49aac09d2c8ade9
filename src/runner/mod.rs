//! Runs episodes: the hierarchical loop, parallel evaluation, episode recording, statistics, run
//! directories, and the training loops of the value-decomposition learners (RMIX, CIHRL).
//!
//! Rank 8: uses everything above it, and the resolved [`crate::config::Config`].

mod config;
mod episode;
mod eval;
mod policies;
mod recording;
mod run_dir;
mod stats;
mod train_plot;
mod train_q;
mod transitions;

pub use config::EvalConfig;
pub use episode::{EpisodeObserver, EpisodeResult, make_pursuer, run_episode};
pub use eval::{EvalOptions, EvalReport, RecordOptions, evaluate, evaluate_with, results_hash};
pub use policies::{load_replay_book, policy_factory};
pub use recording::{RecordingObserver, episode_log_path, episode_meta, fallback_name, llm_call};
pub use run_dir::{RunDir, default_run_dir, to_json, write_atomic};
pub use stats::{METRICS, MetricSummary, metric_values, summarize};
pub use train_plot::{compare_mixers, plot_run};
pub use train_q::{
    MetricsRow, TEST_SEEDS, TRAIN_SEEDS, TrainOptions, TrainSummary, checkpoint_path, metrics_csv, train_q,
};
pub use transitions::{TransitionCollector, expand_logs, offline_transitions};
