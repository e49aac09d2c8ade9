//! MAPPO training sweeps (`train = "mappo"` in the experiment file): every (arm, run k) pair is
//! one [`train_mappo`] run with config seed `train_seed + k` (default `seed + k`) in
//! `OUT/ARM/train-K/`, `--jobs` of them at a time, each on one thread (`mappo.jobs = 1` inside a
//! one-thread rayon pool, so candle's products stay on it: the same run, bit for bit, as
//! `RAYON_NUM_THREADS=1 rally train-mappo --seed S --set mappo.jobs=1` with the arm's keys; a
//! two-thread training beside a build on 2 cores ran ~23 s an update here, against the 1.1 s
//! that models/README.md gives for an idle machine), then the trained network is evaluated
//! greedily on the sweep's `episodes` evaluation seeds (`seed`, `seed + 1`, ...: the same seeds
//! for every run of every arm) under the arm's keys plus `eval_set` (e.g. a test density).
//!
//! A run's metrics are the means over its evaluation episodes of every metric of [`METRICS`];
//! an arm's figure is the mean over its training runs with their spread (std, 95% CI over the
//! runs), and paired differences pair run k of one arm with run k of the baseline. Resumption:
//! a run whose marker (`sweep.json`) matches and whose summary reached `mappo.updates` is not
//! trained again, one that stopped earlier continues from its checkpoint exactly (as
//! `train-mappo --resume`), and its evaluation (`eval.json`) is reused when its config hash and
//! episode count match.

use std::collections::BTreeMap;
use std::path::Path;

use anyhow::{Context, bail};
use rayon::prelude::*;
use serde::{Deserialize, Serialize};

use crate::config::Config;
use crate::fsio::write_atomic;
use crate::policy::{MappoMethod, PolicyKind};
use crate::runner::eval::stats::metric_values;
use crate::runner::run::setup::{RunSetup, thread_pool};
use crate::runner::{METRICS, MappoOptions, MappoSummary, mappo_checkpoint, to_json, train_mappo};

use super::common::{
    ExperimentOptions, ExperimentRun, PairRecord, SweepRunMarker, arm_hash, draw_figures, on_workers,
    progress_bar, referenced_report, train_run_dir, write_report,
};
use super::spec::{Arm, ExperimentSpec};

/// The file in a run directory that says which sweep run it holds.
const MARKER: &str = "sweep.json";
/// The evaluation of a run's final network.
const EVAL: &str = "eval.json";

/// A run's evaluation as stored in `eval.json`.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct MappoEval {
    /// [`arm_hash`] of the evaluation config (the checkpoint named by its path).
    pub config_hash: String,
    /// Every evaluation episode, in seed order.
    pub episodes: Vec<PairRecord>,
}

/// The config hash of a training run: [`arm_hash`] with `mappo.updates` and `mappo.jobs` left
/// out (a longer run extends a shorter one; threads do not change a result).
fn run_hash(cfg: &Config) -> String {
    let mut c = cfg.clone();
    c.mappo.updates = 0;
    c.mappo.jobs = 0;
    arm_hash(&c)
}

/// The policy that plays a network of `method`.
fn policy_of(method: MappoMethod) -> PolicyKind {
    match method {
        MappoMethod::Mappo => PolicyKind::Mappo,
        MappoMethod::CihrlConsensus => PolicyKind::CihrlConsensus,
    }
}

/// The evaluation config of the network trained in `dir` by `train`: `eval` (the arm's keys with
/// `eval_set`) playing it.
fn eval_config(eval: &Config, train: &Config, dir: &Path) -> Config {
    let mut c = eval.clone();
    let method = train.mappo.method;
    c.policy.kind = policy_of(method);
    let file = mappo_checkpoint(dir, method).to_string_lossy().into_owned();
    match method {
        MappoMethod::Mappo => c.policy.mappo_checkpoint = file,
        MappoMethod::CihrlConsensus => c.policy.consensus_checkpoint = file,
    }
    c
}

/// Whether the run in `dir` is this one and how far it got.
fn trained_updates(dir: &Path, marker: &SweepRunMarker) -> Option<usize> {
    let read = |f: &str| std::fs::read_to_string(dir.join(f)).ok();
    let ours = read(MARKER).and_then(|t| serde_json::from_str::<SweepRunMarker>(&t).ok());
    if ours.as_ref() != Some(marker) {
        return None;
    }
    let s: MappoSummary = serde_json::from_str(&read("train_state.json")?).ok()?;
    Some(s.rows.len())
}

