//! Training sweeps (`train = "rmix"` or `"cihrl"` in the experiment file): every (arm, run k)
//! pair is one [`train_q`] run with config seed `seed + k` in `OUT/ARM/train-K/`, all pairs on
//! one rayon pool, each inside its own one-thread pool so candle's matrix products stay on that
//! thread. A run whose marker (`sweep.json`: arm, run, seed, config hash) matches and whose last
//! metrics row reached `t_max` is skipped; one that stopped earlier is continued exactly (as
//! `train-rmix --resume` does), so raising `t_max` extends finished runs.
//!
//! The report summarises [`TRAIN_METRICS`] per arm with paired differences on the same k, keeps
//! every run's metrics rows, and draws the arms' mean learning curves (test return and TD loss
//! against t_env, 95% CI bars) as `figures/learning-COLUMN.png|svg`.

use std::collections::BTreeMap;
use std::fmt::Write;
use std::path::{Path, PathBuf};

use anyhow::{Context, bail};
use rayon::prelude::*;
use serde::{Deserialize, Serialize};

use crate::config::Config;
use crate::fsio::write_atomic;
use crate::learn::RmixConfig;
use crate::record::{CurvePoint, CurveSeries, draw_curves};
use crate::runner::{
    MetricSummary, QMetricsRow, QTrainOptions, TrainSummary, checkpoint_path, to_json, train_q,
};

use super::report::{ExperimentReport, num};
use super::run::{ExperimentOptions, ExperimentRun, arm_hash, draw_figures, progress_bar};
use super::spec::{Arm, ExperimentSpec, TrainKind};

/// The metrics of one training run, in table order, with what each one is.
pub const TRAIN_METRICS: &[(&str, &str)] = &[
    ("final_return", "greedy test return at the end of training (mean episode reward on the test seeds)"),
    ("best_return", "best greedy test return over the run's test points, the untrained one included"),
    ("mean_return", "mean greedy test return over the test points after the start (area under the curve)"),
    ("initial_return", "greedy test return of the untrained network"),
    ("random_return", "test return of uniformly random actions"),
    ("final_td_loss", "mean TD loss over the last test interval (scaled rewards)"),
];

/// The columns of the metrics rows drawn as learning curves: name, axis label, value.
type Column = (&'static str, &'static str, fn(&QMetricsRow) -> f64);
const CURVE_COLUMNS: [Column; 2] = [
    ("test_return", "greedy test return", |r| r.test_return),
    ("td_loss", "TD loss (scaled rewards)", |r| r.td_loss),
];

/// The file in a run directory that says which sweep run it holds.
const MARKER: &str = "sweep.json";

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

/// One finished training run, as `results.json` keeps it.
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct TrainRun {
    /// The arm.
    pub arm: String,
    /// The run index k.
    pub run: usize,
    /// Its config seed.
    pub seed: u64,
    /// The mixer trained.
    pub mixer: String,
    /// Every metric of [`TRAIN_METRICS`].
    pub metrics: BTreeMap<String, f64>,
    /// Every metrics row of the run (`metrics.csv`).
    pub rows: Vec<QMetricsRow>,
}

/// One point of a mean learning curve.
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct LearningPoint {
    /// The test point ([`learning_x`]).
    pub t_env: u64,
    /// Runs with a value here.
    pub n: usize,
    /// Their mean.
    pub mean: f64,
    /// Lower bound of the 95% CI of the mean (none for one run).
    pub ci95_low: Option<f64>,
    /// Upper bound.
    pub ci95_high: Option<f64>,
}

/// One arm's mean learning curve of one column of the metrics rows.
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct LearningCurve {
    /// The arm.
    pub arm: String,
    /// `test_return` or `td_loss`.
    pub column: String,
    /// Points in t_env order.
    pub points: Vec<LearningPoint>,
}

/// The directory of run `k` of `arm`.
pub fn train_run_dir(out: &Path, arm: &str, k: usize) -> PathBuf {
    out.join(arm).join(format!("train-{k}"))
}

