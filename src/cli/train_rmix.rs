//! `rally train-rmix` and `rally train-cihrl`: [`TrainArgs`] and `run`. The work is
//! [`crate::runner::train_q`] (and [`crate::runner::compare_mixers`] for `--compare`).

use std::path::PathBuf;

use anyhow::bail;
use clap::Args;

use crate::config::{Sugar, resolve, resolve_traced};
use crate::policy::{ActionKind, section};
use crate::runner::{
    QTrainOptions, RunDir, TrainSummary, checkpoint_path, compare_mixers, default_run_dir, thread_pool,
    train_q,
};

use super::LayerArgs;
use super::resume::{RUN_ONLY, any_config_flag, resume_config};

/// Flags of `train-rmix` / `train-cihrl`.
#[derive(Debug, Args)]
pub struct TrainArgs {
    /// The config layers ([rmix] / [cihrl] hold the trainer's keys).
    #[command(flatten)]
    pub layers: LayerArgs,
    /// Run directory [default: runs/train-NAME-<UTC time>].
    #[arg(long, value_name = "DIR")]
    pub out: Option<PathBuf>,
    /// Write into --out even when it is not empty and not a run of this command (files of the
    /// same names are overwritten).
    #[arg(long)]
    pub force: bool,
    /// Episode logs (.mcap files or directories of them, from `eval --record` or `collect-gpt`)
    /// whose recorded decisions seed the replay buffer before online training.
    #[arg(long, value_name = "LOGS", num_args = 1..)]
    pub offline: Vec<PathBuf>,
    /// Step 1 of Algorithm 1 (rmix.offline_episodes): first run N episodes whose roles are the
    /// LLM's stage-1 proposals (the [llm] backend; rules proposes by its rank rule) into the
    /// buffer, then train online [config default: 0]. train-rmix only.
    #[arg(long = "offline-episodes", value_name = "N")]
    pub offline_episodes: Option<u64>,
    /// Continue the run in --out from its last checkpoint (exactly, as if never stopped), with the
    /// config saved beside it. Config flags may be repeated if they give that config; only the
    /// budget (`t_max`), thread counts and `[record]` may differ.
    #[arg(long, requires = "out")]
    pub resume: bool,
    /// Mixer (rmix.mixer / cihrl.mixer): rmix, vdn or weighted-vdn.
    #[arg(long, value_name = "MIXER", value_parser = ["rmix", "vdn", "weighted-vdn"])]
    pub mixer: Option<String>,
    /// Train both mixers with the same config into DIR/rmix and DIR/vdn and write
    /// DIR/curves.csv and DIR/curves.png (the convergence comparison).
    #[arg(long, conflicts_with_all = ["mixer", "resume"])]
    pub compare: bool,
    /// Threads for episodes and matrix products (1 keeps the whole run on one core).
    #[arg(long, value_name = "N", default_value_t = 1, value_parser = clap::value_parser!(u16).range(1..=256))]
    pub threads: u16,
    /// No per-test lines on stderr.
    #[arg(long)]
    pub quiet: bool,
}

/// Runs `train-rmix` (`kind = Roles`) or `train-cihrl` (`kind = Goals`).
pub fn run(args: TrainArgs, kind: ActionKind) -> anyhow::Result<()> {
    let name = section(kind);
    let command = format!("train-{name}");
    let l = &args.layers;
    let budget =
        format!("the budget is {name}.t_max decision steps, tests run {name}.test_nepisode episodes");
    super::unused_flag(&command, "--episodes", l.episodes.is_some(), &budget)?;
    super::unused_flag(&command, "--jobs", l.jobs.is_some(), "its threads are --threads")?;
    let own = if kind == ActionKind::Roles {
        "the rally policy with the network's roles"
    } else {
        "the goal network"
    };
    super::unused_flag(&command, "--policy", l.policy.is_some(), &format!("it trains {own}"))?;
    let mut layers = args.layers.layers();
    let proposals = kind != ActionKind::Roles && args.offline_episodes.is_some();
    super::unused_flag(&command, "--offline-episodes", proposals, "the goal network has no role proposals")?;
    if let Some(n) = args.offline_episodes {
        let value = toml::Value::Integer(i64::try_from(n).unwrap_or(i64::MAX));
        let key = "rmix.offline_episodes".to_string();
        layers.sugar.push(Sugar { flag: "--offline-episodes".into(), key, value });
    }
    if let Some(m) = &args.mixer {
        let key = format!("{name}.mixer");
        layers.sugar.push(Sugar { flag: "--mixer".into(), key, value: toml::Value::String(m.clone()) });
    }
    let out = args
        .out
        .clone()
        .unwrap_or_else(|| default_run_dir(std::path::Path::new("runs"), &format!("train-{name}")));
    RunDir::claim(&out, &format!("train-{name}"), args.force)?;
    let cfg = if args.resume {
        // The run's config.toml; a run written before it was saved has only the config beside
        // the checkpoint (rmix.toml / cihrl.toml, then without a [checkpoint] header).
        let ckpt = checkpoint_path(&out, kind);
        if !ckpt.is_file() {
            bail!("{} has no checkpoint to resume (no {})", out.display(), ckpt.display());
        }
        let run = out.join(RunDir::CONFIG);
        let saved = if run.is_file() { run } else { ckpt.with_extension("toml") };
        let fresh = if any_config_flag(&layers) { Some(resolve_traced(&layers)?) } else { None };
        // The budget may be raised: `--resume --set rmix.t_max=60000` trains on to 60000 steps.
        let budget = format!("{name}.t_max");
        let free: Vec<&str> = RUN_ONLY.iter().copied().chain(["record", budget.as_str()]).collect();
        resume_config(&out, &saved, fresh, &free)?
    } else {
        resolve(&layers)?
    };
    if !args.resume && !args.compare && checkpoint_path(&out, kind).exists() {
        bail!("{} already holds a checkpoint: pass --resume to continue it, or another --out", out.display());
    }
    let opts = QTrainOptions {
        kind: Some(kind),
        out: out.clone(),
        offline: args.offline.clone(),
        resume: args.resume,
        verbose: !args.quiet,
    };
    let pool = thread_pool(usize::from(args.threads), "train")?;
    // Inside the pool, candle's matrix products share its threads instead of one per core.
    let runs: Vec<TrainSummary> = pool.install(|| {
        if args.compare { compare_mixers(&cfg, &opts) } else { train_q(&cfg, &opts).map(|s| vec![s]) }
    })?;
    for r in &runs {
        let best = r.rows.iter().map(|m| m.test_return).fold(f64::NEG_INFINITY, f64::max);
        println!(
            "{name} ({} mixer): test return {:.1} (untrained {:.1}, random actions {:.1}, best {:.1}); {} offline transitions ({} LLM-role episodes); {:.0} s",
            r.mixer,
            r.final_return,
            r.initial_return,
            r.random_return,
            best,
            r.offline_transitions,
            r.offline_episodes,
            r.wall_seconds
        );
    }
    if args.compare {
        println!("curves: {} and {}", out.join("curves.csv").display(), out.join("curves.png").display());
    } else {
        println!(
            "checkpoint: {} (+ .toml); metrics: {}",
            checkpoint_path(&out, kind).display(),
            out.join("metrics.csv").display()
        );
    }
    Ok(())
}