/// The training config of run `k` of `arm`: seed `train_seed + k`, one rollout thread.
fn run_config(arm: &Arm, train_seed: Option<u64>, k: usize) -> Config {
    let mut cfg = arm.config.clone();
    cfg.seed = train_seed.unwrap_or(cfg.seed).wrapping_add(k as u64);
    cfg.mappo.jobs = 1;
    cfg
}

/// Trains (or continues) run `k` of `arm` with `cfg` on a one-thread pool of its own; whether it
/// trained now (false: it was finished).
fn train_run(
    out: &Path,
    arm: &Arm,
    cfg: &Config,
    k: usize,
    progress: &indicatif::ProgressBar,
    quiet: bool,
) -> anyhow::Result<bool> {
    let marker = SweepRunMarker { arm: arm.name.clone(), run: k, seed: cfg.seed, config_hash: run_hash(cfg) };
    let dir = train_run_dir(out, &arm.name, k);
    let what = format!("arm `{}`, training run {k} (seed {})", arm.name, cfg.seed);
    let updates = cfg.mappo.updates;
    let done = trained_updates(&dir, &marker);
    if done.is_some_and(|u| u > updates) {
        bail!(
            "{what}: {} holds {} updates, more than mappo.updates = {updates}; use another --out",
            dir.display(),
            done.unwrap_or_default()
        );
    }
    let trained = done != Some(updates);
    if trained {
        let resume = done.is_some_and(|u| u > 0) && mappo_checkpoint(&dir, cfg.mappo.method).is_file();
        std::fs::create_dir_all(&dir).with_context(|| format!("cannot create {}", dir.display()))?;
        // An evaluation of an earlier network, or a stale state beside a new marker, would be
        // taken later as this run's.
        let stale: &[&str] = if resume { &[EVAL] } else { &[EVAL, "train_state.json"] };
        for f in stale {
            match std::fs::remove_file(dir.join(f)) {
                Err(e) if e.kind() != std::io::ErrorKind::NotFound => {
                    return Err(e).with_context(|| format!("cannot clear {}", dir.display()));
                }
                _ => {}
            }
        }
        if !resume {
            write_atomic(&dir.join(MARKER), to_json(&marker)?.as_bytes())
                .with_context(|| format!("cannot write {}", dir.join(MARKER).display()))?;
        }
        let opts = MappoOptions { updates: None, out: dir.clone(), resume, verbose: false };
        let s = thread_pool(1, "train")?.install(|| train_mappo(cfg, &opts)).with_context(|| what.clone())?;
        if !quiet {
            // Only the line under the bar's lock (the other trainings go on meanwhile).
            let line = format!(
                "{what}: final test return {:.1} ({:.0} s) in {}",
                s.final_return,
                s.wall_seconds,
                dir.display()
            );
            progress.suspend(|| eprintln!("{line}"));
        }
    }
    Ok(trained)
}

/// Evaluates the network of run `k` (in `dir`) on the sweep's evaluation seeds: every episode,
/// and whether they ran now (false: `eval.json` held them).
fn evaluate(
    eval: &Config,
    train: &Config,
    dir: &Path,
    arm: &str,
    pool: &std::sync::Arc<rayon::ThreadPool>,
) -> anyhow::Result<(Vec<PairRecord>, bool)> {
    let cfg = eval_config(eval, train, dir);
    let hash = arm_hash(&cfg);
    let path = dir.join(EVAL);
    let stored = std::fs::read_to_string(&path).ok().and_then(|t| serde_json::from_str::<MappoEval>(&t).ok());
    if let Some(e) = stored.filter(|e| e.config_hash == hash && e.episodes.len() == cfg.eval.episodes) {
        return Ok((e.episodes, false));
    }
    let setup =
        RunSetup::with_pool(&cfg, pool.clone()).with_context(|| format!("arm `{arm}`: evaluation"))?;
    let episodes: Vec<PairRecord> = pool.install(|| {
        (0..cfg.eval.episodes as u64)
            .into_par_iter()
            .map(|k| {
                let seed = cfg.seed.wrapping_add(k);
                let result = setup.run(seed, &mut ());
                let metrics =
                    METRICS.iter().map(|(m, _)| m.to_string()).zip(metric_values(&result)).collect();
                PairRecord { arm: arm.to_string(), seed, config_hash: hash.clone(), metrics }
            })
            .collect()
    });
    let stored = MappoEval { config_hash: hash, episodes };
    write_atomic(&path, to_json(&stored)?.as_bytes())
        .with_context(|| format!("cannot write {}", path.display()))?;
    Ok((stored.episodes, true))
}

