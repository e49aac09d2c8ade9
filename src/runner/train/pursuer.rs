//! `rally train-pursuer`'s loop: PPO updates of the pursuer against the swarm, each update one
//! rollout of `ppo.envs` whole episodes run in parallel, then `ppo.epochs` minibatch passes.
//!
//! Rollouts and updates run in phases, never at once: the rollout pool (`ppo.jobs` threads) acts
//! with plain-f32 copies of the weights, and only the update runs candle (whose CPU matmul sizes
//! its own threads from `RAYON_NUM_THREADS`).
//!
//! Every draw comes from a stream named by the update index (episode seeds, sampling noise,
//! minibatch order), so a run resumed from a checkpoint continues exactly as if never stopped.
//! The run directory holds `config.toml`, `metrics.csv` (one row per update), `curve.png`, and the
//! checkpoint `pursuer.safetensors` + `pursuer.toml` + `adam.safetensors` + `progress.json`
//! (written last: the commit point of a checkpoint).

use std::io::IsTerminal;
use std::path::{Path, PathBuf};
use std::sync::Arc;
use std::time::Instant;

use anyhow::{Context, bail};
use indicatif::{ProgressBar, ProgressDrawTarget, ProgressStyle};
use serde::{Deserialize, Serialize};

use crate::config::Config;
use crate::fsio::write_atomic;
use crate::learn::{PpoTrainer, UpdateStats, explained_variance};
use crate::policy::PursuerCheckpointHeader;
use crate::record::{Curve, plot_curves};
use crate::rng::{Stream, substream};

use super::rollout::collect_rollout;
use crate::runner::run::setup::RunSetup;

/// The checkpoint's file name in the run directory.
pub const PURSUER_CHECKPOINT: &str = "pursuer.safetensors";

/// The header of `metrics.csv`.
pub const METRICS_HEADER: &str = "update,env_steps,episode_return,threat_time,captures,policy_loss,value_loss,\
entropy,approx_kl,clip_frac,explained_variance,grad_norm,action_std";

/// How to run a training (what does not change its result, plus the step budget).
#[derive(Clone, Debug, Default)]
pub struct TrainOptions {
    /// Environment steps to train for; `None` = `ppo.steps`.
    pub steps: Option<usize>,
    /// The run directory.
    pub out: PathBuf,
    /// Continue the checkpoint in `out` instead of starting afresh.
    pub resume: bool,
    /// No progress bar.
    pub quiet: bool,
}

/// What a training did.
#[derive(Clone, Debug, Default)]
pub struct TrainReport {
    /// Updates done in total (including those before a resume).
    pub updates: usize,
    /// Environment steps done in total.
    pub env_steps: usize,
    /// The last update's metrics row.
    pub last: Option<MetricsRow>,
    /// The first update's metrics row of this run (the untrained policy on a fresh run).
    pub first: Option<MetricsRow>,
    /// Wall time of this run, in s.
    pub wall_seconds: f64,
    /// Of which collecting rollouts, in s.
    pub rollout_seconds: f64,
    /// Of which PPO updates, in s.
    pub update_seconds: f64,
    /// Gradient steps taken in this run.
    pub grad_steps: usize,
    /// Environment steps run in this run (excluding those before a resume).
    pub run_env_steps: usize,
    /// The final checkpoint.
    pub checkpoint: PathBuf,
}

/// One row of `metrics.csv`.
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct MetricsRow {
    /// Update number, from 1.
    pub update: usize,
    /// Environment steps after this update's rollout.
    pub env_steps: usize,
    /// Mean undiscounted pursuer return of the rollout's episodes.
    pub episode_return: f64,
    /// Mean time under threat of the swarm per episode (agent-seconds within 2 m), in s.
    pub threat_time: f64,
    /// Mean UAV-pursuer contacts per episode.
    pub captures: f64,
    /// The update's statistics.
    pub stats: UpdateStats,
    /// Explained variance of the rollout's values.
    pub explained_variance: f64,
    /// Mean action standard deviation after the update.
    pub action_std: f64,
}

impl MetricsRow {
    fn csv(&self) -> String {
        let s = &self.stats;
        format!(
            "{},{},{},{},{},{},{},{},{},{},{},{},{}",
            self.update,
            self.env_steps,
            self.episode_return,
            self.threat_time,
            self.captures,
            s.policy_loss,
            s.value_loss,
            s.entropy,
            s.approx_kl,
            s.clip_frac,
            self.explained_variance,
            s.grad_norm,
            self.action_std
        )
    }
}

