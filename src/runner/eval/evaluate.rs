//! Parallel evaluation: `eval.episodes` episodes of one resolved [`Config`] on a local rayon pool,
//! episode k with seed `seed + k`, each with its own policy and pursuer, gathered in episode order
//! and summarised into an [`EvalReport`].
//!
//! The report holds nothing that depends on the thread count or the clock, so two evaluations of
//! the same config give byte-identical `results.json` whatever `eval.jobs` is.
//!
//! With [`RecordOptions::dir`] ([`evaluate_with`]) every episode also writes its MCAP log
//! (byte-identical for the same config and seed, whatever the thread count); with
//! [`RecordOptions::live`] every episode is streamed to the Foxglove live view, one after another
//! on one timeline.

use std::io::IsTerminal;
use std::path::PathBuf;
use std::sync::Arc;
use std::time::Instant;

use anyhow::{Context, bail};
use indicatif::{ProgressBar, ProgressDrawTarget, ProgressStyle};
use rayon::prelude::*;

use crate::config::Config;
use crate::record::{Finisher, LiveServer, McapSink, RecordConfig, Recorder, sim_nanos};

use super::report::EvalReport;
use super::shard::Shard;
use super::stats::summarize;
use crate::runner::run::episode::EpisodeResult;
use crate::runner::run::recording::{RecordingObserver, episode_log_path, episode_meta};
use crate::runner::run::setup::RunSetup;

/// How to run an evaluation (what does not change its results).
#[derive(Clone, Copy, Debug, Default)]
pub struct EvalOptions {
    /// No progress bar. The bar is also hidden whenever stderr is not a terminal.
    pub quiet: bool,
}

/// Episode logs and the live view of an evaluation (neither changes its results).
#[derive(Clone, Debug, Default)]
pub struct RecordOptions {
    /// Write one MCAP log per episode into this directory (created if needed), named by
    /// [`crate::runner::episode_log_path`].
    pub dir: Option<PathBuf>,
    /// How the logs are written.
    pub config: RecordConfig,
    /// Stream every episode to this live view; episodes then run one after another.
    pub live: Option<Arc<LiveServer>>,
    /// Pace of the live view, in multiples of real time; 0 = as fast as the episodes run.
    pub live_speed: f64,
}

/// One episode with its log and/or live feed, as `opts` asks.
fn run_recorded(
    cfg: &Config,
    opts: &RecordOptions,
    finisher: Option<&Finisher>,
    setup: &RunSetup,
    k: usize,
) -> anyhow::Result<(EpisodeResult, Option<PathBuf>)> {
    let seed = cfg.seed.wrapping_add(k as u64);
    let file = match &opts.dir {
        Some(dir) => Some(McapSink::create(&episode_log_path(dir, k, seed), &opts.config)?),
        None => None,
    };
    // Episode k starts where the previous ones ended on the live timeline.
    let offset = sim_nanos(k * cfg.episode.steps, cfg.episode.dt);
    let feed = opts.live.as_ref().map(|s| s.feed(offset, opts.live_speed));
    let recorder = Recorder::new(opts.config.clone(), file, feed);
    let mut observer = RecordingObserver::new(recorder, episode_meta(cfg, seed));
    let result = setup.run(seed, &mut observer);
    Ok((result, observer.finish(finisher)?))
}

/// Runs `cfg.eval.episodes` episodes of `cfg` on `cfg.eval.jobs` threads (0 = rayon's default:
/// `RAYON_NUM_THREADS`, else one per core) and summarises them.
///
/// Fails only when there is nothing to run, the thread pool cannot be built, or the LLM backend
/// cannot be set up (its cache, its replay logs).
pub fn evaluate(cfg: &Config, opts: &EvalOptions) -> anyhow::Result<EvalReport> {
    evaluate_with(cfg, opts, &RecordOptions::default())
}

/// [`evaluate`], also writing episode logs and/or streaming to the live view as `rec` asks.
///
/// Fails as [`evaluate`] does, or when an episode log cannot be written (the error names the
/// file).
pub fn evaluate_with(cfg: &Config, opts: &EvalOptions, rec: &RecordOptions) -> anyhow::Result<EvalReport> {
    evaluate_shard(cfg, opts, rec, Shard::ALL)
}

/// [`evaluate_with`] for one shard of the run: only the episodes `k` that `shard` owns (see
/// [`Shard::owns`]), each with the seed and log it has in the whole run. The report lists just
/// those episodes (`episode_count` is their number); [`crate::runner::merge_reports`] puts the shards back
/// together into the whole run's report.
///
/// Fails as [`evaluate_with`] does, or when the shard owns no episode.
pub fn evaluate_shard(
    cfg: &Config,
    opts: &EvalOptions,
    rec: &RecordOptions,
    shard: Shard,
) -> anyhow::Result<EvalReport> {
    let total = cfg.eval.episodes;
    if total == 0 {
        bail!("eval.episodes is 0: nothing to evaluate");
    }
    let owned: Vec<usize> = shard.indices(total).collect();
    if owned.is_empty() {
        bail!("shard {shard} owns no episode: eval.episodes is {total}");
    }
    let n = owned.len();
    // One setup per run: LLM policies share one client (its limits) and one cache; the networks
    // and the pursuer's checkpoint are loaded once, and a bad one fails before any episode.
    let setup = RunSetup::new(cfg, cfg.eval.jobs, "eval")?;
    let finisher = match &rec.dir {
        Some(dir) => {
            std::fs::create_dir_all(dir)
                .with_context(|| format!("cannot create the log directory {}", dir.display()))?;
            Some(Finisher::start()?)
        }
        None => None,
    };
    let progress = progress_bar(n as u64, opts.quiet);
    let start = Instant::now();
    let recording = rec.dir.is_some() || rec.live.is_some();
    let one = |k: usize| -> anyhow::Result<(EpisodeResult, Option<PathBuf>)> {
        let out = if recording {
            run_recorded(cfg, rec, finisher.as_ref(), &setup, k)?
        } else {
            (setup.run(cfg.seed.wrapping_add(k as u64), &mut ()), None)
        };
        progress.inc(1);
        Ok(out)
    };
    // An indexed parallel iterator collects in index order, so the list comes out in episode
    // order whatever the scheduling. The live view shows one episode at a time.
    let ran: anyhow::Result<Vec<(EpisodeResult, Option<PathBuf>)>> = if rec.live.is_some() {
        owned.iter().copied().map(one).collect()
    } else {
        setup.pool().install(|| owned.par_iter().copied().map(one).collect())
    };
    progress.finish_and_clear();
    // Every log is durable and renamed before the report says it exists.
    if let Some(f) = finisher {
        f.wait()?;
    }
    let (episodes, logs): (Vec<EpisodeResult>, Vec<Option<PathBuf>>) = ran?.into_iter().unzip();
    Ok(EvalReport {
        policy: cfg.policy.kind.name().to_string(),
        agents: cfg.uav.count,
        episode_count: n,
        seed: cfg.seed,
        steps: cfg.episode.steps,
        config_hash: cfg.results_hash(),
        wall_seconds: start.elapsed().as_secs_f64(),
        threads: if rec.live.is_some() { 1 } else { setup.pool().current_num_threads() },
        logs: logs.into_iter().flatten().collect(),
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
    use crate::config::EvalConfig;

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
        assert_eq!(report.summary.len(), crate::runner::METRICS.len());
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
