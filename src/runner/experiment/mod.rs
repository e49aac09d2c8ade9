//! `rally experiment FILE`: declared sweeps of arms on common random numbers, run in parallel and
//! resumably, summarised into `results.json`, a markdown report with CIs and paired differences,
//! and box plots / curves.
//!
//! In a one-way order, each file using only those above it:
//!
//! - `spec`: the experiment file, how each arm's config is layered, the training metrics;
//! - `learning`: the mean learning curves of training sweeps and their figures;
//! - `report`: the statistics, the training runs' records and the markdown;
//! - `common`: what every sweep shares (options, pair and run records, run directories, the
//!   worker loop, the report writer, the figures, the progress bar);
//! - `train`: Q training sweeps (`train = "rmix"` / `"cihrl"`): (arm, run) pairs of `train_q`;
//! - `mappo_sweep`: MAPPO training sweeps (`train = "mappo"`): (arm, run) pairs of `train_mappo`,
//!   each evaluated on the sweep's seeds;
//! - `run`: `run_experiment`, the evaluation sweep of (arm, seed) pairs, its on-disk store and
//!   resumption, and the dispatch to the training sweeps.

mod common;
mod learning;
mod mappo_sweep;
mod report;
mod run;
mod spec;
mod train;

pub use common::{
    ExperimentOptions, ExperimentRun, PairRecord, SweepRunMarker, arm_hash, pair_path, train_run_dir,
};
pub use learning::{LearningCurve, LearningPoint, learning_x};
pub use mappo_sweep::MappoEval;
pub use report::{ArmMetric, ArmReport, ExperimentReport, PairedDiff, TrainRun};
pub use run::run_experiment;
pub use spec::{
    Arm, ArmSpec, CliLayers, ExperimentSpec, FigureKind, FigureSpec, TRAIN_METRICS, TrainKind, config_number,
};
pub use train::train_metrics;