/// The test point a metrics row belongs to, so runs whose episodes end at different steps line
/// up: the last multiple of `test_interval` crossed, or `t_max` for the final row.
pub fn learning_x(t_env: u64, test_interval: u64, t_max: u64) -> u64 {
    if t_env >= t_max { t_max } else { t_env / test_interval.max(1) * test_interval.max(1) }
}

/// The [`TRAIN_METRICS`] of a finished run.
pub fn train_metrics(s: &TrainSummary) -> BTreeMap<String, f64> {
    let tests: Vec<f64> = s.rows.iter().map(|r| r.test_return).collect();
    let later = if tests.len() > 1 { &tests[1..] } else { &tests[..] };
    let values = [
        s.final_return,
        tests.iter().copied().fold(f64::NEG_INFINITY, f64::max),
        later.iter().sum::<f64>() / later.len().max(1) as f64,
        s.initial_return,
        s.random_return,
        s.rows.last().map_or(f64::NAN, |r| r.td_loss),
    ];
    TRAIN_METRICS.iter().map(|(m, _)| m.to_string()).zip(values).collect()
}

fn trainer(cfg: &Config, kind: TrainKind) -> &RmixConfig {
    match kind {
        TrainKind::Rmix => &cfg.rmix,
        TrainKind::Cihrl => &cfg.cihrl,
    }
}

/// The config hash of a run: [`arm_hash`] with the trainer's `t_max` left out.
fn run_hash(cfg: &Config, kind: TrainKind) -> String {
    let mut c = cfg.clone();
    match kind {
        TrainKind::Rmix => c.rmix.t_max = 0,
        TrainKind::Cihrl => c.cihrl.t_max = 0,
    }
    arm_hash(&c)
}

/// What a run directory holds.
enum Status {
    /// This run, finished at `t_max`.
    Done(Box<TrainSummary>),
    /// This run, stopped before `t_max` at a checkpoint.
    Continue,
    /// Nothing usable: start over.
    Fresh,
}

fn status(dir: &Path, marker: &SweepRunMarker, kind: TrainKind, t_max: u64) -> Status {
    let read = |f: &str| std::fs::read_to_string(dir.join(f)).ok();
    let ours = read(MARKER).and_then(|t| serde_json::from_str::<SweepRunMarker>(&t).ok());
    if ours.as_ref() != Some(marker) {
        return Status::Fresh;
    }
    let Some(s) = read("train_state.json").and_then(|t| serde_json::from_str::<TrainSummary>(&t).ok()) else {
        return Status::Fresh;
    };
    // A run trained past a since lowered t_max would report the longer run: train it again.
    match s.rows.iter().filter(|r| r.t_env >= t_max).count() {
        0 if checkpoint_path(dir, kind.action_kind()).is_file() => Status::Continue,
        1 if s.rows.last().is_some_and(|r| r.t_env >= t_max) => Status::Done(Box::new(s)),
        _ => Status::Fresh,
    }
}

/// One (arm, run) pair to train.
struct Job {
    arm: usize,
    run: usize,
    cfg: Config,
    marker: SweepRunMarker,
    dir: PathBuf,
    resume: bool,
}

/// Trains one run on a one-thread pool of its own.
fn train_one(job: &Job, kind: TrainKind) -> anyhow::Result<TrainSummary> {
    let dir = &job.dir;
    if !job.resume {
        // A stale state beside a new marker would be resumed later as if it were this run's.
        match std::fs::remove_file(dir.join("train_state.json")) {
            Err(e) if e.kind() != std::io::ErrorKind::NotFound => {
                return Err(e).with_context(|| format!("cannot clear {}", dir.display()));
            }
            _ => {}
        }
        std::fs::create_dir_all(dir).with_context(|| format!("cannot create {}", dir.display()))?;
        write_atomic(&dir.join(MARKER), to_json(&job.marker)?.as_bytes())
            .with_context(|| format!("cannot write {}", dir.join(MARKER).display()))?;
    }
    let opts = QTrainOptions {
        kind: Some(kind.action_kind()),
        out: dir.clone(),
        offline: Vec::new(),
        resume: job.resume,
        verbose: false,
    };
    let pool = rayon::ThreadPoolBuilder::new()
        .num_threads(1)
        .thread_name(|_| "rally-train".to_string())
        .build()
        .context("cannot start a training thread")?;
    pool.install(|| train_q(&job.cfg, &opts))
}

