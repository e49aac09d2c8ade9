//! Running an evaluation sweep (training sweeps: `train`): every (arm, seed) pair is one episode, all pairs of all arms run on one rayon
//! pool, and each finished pair is written at once as `episodes/ARM/seed-S.json` (atomically), so
//! an interrupted sweep resumes by skipping the pairs already on disk whose config hash matches.
//!
//! The run directory ends up with `experiment.toml` (the file as given), `arms/ARM.toml` (each
//! arm's resolved config), `results.json`, `report.md` and `figures/*.png|svg`.

use std::path::Path;

use anyhow::Context;
use rayon::prelude::*;

use crate::fsio::write_atomic;
use crate::runner::METRICS;
use crate::runner::eval::stats::metric_values;
use crate::runner::run::setup::{RunSetup, thread_pool};

use super::common::{
    ExperimentOptions, ExperimentRun, PairRecord, arm_hash, draw_figures, pair_path, progress_bar,
    referenced_report, write_report,
};
use super::report::ExperimentReport;
use super::spec::{Arm, ExperimentSpec, TrainKind};

/// Reads a finished pair if it is there, whole, and of this config.
fn finished(path: &Path, hash: &str) -> Option<PairRecord> {
    let text = std::fs::read_to_string(path).ok()?;
    let rec: PairRecord = serde_json::from_str(&text).ok()?;
    (rec.config_hash == hash && METRICS.iter().all(|(m, _)| rec.metrics.contains_key(*m))).then_some(rec)
}

/// Runs every (arm, seed) pair not yet finished in `opts.out`, then writes the report and figures.
pub fn run_experiment(
    spec: &ExperimentSpec,
    arms: &[Arm],
    opts: &ExperimentOptions,
) -> anyhow::Result<ExperimentRun> {
    match spec.train {
        Some(TrainKind::Mappo) => return super::mappo_sweep::run_mappo_sweep(spec, arms, opts),
        Some(_) => return super::train::run_train_sweep(spec, arms, opts),
        None => {}
    }
    let out = &opts.out;
    std::fs::create_dir_all(out.join("arms")).with_context(|| format!("cannot create {}", out.display()))?;
    write_atomic(&out.join("experiment.toml"), opts.spec_text.as_bytes())
        .with_context(|| format!("cannot write {}", out.join("experiment.toml").display()))?;
    let mut todo = Vec::new();
    let mut done: Vec<Vec<Option<PairRecord>>> = Vec::new();
    for (a, arm) in arms.iter().enumerate() {
        let cfg = &arm.config;
        let path = out.join("arms").join(format!("{}.toml", arm.name));
        write_atomic(&path, cfg.to_toml_string().as_bytes())
            .with_context(|| format!("cannot write {}", path.display()))?;
        std::fs::create_dir_all(out.join("episodes").join(&arm.name))
            .with_context(|| format!("cannot create the episode directory of arm `{}`", arm.name))?;
        let hash = arm_hash(cfg);
        let row: Vec<Option<PairRecord>> = (0..cfg.eval.episodes)
            .map(|k| finished(&pair_path(out, &arm.name, cfg.seed.wrapping_add(k as u64)), &hash))
            .collect();
        let first = done.iter().map(Vec::len).sum::<usize>();
        todo.extend(
            row.iter()
                .enumerate()
                .filter(|&(k, r)| r.is_none() && opts.shard.owns(first + k))
                .map(|(k, _)| (a, k)),
        );
        done.push(row);
    }
    let resumed = done.iter().flatten().filter(|r| r.is_some()).count();
    // Every arm's setup is built up front on one shared pool, so a bad LLM setup, network or
    // pursuer checkpoint of any arm fails before any episode runs.
    let pool = thread_pool(opts.jobs, "exp")?;
    let setups = arms
        .iter()
        .map(|arm| {
            RunSetup::with_pool(&arm.config, pool.clone()).with_context(|| format!("arm `{}`", arm.name))
        })
        .collect::<anyhow::Result<Vec<_>>>()?;
    let progress = progress_bar(todo.len() as u64, opts.quiet, "episodes");
    let ran: anyhow::Result<Vec<((usize, usize), PairRecord)>> = pool.install(|| {
        todo.par_iter()
            .map(|&(a, k)| {
                let arm = &arms[a];
                let cfg = &arm.config;
                let seed = cfg.seed.wrapping_add(k as u64);
                let result = setups[a].run(seed, &mut ());
                let metrics =
                    METRICS.iter().map(|(m, _)| m.to_string()).zip(metric_values(&result)).collect();
                let rec = PairRecord { arm: arm.name.clone(), seed, config_hash: arm_hash(cfg), metrics };
                let path = pair_path(out, &arm.name, seed);
                let json = serde_json::to_vec(&rec).context("cannot encode an episode result")?;
                write_atomic(&path, &json).with_context(|| format!("cannot write {}", path.display()))?;
                progress.inc(1);
                Ok(((a, k), rec))
            })
            .collect()
    });
    progress.finish_and_clear();
    let ran = ran?;
    let count = ran.len();
    for ((a, k), rec) in ran {
        done[a][k] = Some(rec);
    }
    let others = done.iter().flatten().filter(|r| r.is_none()).count();
    if others > 0 {
        // Only a sharded run gets here: the other shards' pairs are not on disk yet.
        let report = ExperimentReport::build(
            &spec.name,
            &spec.description,
            spec.baseline(),
            &spec.metrics,
            Vec::new(),
        );
        return Ok(ExperimentRun {
            report,
            ran: count,
            resumed,
            figures: Vec::new(),
            others,
            continued: 0,
            wall_seconds: 0.0,
        });
    }
    let rows = arms
        .iter()
        .zip(done)
        .map(|(arm, row)| {
            let rows = row.into_iter().flatten().map(|r| (r.seed, r.metrics)).collect();
            (arm.name.clone(), arm_hash(&arm.config), rows)
        })
        .collect();
    let report = referenced_report(spec, rows)?;
    write_report(out, &report)?;
    let figures = draw_figures(spec, arms, &report, &out.join("figures"))?;
    Ok(ExperimentRun { report, ran: count, resumed, figures, others, continued: 0, wall_seconds: 0.0 })
}
