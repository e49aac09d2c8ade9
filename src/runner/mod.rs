//! Runs episodes: the hierarchical loop, the step-by-step environment of outside learners, parallel evaluation, teacher-data collection and the
//! fine-tuning export, episode recording, statistics, run directories, sharding a run over batch
//! jobs (`--shard K/N`, `rally merge`), the PPO pursuer's training loop, and the training loops
//! of the value-decomposition learners (RMIX, CIHRL) and of the MAPPO goal policies.
//!
//! Rank 8: uses everything above it, and the resolved [`crate::config::Config`].

mod collect;
mod episode;
pub mod experiment;
mod eval;
mod eval_report;
mod export;
mod gym;
mod policies;
mod pursuer_rollout;
mod recording;
mod run_dir;
mod run_metrics;
mod setup;
mod shard;
mod sitl;
mod stats;
mod train_pursuer;
mod train_mappo;
mod train_plot;
mod q_summary;
mod train_q;
mod transitions;

/// The LoRA merge of `llm.local.lora`, for `rally merge-lora`.
pub use crate::nn::{LoraAdapter, MergeReport, write_merged};
pub use collect::{
    COLLECT_JSON, CallCounts, CollectOptions, CollectReport, EPISODES_DIR, collect, finished_logs,
};
pub use episode::{EpisodeObserver, EpisodeResult, run_episode};
pub use eval::{EvalOptions, RecordOptions, evaluate, evaluate_shard, evaluate_with};
pub use eval_report::EvalReport;
pub use export::{Export, check_dataset_name, export_sft, write_dataset};
pub use gym::{ActionError, GymEnv, GymStep, Level};
pub use policies::{load_replay_book, policy_factory};
pub use pursuer_rollout::{RewardTracker, collect_rollout, training_episode};
pub use q_summary::{QMetricsRow, TrainSummary, metrics_csv};
pub use recording::{RecordingObserver, episode_log_path, episode_meta, llm_call};
pub use run_dir::{RunDir, RunIdentity, default_run_dir, to_json, write_atomic};
pub use run_metrics::run_metric_rows;
pub use setup::{RunSetup, thread_pool};
pub use shard::{Shard, ShardError, merge_reports};
pub use sitl::{LostVehicle, SitlReport, run_sitl};
pub use stats::{METRICS, MetricSummary, QUADROTOR_METRICS, RUN_METRICS, metric_values, summarize, support};
pub use train_mappo::{
    MappoOptions, MappoRow, MappoSummary, mappo_checkpoint, mappo_metrics_csv, train_mappo,
};
pub use train_plot::plot_run;
pub use train_pursuer::{
    METRICS_HEADER, MetricsRow, PURSUER_CHECKPOINT, TrainOptions, TrainReport, train_pursuer,
};
pub use train_q::{
    OFFLINE_SEEDS, QTrainOptions, TEST_SEEDS, TRAIN_SEEDS, checkpoint_path, compare_mixers, train_q,
};
pub use transitions::{TransitionCollector, expand_logs, offline_transitions};