/// Runs every (arm, run) pair not yet finished in `opts.out`, then writes the report and figures.
pub(super) fn run_train_sweep(
    spec: &ExperimentSpec,
    arms: &[Arm],
    opts: &ExperimentOptions,
) -> anyhow::Result<ExperimentRun> {
    let Some(kind) = spec.train else { bail!("experiment `{}` is not a training sweep", spec.name) };
    let out = &opts.out;
    std::fs::create_dir_all(out.join("arms")).with_context(|| format!("cannot create {}", out.display()))?;
    write_atomic(&out.join("experiment.toml"), opts.spec_text.as_bytes())
        .with_context(|| format!("cannot write {}", out.join("experiment.toml").display()))?;
    let n = spec.train_seeds();
    let mut todo = Vec::new();
    let mut done: Vec<Vec<Option<TrainSummary>>> = vec![vec![None; n]; arms.len()];
    for (a, arm) in arms.iter().enumerate() {
        if kind == TrainKind::Rmix && arm.config.policy.roles < 2 {
            bail!("arm `{}`: policy.roles = 1: with one role there is no role to learn", arm.name);
        }
        let path = out.join("arms").join(format!("{}.toml", arm.name));
        write_atomic(&path, arm.config.to_toml_string().as_bytes())
            .with_context(|| format!("cannot write {}", path.display()))?;
        for (k, slot) in done[a].iter_mut().enumerate() {
            let mut cfg = arm.config.clone();
            cfg.seed = cfg.seed.wrapping_add(k as u64);
            let config_hash = run_hash(&cfg, kind);
            let marker = SweepRunMarker { arm: arm.name.clone(), run: k, seed: cfg.seed, config_hash };
            let dir = train_run_dir(out, &arm.name, k);
            let resume = match status(&dir, &marker, kind, trainer(&cfg, kind).t_max) {
                Status::Done(s) => {
                    *slot = Some(*s);
                    continue;
                }
                Status::Continue => true,
                Status::Fresh => false,
            };
            if opts.shard.owns(a * n + k) {
                todo.push(Job { arm: a, run: k, cfg, marker, dir, resume });
            }
        }
    }
    let resumed = done.iter().flatten().filter(|s| s.is_some()).count();
    let continued = todo.iter().filter(|j| j.resume).count();
    let pool = rayon::ThreadPoolBuilder::new()
        .num_threads(opts.jobs)
        .thread_name(|i| format!("rally-exp-{i}"))
        .build()
        .context("cannot start the experiment threads")?;
    let progress = progress_bar(todo.len() as u64, opts.quiet, "training runs");
    let ran: anyhow::Result<Vec<(usize, usize, TrainSummary)>> = pool.install(|| {
        todo.par_iter()
            .map(|job| {
                let what =
                    format!("arm `{}`, training run {} (seed {})", job.marker.arm, job.run, job.cfg.seed);
                let s = train_one(job, kind).with_context(|| what.clone())?;
                progress.inc(1);
                if !opts.quiet {
                    progress.suspend(|| {
                        eprintln!(
                            "{what}: final test return {:.1} ({:.0} s) in {}",
                            s.final_return,
                            s.wall_seconds,
                            job.dir.display()
                        )
                    });
                }
                Ok((job.arm, job.run, s))
            })
            .collect()
    });
    progress.finish_and_clear();
    let ran = ran?;
    let count = ran.len();
    for (a, k, s) in ran {
        done[a][k] = Some(s);
    }
    let others = done.iter().flatten().filter(|s| s.is_none()).count();
    let wall_seconds = done.iter().flatten().flatten().map(|s| s.wall_seconds).sum();
    let mut run = ExperimentRun {
        report: ExperimentReport::build(
            &spec.name,
            &spec.description,
            spec.baseline(),
            &spec.metrics,
            vec![],
        ),
        ran: count,
        resumed,
        figures: Vec::new(),
        others,
        continued,
        wall_seconds,
    };
    if others > 0 {
        // Only a sharded run gets here: the other shards' runs are not on disk yet.
        return Ok(run);
    }
    let done: Vec<Vec<TrainSummary>> =
        done.into_iter().map(|row| row.into_iter().flatten().collect()).collect();
    let base_seed = |arm: &Arm, k: usize| arm.config.seed.wrapping_add(k as u64);
    let rows = arms
        .iter()
        .zip(&done)
        .map(|(arm, runs)| {
            let rows = runs.iter().enumerate().map(|(k, s)| (base_seed(arm, k), train_metrics(s))).collect();
            (arm.name.clone(), run_hash(&arm.config, kind), rows)
        })
        .collect();
    let mut report =
        ExperimentReport::build(&spec.name, &spec.description, spec.baseline(), &spec.metrics, rows);
    report.runs = arms
        .iter()
        .zip(&done)
        .flat_map(|(arm, runs)| {
            runs.iter().enumerate().map(|(k, s)| TrainRun {
                arm: arm.name.clone(),
                run: k,
                seed: base_seed(arm, k),
                mixer: s.mixer.clone(),
                metrics: train_metrics(s),
                rows: s.rows.clone(),
            })
        })
        .collect();
    report.curves = learning_curves(arms, &done, kind);
    write_atomic(&out.join("results.json"), to_json(&report)?.as_bytes())
        .with_context(|| format!("cannot write {}", out.join("results.json").display()))?;
    write_atomic(&out.join("report.md"), report.markdown().as_bytes())
        .with_context(|| format!("cannot write {}", out.join("report.md").display()))?;
    let dir = out.join("figures");
    std::fs::create_dir_all(&dir).with_context(|| format!("cannot create {}", dir.display()))?;
    let mut figures = draw_learning(&spec.name, n, &report.curves, &dir)?;
    figures.extend(draw_figures(spec, arms, &report, &dir)?);
    run.report = report;
    run.figures = figures;
    Ok(run)
}

