//! Runs the task, one folder per job, in a one-way order:
//!
//! - `run`: the core every job shares: the hierarchical episode loop, the run's setup (policy
//!   and pursuer factories, the worker pool), episode recording, run directories and the
//!   step-by-step environment of outside learners (the Python binding's core);
//! - `eval`: parallel evaluation, sharding over batch jobs (`--shard K/N`, `rally merge`), the
//!   statistics of the tables and the run-dependent metric rows (uses `run`);
//! - `train`: the training loops of the value-decomposition learners (RMIX, CIHRL), of the MAPPO
//!   goal policies and of the PPO pursuer, with their transitions, rollouts, summaries and curves
//!   (uses `run`);
//! - `dataset`: teacher-data collection and the fine-tuning export (uses `run`);
//! - `sitl`: the real-time loop that flies the swarm's PX4 vehicles (uses `run`);
//! - [`experiment`]: declared sweeps of evaluations and trainings (uses all of the above).
//!
//! Rank 8: uses everything above it, and the resolved [`crate::config::Config`]. The items every
//! caller needs are re-exported here.

mod dataset;
mod eval;
pub mod experiment;
mod run;
mod sitl;
mod train;

/// The LoRA merge of `llm.local.lora`, for `rally merge-lora`.
pub use crate::nn::{LoraAdapter, MergeReport, write_merged};
pub use dataset::collect::{
    COLLECT_JSON, CallCounts, CollectOptions, CollectReport, EPISODES_DIR, collect, finished_logs,
};
pub use dataset::export::{Export, check_dataset_name, export_sft, write_dataset};
pub use eval::evaluate::{EvalOptions, RecordOptions, evaluate, evaluate_shard, evaluate_with};
pub use eval::report::EvalReport;
pub use eval::run_metrics::run_metric_rows;
pub use eval::shard::{Shard, ShardError, merge_reports};
pub use eval::stats::{
    METRICS, MetricSummary, QUADROTOR_METRICS, RUN_METRICS, metric_values, summarize, support,
};
pub use run::episode::{EpisodeObserver, EpisodeResult, run_episode};
pub use run::gym::{ActionError, GymEnv, GymStep, Level};
pub use run::policies::{load_replay_book, policy_factory};
pub use run::recording::{RecordingObserver, episode_log_path, episode_meta, llm_call};
pub use run::run_dir::{RunDir, RunIdentity, default_run_dir, to_json, write_atomic};
pub use run::setup::{RunSetup, thread_pool};
pub use sitl::{LostVehicle, SitlReport, run_sitl};
pub use train::mappo::{
    MappoOptions, MappoRow, MappoSummary, mappo_checkpoint, mappo_metrics_csv, train_mappo,
};
pub use train::plot::plot_run;
pub use train::pursuer::{
    METRICS_HEADER, MetricsRow, PURSUER_CHECKPOINT, TrainOptions, TrainReport, train_pursuer,
};
pub use train::q::{
    OFFLINE_SEEDS, QTrainOptions, TEST_SEEDS, TRAIN_SEEDS, checkpoint_path, compare_mixers, train_q,
};
pub use train::q_summary::{QMetricsRow, TrainSummary, metrics_csv};
pub use train::rollout::{RewardTracker, collect_rollout, training_episode};
pub use train::transitions::{TransitionCollector, expand_logs, offline_transitions};