/// The mean of every metric over a run's evaluation episodes.
fn run_means(episodes: &[PairRecord]) -> BTreeMap<String, f64> {
    METRICS
        .iter()
        .map(|(m, _)| {
            let sum: f64 = episodes.iter().map(|e| e.metrics.get(*m).copied().unwrap_or(f64::NAN)).sum();
            (m.to_string(), sum / episodes.len().max(1) as f64)
        })
        .collect()
}

/// Trains and evaluates every (arm, run) pair not yet done in `opts.out`, then writes the report.
pub(super) fn run_mappo_sweep(
    spec: &ExperimentSpec,
    arms: &[Arm],
    opts: &ExperimentOptions,
) -> anyhow::Result<ExperimentRun> {
    if !opts.shard.is_all() {
        bail!("a MAPPO training sweep runs whole (it trains one run at a time): drop --shard");
    }
    let out = &opts.out;
    std::fs::create_dir_all(out.join("arms")).with_context(|| format!("cannot create {}", out.display()))?;
    write_atomic(&out.join("experiment.toml"), opts.spec_text.as_bytes())
        .with_context(|| format!("cannot write {}", out.join("experiment.toml").display()))?;
    let n = spec.train_seeds();
    for arm in arms {
        let path = out.join("arms").join(format!("{}.toml", arm.name));
        write_atomic(&path, arm.config.to_toml_string().as_bytes())
            .with_context(|| format!("cannot write {}", path.display()))?;
    }
    // Every training first, `--jobs` at a time; then the evaluations.
    let pairs: Vec<(usize, usize)> = (0..arms.len()).flat_map(|a| (0..n).map(move |k| (a, k))).collect();
    let progress = progress_bar(pairs.len() as u64, opts.quiet, "training runs");
    let trained = on_workers(opts.jobs, &pairs, |&(a, k)| {
        let cfg = run_config(&arms[a], spec.train_seed, k);
        let result = train_run(out, &arms[a], &cfg, k, &progress, opts.quiet);
        progress.inc(1);
        result
    })?;
    progress.finish_and_clear();
    let mut now: BTreeMap<(usize, usize), bool> = BTreeMap::new();
    for (i, result) in trained {
        now.insert(pairs[i], result?);
    }
    let pool = thread_pool(opts.jobs, "exp")?;
    let (mut ran, mut resumed, mut wall_seconds) = (0, 0, 0.0);
    let mut rows = Vec::new();
    for (a, arm) in arms.iter().enumerate() {
        let eval = arm.eval_config.as_ref().unwrap_or(&arm.config);
        let mut arm_rows = Vec::new();
        for k in 0..n {
            let cfg = run_config(arm, spec.train_seed, k);
            let dir = train_run_dir(out, &arm.name, k);
            let (episodes, evaluated) = evaluate(eval, &cfg, &dir, &arm.name, &pool)?;
            let summary = std::fs::read_to_string(dir.join("train_state.json")).ok();
            wall_seconds += summary
                .and_then(|t| serde_json::from_str::<MappoSummary>(&t).ok())
                .map_or(0.0, |s| s.wall_seconds);
            if now.get(&(a, k)).copied().unwrap_or(false) || evaluated {
                ran += 1;
            } else {
                resumed += 1;
            }
            arm_rows.push((cfg.seed, run_means(&episodes)));
        }
        rows.push((arm.name.clone(), run_hash(&arm.config), arm_rows));
    }
    let report = referenced_report(spec, rows)?;
    write_report(out, &report)?;
    let figures = draw_figures(spec, arms, &report, &out.join("figures"))?;
    Ok(ExperimentRun { report, ran, resumed, figures, others: 0, continued: 0, wall_seconds })
}