/// Per arm and curve column, the mean over the arm's runs at every test point.
fn learning_curves(arms: &[Arm], done: &[Vec<TrainSummary>], kind: TrainKind) -> Vec<LearningCurve> {
    let mut curves = Vec::new();
    for (arm, runs) in arms.iter().zip(done) {
        let t = trainer(&arm.config, kind);
        for (column, _, value) in CURVE_COLUMNS {
            let mut at: BTreeMap<u64, Vec<f64>> = BTreeMap::new();
            for r in runs.iter().flat_map(|s| &s.rows) {
                let v = value(r);
                if v.is_finite() {
                    at.entry(learning_x(r.t_env, t.test_interval, t.t_max)).or_default().push(v);
                }
            }
            let points = at
                .into_iter()
                .map(|(t_env, values)| {
                    let s = MetricSummary::of(column, &values);
                    LearningPoint {
                        t_env,
                        n: values.len(),
                        mean: s.mean,
                        ci95_low: s.ci95_low,
                        ci95_high: s.ci95_high,
                    }
                })
                .collect();
            curves.push(LearningCurve { arm: arm.name.clone(), column: column.to_string(), points });
        }
    }
    curves
}

/// `figures/learning-COLUMN.png|svg`: one line per arm with 95% CI bars.
fn draw_learning(
    name: &str,
    runs: usize,
    curves: &[LearningCurve],
    dir: &Path,
) -> anyhow::Result<Vec<PathBuf>> {
    let mut files = Vec::new();
    for (column, label, _) in CURVE_COLUMNS {
        let series: Vec<CurveSeries> = curves
            .iter()
            .filter(|c| c.column == column)
            .map(|c| CurveSeries {
                name: c.arm.clone(),
                points: c
                    .points
                    .iter()
                    .map(|p| CurvePoint {
                        x: p.t_env as f64,
                        mean: p.mean,
                        low: p.ci95_low.unwrap_or(p.mean),
                        high: p.ci95_high.unwrap_or(p.mean),
                    })
                    .collect(),
            })
            .collect();
        let title = format!("{name}: {label}, mean of {runs} runs per arm (95% CI)");
        for ext in ["png", "svg"] {
            let path = dir.join(format!("learning-{column}.{ext}"));
            draw_curves(&path, &title, "t_env (decision steps)", label, &series)?;
            files.push(path);
        }
    }
    Ok(files)
}

