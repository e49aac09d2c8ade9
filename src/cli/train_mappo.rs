//! `rally train-mappo`: train a MAPPO goal policy of CIHRL's kind (`--method mappo` or
//! `cihrl-consensus`, [`crate::runner::train_mappo`]) and print what the run did: the test
//! return against random goals and the untrained network, and the checkpoint written.

use std::path::PathBuf;

use anyhow::bail;
use clap::Args;

use crate::config::{Sugar, resolve, resolve_traced};
use crate::runner::{MappoOptions, RunDir, default_run_dir, mappo_checkpoint, train_mappo};

use super::LayerArgs;
use super::resume::{RUN_ONLY, any_config_flag, resume_config};

/// Flags of `train-mappo`.
#[derive(Debug, Args)]
pub struct TrainMappoArgs {
    /// The config layers ([mappo] holds the trainer's keys; `--scenario cihrl` is CIHRL's setting).
    #[command(flatten)]
    pub layers: LayerArgs,
    /// The policy to train (mappo.method): mappo (plain) or cihrl-consensus (with consensus messages).
    #[arg(long, value_name = "METHOD", value_parser = ["mappo", "cihrl-consensus"])]
    pub method: Option<String>,
    /// Updates to train for, mappo.episodes_per_update episodes each [config: mappo.updates].
    #[arg(long, value_name = "N", value_parser = super::positive)]
    pub updates: Option<u64>,
    /// Run directory [default: runs/train-mappo-<UTC time>].
    #[arg(long, value_name = "DIR")]
    pub out: Option<PathBuf>,
    /// Write into --out even when it is not empty and not a run of this command.
    #[arg(long)]
    pub force: bool,
    /// Continue the run in --out from its last checkpoint (exactly, as if never stopped), with the
    /// config saved beside it; only the budget (mappo.updates, --updates), thread counts and
    /// [record] may differ.
    #[arg(long, requires = "out")]
    pub resume: bool,
    /// No per-test lines on stderr.
    #[arg(long)]
    pub quiet: bool,
}

/// Runs `rally train-mappo`.
pub fn run(args: TrainMappoArgs) -> anyhow::Result<()> {
    let l = &args.layers;
    let budget = "its budget is --updates (mappo.updates) of mappo.episodes_per_update episodes";
    super::unused_flag("train-mappo", "--episodes", l.episodes.is_some(), budget)?;
    super::unused_flag("train-mappo", "--jobs", l.jobs.is_some(), "its rollout threads are mappo.jobs")?;
    super::unused_flag(
        "train-mappo",
        "--policy",
        l.policy.is_some(),
        "it trains the goal policy --method names",
    )?;
    let mut layers = args.layers.layers();
    if let Some(m) = &args.method {
        let value = toml::Value::String(m.clone());
        layers.sugar.push(Sugar { flag: "--method".into(), key: "mappo.method".into(), value });
    }
    let out =
        args.out.clone().unwrap_or_else(|| default_run_dir(std::path::Path::new("runs"), "train-mappo"));
    // Resolved before the directory is claimed (which creates it): a bad flag leaves nothing.
    let cfg = if args.resume {
        let saved = out.join(RunDir::CONFIG);
        if !out.join("train_state.json").is_file() || !saved.is_file() {
            bail!("{} has no checkpoint to resume (no train_state.json)", out.display());
        }
        let fresh = if any_config_flag(&layers) { Some(resolve_traced(&layers)?) } else { None };
        let free: Vec<&str> =
            RUN_ONLY.iter().copied().chain(["record", "mappo.updates", "mappo.jobs"]).collect();
        resume_config(&out, &saved, fresh, &free)?
    } else {
        resolve(&layers)?
    };
    RunDir::claim(&out, "train-mappo", args.force)?;
    let ckpt = mappo_checkpoint(&out, cfg.mappo.method);
    if !args.resume && ckpt.exists() {
        bail!("{} already holds a checkpoint: pass --resume to continue it, or another --out", out.display());
    }
    let opts = MappoOptions {
        updates: args.updates.map(|u| u as usize),
        out: out.clone(),
        resume: args.resume,
        verbose: !args.quiet,
    };
    let s = train_mappo(&cfg, &opts)?;
    let best =
        s.rows.iter().map(|r| r.test_return).filter(|x| x.is_finite()).fold(f64::NEG_INFINITY, f64::max);
    println!(
        "{}: test return {:.1} (untrained {:.1}, random goals {:.1}, best {:.1}); {} updates, {} episodes; {:.0} s",
        s.method,
        s.final_return,
        s.initial_return,
        s.random_return,
        best,
        s.rows.len(),
        s.rows.last().map_or(0, |r| r.episodes),
        s.wall_seconds
    );
    println!("checkpoint: {} (+ .toml); metrics: {}", ckpt.display(), out.join("metrics.csv").display());
    Ok(())
}
