//! `rally experiment FILE`: declared sweeps of arms on common random numbers, run in parallel and
//! resumably, summarised into `results.json`, a markdown report with CIs and paired differences,
//! and box plots / curves.
//!
//! - `spec`: the experiment file and how each arm's config is layered;
//! - `run`: the (arm, seed) pairs, their on-disk store and resumption, the figures;
//! - `report`: the statistics and the markdown;
//! - `train`: training sweeps (`train = "rmix"`): (arm, run) pairs of `train_q`, their learning
//!   summaries;
//! - `learning`: their mean learning curves, figures and tables;
//! - `mappo_sweep`: MAPPO training sweeps (`train = "mappo"`): (arm, run) pairs of `train_mappo`,
//!   each evaluated on the sweep's seeds.

mod learning;
mod mappo_sweep;
mod report;
mod run;
mod spec;
mod train;

pub use learning::{LearningCurve, LearningPoint, learning_x};
pub use mappo_sweep::MappoEval;
pub use report::{ArmMetric, ArmReport, ExperimentReport, PairedDiff};
pub use run::{ExperimentOptions, ExperimentRun, PairRecord, arm_hash, pair_path, run_experiment};
pub use spec::{Arm, ArmSpec, CliLayers, ExperimentSpec, FigureKind, FigureSpec, TrainKind, config_number};
pub use train::{SweepRunMarker, TRAIN_METRICS, TrainRun, train_metrics, train_run_dir};