#[derive(Debug, Serialize, Deserialize)]
struct Progress {
    updates: usize,
    env_steps: usize,
}

/// Trains the pursuer as `cfg` says, into `opts.out` (created if needed).
pub fn train_pursuer(cfg: &Config, opts: &TrainOptions) -> anyhow::Result<TrainReport> {
    let p = &cfg.ppo;
    let steps = opts.steps.unwrap_or(p.steps);
    let per_update = p.envs * cfg.episode.steps;
    if per_update == 0 || steps == 0 {
        bail!("nothing to train: --steps {steps}, ppo.envs {} x episode.steps {}", p.envs, cfg.episode.steps);
    }
    let total_updates = steps.div_ceil(per_update);
    let dir = &opts.out;
    std::fs::create_dir_all(dir)
        .with_context(|| format!("cannot create the run directory {}", dir.display()))?;
    let mut run_cfg = cfg.clone();
    run_cfg.ppo.steps = steps;
    let config_text = run_cfg.to_toml_string();
    write_atomic(&dir.join("config.toml"), config_text.as_bytes())
        .with_context(|| format!("cannot write {}", dir.join("config.toml").display()))?;

    let mut trainer = PpoTrainer::new(p, substream(cfg.seed, Stream::Learn, 0))?;
    let mut rows: Vec<String> = Vec::new();
    let mut done = 0usize;
    let ckpt = dir.join(PURSUER_CHECKPOINT);
    if opts.resume {
        let progress: Progress = serde_json::from_slice(
            &std::fs::read(dir.join("progress.json"))
                .with_context(|| format!("{} has no checkpoint to resume (progress.json)", dir.display()))?,
        )
        .with_context(|| {
            format!("{} is not a training progress file", dir.join("progress.json").display())
        })?;
        trainer.net.load(&ckpt)?;
        trainer.adam.load(&dir.join("adam.safetensors"))?;
        done = progress.updates;
        let csv = std::fs::read_to_string(dir.join("metrics.csv"))
            .with_context(|| format!("cannot read {}", dir.join("metrics.csv").display()))?;
        rows = csv.lines().skip(1).take(done).map(str::to_string).collect();
    }

    // The pursuer is the network being trained, so the setup's pursuer factory goes unused; a
    // `pursuer.checkpoint` that does not load is still an error, as in every command.
    let setup = RunSetup::new(cfg, p.jobs, "ppo")?;
    let bar = progress_bar((total_updates * per_update) as u64, (done * per_update) as u64, opts.quiet);
    let start = Instant::now();
    let mut report = TrainReport { checkpoint: ckpt.clone(), ..TrainReport::default() };
    for u in done..total_updates {
        let policy = Arc::new(trainer.net.dense()?);
        let episodes: Vec<_> = (0..p.envs)
            .map(|k| {
                let j = (u * p.envs + k) as u64;
                (
                    cfg.seed.wrapping_add(p.seed_offset).wrapping_add(j),
                    substream(cfg.seed, Stream::Learn, 1 + j),
                )
            })
            .collect();
        let t0 = Instant::now();
        let (gamma, lambda) = (p.gamma as f32, p.gae_lambda as f32);
        let mut rollout = collect_rollout(
            setup.pool(),
            setup.env(),
            setup.policies(),
            &policy,
            &p.reward,
            gamma,
            lambda,
            &episodes,
        );
        let t1 = Instant::now();
        let ev = explained_variance(&rollout.values, &rollout.returns);
        rollout.normalise_advantages();
        let mut rng = substream(cfg.seed, Stream::Learn, (1u64 << 40) | u as u64);
        let stats = trainer.update(&rollout, &mut rng)?;
        report.rollout_seconds += (t1 - t0).as_secs_f64();
        report.update_seconds += t1.elapsed().as_secs_f64();
        report.grad_steps += stats.grad_steps;
        report.run_env_steps += rollout.len();
        let mean = |v: &mut dyn Iterator<Item = f64>| {
            let v: Vec<f64> = v.collect();
            v.iter().sum::<f64>() / v.len().max(1) as f64
        };
        let log_std = trainer.net.log_std().to_vec1::<f32>()?;
        let row = MetricsRow {
            update: u + 1,
            env_steps: (u + 1) * per_update,
            episode_return: mean(&mut rollout.episode_returns.iter().copied()),
            threat_time: mean(&mut rollout.threat_time.iter().copied()),
            captures: mean(&mut rollout.contacts.iter().map(|&c| c as f64)),
            stats,
            explained_variance: ev,
            action_std: mean(&mut log_std.iter().map(|&l| (l as f64).exp())),
        };
        rows.push(row.csv());
        report.first.get_or_insert(row);
        report.last = Some(row);
        bar.set_position(((u + 1) * per_update) as u64);
        bar.set_message(format!("return {:.1}, threat {:.1} s", row.episode_return, row.threat_time));
        if (u + 1) % p.checkpoint_every.max(1) == 0 || u + 1 == total_updates {
            save_checkpoint(dir, &trainer, &config_text, &rows, u + 1, per_update)?;
        }
    }
    bar.finish_and_clear();
    report.updates = total_updates.max(done);
    report.env_steps = report.updates * per_update;
    report.wall_seconds = start.elapsed().as_secs_f64();
    draw_curve(dir, &rows)?;
    Ok(report)
}

