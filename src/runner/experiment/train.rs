//! Training sweeps (`train = "rmix"` or `"cihrl"` in the experiment file): every (arm, run k)
//! pair is one [`train_q`] run with config seed `seed + k` in `OUT/ARM/train-K/`, `--jobs` of
//! them at a time, each inside its own one-thread rayon pool so candle's matrix products stay on
//! that thread. A run whose marker (`sweep.json`: arm, run, seed, config hash) matches and whose last
//! metrics row reached `t_max` is skipped; one that stopped earlier is continued exactly (as
//! `train-rmix --resume` does), so raising `t_max` extends finished runs.
//!
//! The report summarises [`TRAIN_METRICS`] per arm with paired differences on the same k, keeps
//! every run's metrics rows, and draws the arms' mean learning curves (`learning`: test return
//! and TD loss against t_env, 95% CI bars) as `figures/learning-COLUMN.png|svg`.

use std::collections::BTreeMap;
use std::path::{Path, PathBuf};

use anyhow::{Context, bail};

use crate::config::Config;
use crate::fsio::write_atomic;
use crate::runner::{QTrainOptions, TrainSummary, checkpoint_path, thread_pool, to_json, train_q};

use super::common::{
    ExperimentOptions, ExperimentRun, MARKER, SweepRunMarker, arm_hash, draw_figures, on_workers,
    progress_bar, train_run_dir, write_report,
};
use super::learning::{draw_learning, learning_curves};
use super::report::{ExperimentReport, TrainRun};
use super::spec::{Arm, ExperimentSpec, TRAIN_METRICS, TrainKind, trainer};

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

/// The config hash of a run: [`arm_hash`] with the trainer's `t_max` left out.
fn run_hash(cfg: &Config, kind: TrainKind) -> String {
    let mut c = cfg.clone();
    match kind {
        TrainKind::Rmix => c.rmix.t_max = 0,
        TrainKind::Cihrl | TrainKind::Mappo => c.cihrl.t_max = 0,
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
    thread_pool(1, "train")?.install(|| train_q(&job.cfg, &opts))
}

/// Runs every (arm, run) pair not yet finished in `opts.out`, then writes the report and figures.
pub(super) fn run_train_sweep(
    spec: &ExperimentSpec,
    arms: &[Arm],
    opts: &ExperimentOptions,
) -> anyhow::Result<ExperimentRun> {
    let Some(kind) = spec.train.filter(|k| *k != TrainKind::Mappo) else {
        bail!("experiment `{}` is not a Q training sweep", spec.name)
    };
    let out = &opts.out;
    std::fs::create_dir_all(out.join("arms")).with_context(|| format!("cannot create {}", out.display()))?;
    write_atomic(&out.join("experiment.toml"), opts.spec_text.as_bytes())
        .with_context(|| format!("cannot write {}", out.join("experiment.toml").display()))?;
    let n = spec.train_seeds();
    let mut todo = Vec::new();
    let mut done: Vec<Vec<Option<TrainSummary>>> = vec![vec![None; n]; arms.len()];
    for (a, arm) in arms.iter().enumerate() {
        if kind == TrainKind::Rmix && arm.config.policy.roles < 2 {
            let roles = arm.config.policy.roles;
            bail!("arm `{}`: policy.roles = {roles}: with one role there is no role to learn", arm.name);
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
    let progress = progress_bar(todo.len() as u64, opts.quiet, "training runs");
    let finished = on_workers(opts.jobs, &todo, |job| {
        let what = format!("arm `{}`, training run {} (seed {})", job.marker.arm, job.run, job.cfg.seed);
        let result = train_one(job, kind).with_context(|| what.clone());
        if let Ok(s) = &result {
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
        }
        result
    });
    progress.finish_and_clear();
    let mut ran = Vec::new();
    for (i, result) in finished? {
        ran.push((todo[i].arm, todo[i].run, result?));
    }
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
    write_report(out, &report)?;
    let dir = out.join("figures");
    std::fs::create_dir_all(&dir).with_context(|| format!("cannot create {}", dir.display()))?;
    let mut figures = draw_learning(&spec.name, n, &report.curves, &dir)?;
    figures.extend(draw_figures(spec, arms, &report, &dir)?);
    run.report = report;
    run.figures = figures;
    Ok(run)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::runner::QMetricsRow;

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