/// The report's learning-curve tables: per column, one row per test point, one column per arm.
pub(super) fn curves_markdown(curves: &[LearningCurve]) -> String {
    let mut md = String::from(
        "## Learning curves\n\nMean over the training runs at each test point, 95% CI in brackets.\n\n",
    );
    for (column, label, _) in CURVE_COLUMNS {
        let of: Vec<&LearningCurve> = curves.iter().filter(|c| c.column == column).collect();
        let xs: std::collections::BTreeSet<u64> =
            of.iter().flat_map(|c| c.points.iter().map(|p| p.t_env)).collect();
        let _ = writeln!(md, "### {column}\n\n{label}\n");
        let names: Vec<&str> = of.iter().map(|c| c.arm.as_str()).collect();
        let _ = writeln!(md, "| t_env | {} |\n|---:|{}", names.join(" | "), "---:|".repeat(names.len()));
        for x in xs {
            let cells: Vec<String> = of
                .iter()
                .map(|c| match c.points.iter().find(|p| p.t_env == x) {
                    None => "-".to_string(),
                    Some(p) => match (p.ci95_low, p.ci95_high) {
                        (Some(lo), Some(hi)) => format!("{} [{}, {}]", num(p.mean), num(lo), num(hi)),
                        _ => num(p.mean),
                    },
                })
                .collect();
            let _ = writeln!(md, "| {x} | {} |", cells.join(" | "));
        }
        md.push('\n');
    }
    md
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn rows_line_up_on_the_test_point_they_crossed() {
        // Interval 4, t_max 10: tests fire when t crosses 4 and 8 and at the end.
        assert_eq!(learning_x(0, 4, 10), 0);
        assert_eq!(learning_x(4, 4, 10), 4);
        assert_eq!(learning_x(5, 4, 10), 4, "an episode that overshot 4 still reports the 4 test");
        assert_eq!(learning_x(9, 4, 10), 8);
        assert_eq!(learning_x(10, 4, 10), 10);
        assert_eq!(learning_x(12, 4, 10), 10, "the final row is t_max whatever the overshoot");
        assert_eq!(learning_x(3, 0, 10), 3, "a zero interval does not divide by zero");
    }

    #[test]
    fn run_metrics_follow_the_rows() {
        let row = |t_env, td_loss, test_return| QMetricsRow {
            t_env,
            td_loss,
            test_return,
            ..QMetricsRow::default()
        };
        let s = TrainSummary {
            random_return: -9.0,
            initial_return: -5.0,
            final_return: -3.0,
            rows: vec![row(0, f64::NAN, -5.0), row(4, 0.5, -1.0), row(8, 0.25, -3.0)],
            ..TrainSummary::default()
        };
        let m = train_metrics(&s);
        assert_eq!(m.len(), TRAIN_METRICS.len());
        assert_eq!((m["final_return"], m["best_return"], m["initial_return"]), (-3.0, -1.0, -5.0));
        // Mean of the test returns after the start: (-1 - 3) / 2.
        assert_eq!((m["mean_return"], m["random_return"], m["final_td_loss"]), (-2.0, -9.0, 0.25));
        let only = TrainSummary { rows: vec![row(0, f64::NAN, -5.0)], ..s };
        let m = train_metrics(&only);
        assert_eq!(m["mean_return"], -5.0);
        assert!(m["final_td_loss"].is_nan());
    }
}
