//! Parallel evaluation: `eval.episodes` episodes of one resolved [`Config`] on a local rayon pool,
//! episode k with seed `seed + k`, each with its own policy and pursuer, gathered in episode order
//! and summarised into an [`EvalReport`].
//!
//! The report holds nothing that depends on the thread count or the clock, so two evaluations of
//! the same config give byte-identical `results.json` whatever `eval.jobs` is.

use std::io::IsTerminal;
use std::time::Instant;

use anyhow::{Context, bail};
use indicatif::{ProgressBar, ProgressDrawTarget, ProgressStyle};
use rayon::prelude::*;
use serde::Serialize;

use crate::config::Config;
use crate::policy::make_policy;

use super::episode::{EpisodeResult, make_pursuer, run_episode};
use super::stats::{MetricSummary, summarize};

/// How to run an evaluation (what does not change its results).
#[derive(Clone, Copy, Debug, Default)]
pub struct EvalOptions {
    /// No progress bar. The bar is also hidden whenever stderr is not a terminal.
    pub quiet: bool,
}

/// The outcome of an evaluation: what `results.json` holds.
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct EvalReport {
    /// High-level policy name (`policy.kind`).
    pub policy: String,
    /// Swarm size (`uav.count`).
    pub agents: usize,
    /// Number of episodes run (`eval.episodes`); the list itself is [`EvalReport::episodes`].
    pub episode_count: usize,
    /// Base seed; episode k ran with seed `seed + k`.
    pub seed: u64,
    /// Steps per episode (`episode.steps`).
    pub steps: usize,
    /// [`Config::hash`] of the resolved config with `eval.jobs` cleared: the thread count never
    /// changes results, so runs that differ only in it share a hash.
    pub config_hash: String,
    /// Wall-clock duration, in s; not serialised, so reruns stay byte-identical.
    #[serde(skip)]
    pub wall_seconds: f64,
    /// Worker threads used; not serialised, for the same reason.
    #[serde(skip)]
    pub threads: usize,
    /// One row per metric of [`super::METRICS`], in that order.
    pub summary: Vec<MetricSummary>,
    /// Every episode's result, in episode (= seed) order.
    pub episodes: Vec<EpisodeResult>,
}

impl EvalReport {
    /// The summary row of `metric`, if it is one of [`super::METRICS`].
    pub fn metric(&self, metric: &str) -> Option<&MetricSummary> {
        self.summary.iter().find(|s| s.metric == metric)
    }
}

/// The hash that identifies what an evaluation computes: [`Config::hash`] with `eval.jobs` = 0.
pub fn results_hash(cfg: &Config) -> String {
    let mut c = cfg.clone();
    c.eval.jobs = 0;
    c.hash()
}

/// Runs `cfg.eval.episodes` episodes of `cfg` on `cfg.eval.jobs` threads (0 = rayon's default:
/// `RAYON_NUM_THREADS`, else one per core) and summarises them.
///
/// Fails only when there is nothing to run or the thread pool cannot be built.
pub fn evaluate(cfg: &Config, opts: &EvalOptions) -> anyhow::Result<EvalReport> {
    let n = cfg.eval.episodes;
    if n == 0 {
        bail!("eval.episodes is 0: nothing to evaluate");
    }
    let pool = rayon::ThreadPoolBuilder::new()
        .num_threads(cfg.eval.jobs)
        .thread_name(|i| format!("rally-eval-{i}"))
        .build()
        .context("cannot start the evaluation threads")?;
    let env_cfg = cfg.env();
    let progress = progress_bar(n as u64, opts.quiet);
    let start = Instant::now();
    // An indexed parallel iterator collects in index order, so the list comes out in episode
    // order whatever the scheduling.
    let episodes: Vec<EpisodeResult> = pool.install(|| {
        (0..n)
            .into_par_iter()
            .map(|k| {
                let mut policy = make_policy(&cfg.policy);
                let mut pursuer = make_pursuer(cfg.pursuer.kind);
                let seed = cfg.seed.wrapping_add(k as u64);
                let result = run_episode(&env_cfg, policy.as_mut(), pursuer.as_mut(), seed, &mut ());
                progress.inc(1);
                result
            })
            .collect()
    });
    progress.finish_and_clear();
    Ok(EvalReport {
        policy: cfg.policy.kind.name().to_string(),
        agents: cfg.uav.count,
        episode_count: n,
        seed: cfg.seed,
        steps: cfg.episode.steps,
        config_hash: results_hash(cfg),
        wall_seconds: start.elapsed().as_secs_f64(),
        threads: pool.current_num_threads(),
        summary: summarize(&episodes),
        episodes,
    })
}

/// A progress bar on stderr, hidden when `quiet` or when stderr is not a terminal.
fn progress_bar(len: u64, quiet: bool) -> ProgressBar {
    if quiet || !std::io::stderr().is_terminal() {
        return ProgressBar::hidden();
    }
    let bar = ProgressBar::with_draw_target(Some(len), ProgressDrawTarget::stderr());
    if let Ok(style) =
        ProgressStyle::with_template("{prefix} [{bar:30}] {pos}/{len} episodes, {elapsed} (eta {eta})")
    {
        bar.set_style(style.progress_chars("=> "));
    }
    bar.set_prefix("eval");
    bar
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::runner::EvalConfig;

    fn small(jobs: usize) -> Config {
        let mut cfg = Config { seed: 11, ..Config::default() };
        cfg.episode.steps = 60;
        cfg.eval = EvalConfig { episodes: 3, jobs };
        cfg
    }

    #[test]
    fn episodes_come_back_in_seed_order_with_their_seeds() {
        let report = evaluate(&small(2), &EvalOptions { quiet: true }).unwrap();
        let seeds: Vec<u64> = report.episodes.iter().map(|e| e.seed).collect();
        assert_eq!(seeds, vec![11, 12, 13]);
        assert_eq!(report.episode_count, 3);
        assert_eq!(report.summary.len(), super::super::METRICS.len());
        assert!(report.metric("reward").is_some());
    }

    #[test]
    fn thread_count_does_not_change_the_report() {
        let a = evaluate(&small(1), &EvalOptions { quiet: true }).unwrap();
        let b = evaluate(&small(2), &EvalOptions { quiet: true }).unwrap();
        assert_eq!(serde_json::to_string(&a).unwrap(), serde_json::to_string(&b).unwrap());
    }

    #[test]
    fn zero_episodes_is_an_error_not_a_nan_report() {
        let mut cfg = small(1);
        cfg.eval.episodes = 0;
        assert!(evaluate(&cfg, &EvalOptions::default()).is_err());
    }
}
