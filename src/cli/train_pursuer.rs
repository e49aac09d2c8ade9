//! `rally train-pursuer`: train the PPO pursuer against the swarm ([`crate::runner::train_pursuer`])
//! and print what the run did: updates, steps, throughput, the last rollout's figures and the
//! checkpoint written.

use std::io::{self, Write};
use std::path::{Path, PathBuf};

use anyhow::bail;
use clap::Args;

use crate::config::resolve_traced;
use crate::runner::{RunDir, TrainOptions, default_run_dir, train_pursuer};

use super::LayerArgs;
use super::resume::{RUN_ONLY, any_config_flag, resume_config};

/// `rally train-pursuer`: PPO for the pursuer; the swarm plays `policy.kind` (rules by default).
#[derive(Clone, Debug, Args)]
pub struct TrainPursuerArgs {
    /// The config layers ([ppo] holds the hyper-parameters).
    #[command(flatten)]
    pub layers: LayerArgs,
    /// Environment steps to train for (rounded up to whole updates of ppo.envs episodes) [config: ppo.steps].
    #[arg(long, value_name = "N", value_parser = super::positive)]
    pub steps: Option<u64>,
    /// Run directory: config.toml, metrics.csv, curve.png, the checkpoint [default: runs/train-pursuer-<UTC timestamp>].
    /// With --resume DIR it may be given as that same DIR (the original command's flags).
    #[arg(long, value_name = "DIR")]
    pub out: Option<PathBuf>,
    /// Write into --out even when it is not empty and not a run of this command (files of the
    /// same names are overwritten).
    #[arg(long)]
    pub force: bool,
    /// Continue the run in DIR from its last checkpoint, with its config.toml; config flags may be
    /// repeated if they give that config (only ppo.steps, thread counts and [record] may differ);
    /// --steps may raise the budget.
    #[arg(long, value_name = "DIR")]
    pub resume: Option<PathBuf>,
    /// No progress bar and no timing line on stderr.
    #[arg(long, short)]
    pub quiet: bool,
}

/// Runs `rally train-pursuer`.
pub fn run(args: TrainPursuerArgs) -> anyhow::Result<()> {
    let l = &args.layers;
    let budget = "its budget is --steps (ppo.steps), ppo.envs episodes per update";
    super::unused_flag("train-pursuer", "--episodes", l.episodes.is_some(), budget)?;
    super::unused_flag("train-pursuer", "--jobs", l.jobs.is_some(), "its rollout threads are ppo.jobs")?;
    if let (Some(dir), Some(out)) = (&args.resume, &args.out)
        && dir != out
    {
        bail!("--out {} and --resume {} name different run directories", out.display(), dir.display());
    }
    let cfg = match &args.resume {
        Some(dir) => {
            let saved = dir.join(RunDir::CONFIG);
            if !saved.is_file() {
                bail!("{} is not a training run to resume (no {})", dir.display(), RunDir::CONFIG);
            }
            let layers = args.layers.layers();
            let fresh = if any_config_flag(&layers) { Some(resolve_traced(&layers)?) } else { None };
            // ppo.steps is the budget, which a resume may raise (so may --steps).
            let free: Vec<&str> = RUN_ONLY.iter().copied().chain(["record", "ppo.steps"]).collect();
            resume_config(dir, &saved, fresh, &free)?
        }
        None => args.layers.resolve()?,
    };
    let out = match (&args.resume, &args.out) {
        (Some(d), _) | (None, Some(d)) => d.clone(),
        (None, None) => default_run_dir(Path::new("runs"), "train-pursuer"),
    };
    RunDir::claim(&out, "train-pursuer", args.force)?;
    let opts = TrainOptions {
        steps: args.steps.map(|s| s as usize),
        out: out.clone(),
        resume: args.resume.is_some(),
        quiet: args.quiet,
    };
    let report = train_pursuer(&cfg, &opts)?;
    let mut o = io::stdout().lock();
    writeln!(
        o,
        "train-pursuer: {} updates, {} env steps, run directory {}",
        report.updates,
        report.env_steps,
        out.display()
    )?;
    if let (Some(first), Some(last)) = (report.first, report.last) {
        writeln!(
            o,
            "pursuer return {:.2} -> {:.2}, swarm time under threat {:.1} s -> {:.1} s, captures {:.2} -> {:.2} per episode",
            first.episode_return,
            last.episode_return,
            first.threat_time,
            last.threat_time,
            first.captures,
            last.captures
        )?;
    }
    writeln!(o, "checkpoint {}", report.checkpoint.display())?;
    if !args.quiet {
        let ran = report.grad_steps;
        eprintln!(
            "train-pursuer: {:.1} s wall ({:.1} s rollouts, {:.1} s updates); {:.0} env-steps/s in rollouts, {:.1} gradient steps/s",
            report.wall_seconds,
            report.rollout_seconds,
            report.update_seconds,
            report.run_env_steps as f64 / report.rollout_seconds.max(1e-9),
            ran as f64 / report.update_seconds.max(1e-9),
        );
    }
    Ok(())
}