fn save_checkpoint(
    dir: &Path,
    trainer: &PpoTrainer,
    config_text: &str,
    rows: &[String],
    updates: usize,
    per_update: usize,
) -> anyhow::Result<()> {
    // One set: a write that fails (a full disk) leaves the previous checkpoint whole.
    crate::fsio::write_set(dir, "progress.json", |stage| {
        save_files(stage, trainer, config_text, rows, updates, per_update)
    })
    .with_context(|| format!("cannot save the checkpoint in {}", dir.display()))
}

/// What [`save_checkpoint`] writes, into `dir`.
fn save_files(
    dir: &Path,
    trainer: &PpoTrainer,
    config_text: &str,
    rows: &[String],
    updates: usize,
    per_update: usize,
) -> anyhow::Result<()> {
    let ckpt = dir.join(PURSUER_CHECKPOINT);
    trainer.net.save(&ckpt)?;
    let beside = crate::nn::checkpoint_config_path(&ckpt);
    let header = PursuerCheckpointHeader { net: trainer.net.config().clone() };
    let text = format!("{config_text}\n{}", header.to_toml());
    write_atomic(&beside, text.as_bytes()).with_context(|| format!("cannot write {}", beside.display()))?;
    trainer.adam.save(&dir.join("adam.safetensors"))?;
    let mut csv = String::from(METRICS_HEADER);
    csv.push('\n');
    for r in rows {
        csv.push_str(r);
        csv.push('\n');
    }
    write_atomic(&dir.join("metrics.csv"), csv.as_bytes()).context("cannot write metrics.csv")?;
    let progress = serde_json::to_vec_pretty(&Progress { updates, env_steps: updates * per_update })?;
    write_atomic(&dir.join("progress.json"), &progress).context("cannot write progress.json")?;
    Ok(())
}

/// `curve.png`: pursuer return, time under threat and captures per episode against env steps.
fn draw_curve(dir: &Path, rows: &[String]) -> anyhow::Result<()> {
    let cols: Vec<Vec<f64>> =
        rows.iter().map(|r| r.split(',').map(|x| x.parse().unwrap_or(f64::NAN)).collect()).collect();
    let col = |k: usize| cols.iter().map(|c| c.get(k).copied().unwrap_or(f64::NAN)).collect::<Vec<_>>();
    if cols.is_empty() {
        return Ok(());
    }
    let xs = col(1);
    let panel = |title: &str, k: usize| {
        let points = xs.iter().copied().zip(col(k)).collect();
        (format!("PPO pursuer: {title}"), title.to_string(), vec![Curve { name: String::new(), points }])
    };
    let panels = [
        panel("pursuer return", 2),
        panel("time under threat (s)", 3),
        panel("captures / episode", 4),
        panel("explained variance", 10),
    ];
    plot_curves(&dir.join("curve.png"), "env steps", &panels, (900, 900))?;
    Ok(())
}

fn progress_bar(len: u64, pos: u64, quiet: bool) -> ProgressBar {
    if quiet || !std::io::stderr().is_terminal() {
        return ProgressBar::hidden();
    }
    let bar = ProgressBar::with_draw_target(Some(len), ProgressDrawTarget::stderr());
    if let Ok(style) =
        ProgressStyle::with_template("train [{bar:30}] {pos}/{len} steps, {elapsed} (eta {eta}) {msg}")
    {
        bar.set_style(style.progress_chars("=> "));
    }
    bar.set_position(pos);
    bar
}
