//! What every sweep of `rally experiment` shares: its options and what it did, the on-disk
//! record of a finished (arm, seed) pair and of a training run (`sweep.json`), the run
//! directories, the worker loop, the report writer, the figures and the progress bar. The
//! evaluation sweep (`run.rs`) and the two training sweeps (`train.rs`, `mappo_sweep.rs`) build
//! on it.

use std::collections::BTreeMap;
use std::io::IsTerminal;
use std::path::{Path, PathBuf};

use anyhow::{Context, bail};
use indicatif::{ProgressBar, ProgressDrawTarget, ProgressStyle};
use serde::{Deserialize, Serialize};

use crate::config::Config;
use crate::fsio::write_atomic;
use crate::record::{BoxSeries, CurvePoint, CurveSeries, draw_boxplot, draw_curves};
use crate::runner::{Shard, to_json};

use super::report::{ArmRows, ExperimentReport};
use super::spec::{Arm, ExperimentSpec, FigureKind, config_number};

/// How to run a sweep (nothing here changes its results).
#[derive(Clone, Debug, Default)]
pub struct ExperimentOptions {
    /// The run directory (created if needed; an earlier run of the same sweep there is resumed).
    pub out: PathBuf,
    /// Worker threads; 0 = one per core.
    pub jobs: usize,
    /// No progress bar.
    pub quiet: bool,
    /// The experiment file's text, copied into the run directory.
    pub spec_text: String,
    /// Run only this shard of the (arm, seed) pairs (canonical order: arm by arm, seed by seed).
    /// A sharded run writes its pairs but no report; a later run without a shard over the
    /// gathered `episodes/` assembles it (running nothing).
    pub shard: Shard,
}

/// One finished (arm, seed) pair as stored on disk.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct PairRecord {
    /// The arm.
    pub arm: String,
    /// The episode seed.
    pub seed: u64,
    /// [`arm_hash`] of the arm's config when it ran.
    pub config_hash: String,
    /// Every metric of [`METRICS`].
    pub metrics: BTreeMap<String, f64>,
}

/// What the sweep did.
#[derive(Clone, Debug)]
pub struct ExperimentRun {
    /// The report (also written as results.json and report.md).
    pub report: ExperimentReport,
    /// Pairs run now.
    pub ran: usize,
    /// Pairs found finished on disk and skipped.
    pub resumed: usize,
    /// Figure files written.
    pub figures: Vec<PathBuf>,
    /// Pairs neither finished nor in this shard (0 unless sharded).
    pub others: usize,
    /// Training sweeps: of the runs run now, those continued from their last checkpoint.
    pub continued: usize,
    /// Training sweeps: the training wall time summed over every run reported, in s (not a
    /// result: it differs run to run, so it is not in results.json).
    pub wall_seconds: f64,
}

/// What an arm computes per seed: the results hash with the seed and episode count left out, so
/// a sweep resumed with more episodes keeps the pairs it has.
pub fn arm_hash(cfg: &Config) -> String {
    let mut c = cfg.clone();
    c.seed = 0;
    c.eval.episodes = 0;
    c.results_hash()
}

/// The file of one finished pair.
pub fn pair_path(out: &Path, arm: &str, seed: u64) -> PathBuf {
    out.join("episodes").join(arm).join(format!("seed-{seed}.json"))
}

/// The report of `rows` with the arms' published values (`[arms.reference]`).
pub(super) fn referenced_report(
    spec: &ExperimentSpec,
    rows: Vec<ArmRows>,
) -> anyhow::Result<ExperimentReport> {
    let refs: Vec<_> = spec.arms.iter().map(|a| (a.name.clone(), a.reference.clone())).collect();
    ExperimentReport::build(&spec.name, &spec.description, spec.baseline(), &spec.metrics, rows)
        .with_references(&refs)
}

/// Writes `results.json` and `report.md` of `report` into `out`, atomically.
pub(super) fn write_report(out: &Path, report: &ExperimentReport) -> anyhow::Result<()> {
    write_atomic(&out.join("results.json"), to_json(report)?.as_bytes())
        .with_context(|| format!("cannot write {}", out.join("results.json").display()))?;
    write_atomic(&out.join("report.md"), report.markdown().as_bytes())
        .with_context(|| format!("cannot write {}", out.join("report.md").display()))
}

/// Runs `job` on every item, `jobs` at a time (0 = one per core) on plain threads (a rayon
/// worker waiting in another pool's `install` would steal more items meanwhile and start every
/// training at once); after the first error no new item starts. Returns each item's index and
/// result, those run.
pub(super) fn on_workers<T: Sync, R: Send>(
    jobs: usize,
    items: &[T],
    job: impl Fn(&T) -> anyhow::Result<R> + Sync,
) -> anyhow::Result<Vec<(usize, anyhow::Result<R>)>> {
    use std::sync::atomic::{AtomicBool, AtomicUsize, Ordering};
    let workers = match jobs {
        0 => std::thread::available_parallelism().map_or(1, |n| n.get()),
        j => j,
    };
    let (next, failed) = (AtomicUsize::new(0), AtomicBool::new(false));
    let worker = || {
        let mut mine = Vec::new();
        while !failed.load(Ordering::Relaxed) {
            let i = next.fetch_add(1, Ordering::Relaxed);
            let Some(item) = items.get(i) else { break };
            let result = job(item);
            if result.is_err() {
                failed.store(true, Ordering::Relaxed);
            }
            mine.push((i, result));
        }
        mine
    };
    std::thread::scope(|scope| {
        let mut handles = Vec::new();
        for w in 0..workers.clamp(1, items.len().max(1)) {
            let thread = std::thread::Builder::new().name(format!("rally-exp-{w}"));
            handles.push(thread.spawn_scoped(scope, worker).context("cannot start the experiment threads")?);
        }
        Ok(handles
            .into_iter()
            .flat_map(|h| h.join().unwrap_or_else(|panic| std::panic::resume_unwind(panic)))
            .collect())
    })
}

/// Draws the declared figures as PNG and SVG; returns the files written.
pub(super) fn draw_figures(
    spec: &ExperimentSpec,
    arms: &[Arm],
    report: &ExperimentReport,
    dir: &Path,
) -> anyhow::Result<Vec<PathBuf>> {
    if spec.figures.is_empty() {
        return Ok(Vec::new());
    }
    std::fs::create_dir_all(dir).with_context(|| format!("cannot create {}", dir.display()))?;
    let mut files = Vec::new();
    for fig in &spec.figures {
        let metrics = if fig.metrics.is_empty() { &spec.metrics } else { &fig.metrics };
        for metric in metrics {
            let values = |a: &super::report::ArmReport| a.values.get(metric).cloned().unwrap_or_default();
            let stem = match (fig.kind, &fig.x) {
                (FigureKind::Box, _) => format!("box-{metric}"),
                (FigureKind::Curve, Some(x)) => format!("curve-{metric}-vs-{x}"),
                (FigureKind::Curve, None) => bail!("a curve figure needs `x`"),
            };
            let title = format!("{}: {metric}", spec.name);
            for ext in ["png", "svg"] {
                let path = dir.join(format!("{stem}.{ext}"));
                match (fig.kind, &fig.x) {
                    (FigureKind::Curve, Some(x)) => {
                        // One line per policy, so arms of two policies swept over the same key
                        // (rally and cihrl against uav.count) are two curves.
                        let mut series: Vec<CurveSeries> = Vec::new();
                        for (arm, r) in arms.iter().zip(&report.arms) {
                            let Some(m) = r.metrics.iter().find(|m| &m.summary.metric == metric) else {
                                continue;
                            };
                            let Some(at) = config_number(&arm.config, x) else { continue };
                            let s = &m.summary;
                            let point = CurvePoint {
                                x: at,
                                mean: s.mean,
                                low: s.ci95_low.unwrap_or(s.mean),
                                high: s.ci95_high.unwrap_or(s.mean),
                            };
                            let name = arm.config.policy.kind.name().to_string();
                            match series.iter_mut().find(|c| c.name == name) {
                                Some(c) => c.points.push(point),
                                None => series.push(CurveSeries { name, points: vec![point] }),
                            }
                        }
                        if let [one] = series.as_mut_slice() {
                            one.name = metric.clone();
                        }
                        draw_curves(&path, &title, x, metric, &series)?;
                    }
                    _ => {
                        let series: Vec<BoxSeries> = report
                            .arms
                            .iter()
                            .map(|a| BoxSeries { name: a.name.clone(), values: values(a) })
                            .collect();
                        draw_boxplot(&path, &title, metric, &series)?;
                    }
                }
                files.push(path);
            }
        }
    }
    Ok(files)
}

/// A bar counting `unit` (hidden when quiet or stderr is not a terminal).
pub(super) fn progress_bar(len: u64, quiet: bool, unit: &str) -> ProgressBar {
    if quiet || !std::io::stderr().is_terminal() {
        return ProgressBar::with_draw_target(Some(len), ProgressDrawTarget::hidden());
    }
    let bar = ProgressBar::new(len);
    let template = format!("{{bar:40}} {{pos}}/{{len}} {unit}  {{elapsed}} (eta {{eta}})");
    if let Ok(style) = ProgressStyle::with_template(&template) {
        bar.set_style(style);
    }
    bar
}

/// The file in a run directory that says which sweep run it holds.
pub(super) const MARKER: &str = "sweep.json";

/// What a sweep's training run is (`sweep.json` in its directory).
#[derive(Clone, Debug, PartialEq, Eq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct SweepRunMarker {
    /// The arm.
    pub arm: String,
    /// The run index k.
    pub run: usize,
    /// Its config seed (`seed + k`).
    pub seed: u64,
    /// [`arm_hash`] of its config with the trainer's `t_max` left out (a longer run extends it).
    pub config_hash: String,
}

/// The directory of run `k` of `arm`.
pub fn train_run_dir(out: &Path, arm: &str, k: usize) -> PathBuf {
    out.join(arm).join(format!("train-{k}"))
}
