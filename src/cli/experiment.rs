//! `rally experiment FILE`: resolve every arm of a declared sweep, run the (arm, seed) pairs not yet
//! finished in the run directory ([`crate::runner::experiment::run_experiment`]), and print the
//! report's path and a one-line summary per arm. A training sweep (`train = "rmix"`) runs
//! (arm, training run) pairs instead of (arm, seed) episodes.

use std::io::{self, Write};
use std::path::PathBuf;

use anyhow::{Context, bail};
use clap::Args;

use crate::config::Sugar;
use crate::runner::experiment::{CliLayers, ExperimentOptions, ExperimentSpec, TrainKind, run_experiment};
use crate::runner::{RunDir, Shard};

use super::LlmArgs;

/// `rally experiment`: run a declared sweep (configs/experiments/*.toml) and write its report.
#[derive(Clone, Debug, Args)]
pub struct ExperimentArgs {
    /// The experiment file, e.g. configs/experiments/agents.toml.
    #[arg(value_name = "FILE")]
    pub file: PathBuf,
    /// Run directory; a half-finished sweep there is resumed [default: runs/experiment-NAME].
    #[arg(long, value_name = "DIR")]
    pub out: Option<PathBuf>,
    /// Write into --out even when it is not empty and not a run of this command (files of the
    /// same names are overwritten).
    #[arg(long)]
    pub force: bool,
    /// Episodes per arm, overriding the file's `episodes` (not for training sweeps: their file's
    /// `train_seeds` sets the runs per arm).
    #[arg(long, value_name = "N", allow_negative_numbers = true, value_parser = super::ranged(1, crate::config::MAX_EPISODES))]
    pub episodes: Option<u64>,
    /// Base seed, overriding the file's `seed`.
    #[arg(long, value_name = "S")]
    pub seed: Option<u64>,
    /// Worker threads, 0 = one per core.
    #[arg(long, value_name = "J", default_value_t = 0)]
    pub jobs: usize,
    /// A config file layered over every arm; repeatable.
    #[arg(long = "config", value_name = "FILE")]
    pub configs: Vec<PathBuf>,
    /// Set one key in every arm, e.g. `--set episode.steps=200`; repeatable, applied last but
    /// for the LLM flags.
    #[arg(long = "set", value_name = "KEY=VALUE")]
    pub sets: Vec<String>,
    /// The LLM backend flags, applied to every arm.
    #[command(flatten)]
    pub llm: LlmArgs,
    /// No progress bar.
    #[arg(long, short)]
    pub quiet: bool,
    /// Run only shard K of N (0 <= K < N) of the (arm, seed) pairs, for batch job arrays; a
    /// final run without --shard over the same --out (or the gathered episodes/ directories)
    /// runs nothing and writes the report.
    #[arg(long, value_name = "K/N", value_parser = parse_shard)]
    pub shard: Option<Shard>,
}

fn parse_shard(s: &str) -> Result<Shard, String> {
    s.parse::<Shard>().map_err(|e| e.to_string())
}

/// Runs `rally experiment`.
pub fn run(args: ExperimentArgs) -> anyhow::Result<()> {
    let spec = ExperimentSpec::load(&args.file)?;
    if spec.train.is_some_and(|t| t != TrainKind::Mappo) && args.episodes.is_some() {
        bail!(
            "--episodes counts evaluation episodes; {} is a training sweep (its `train_seeds` sets the runs per arm)",
            args.file.display()
        );
    }
    let text = std::fs::read_to_string(&args.file)
        .with_context(|| format!("cannot read the experiment file {}", args.file.display()))?;
    let sugar: Vec<Sugar> = args.llm.sugar();
    let cli = CliLayers { files: args.configs.clone(), sets: args.sets.clone(), sugar };
    let base = args.file.parent().map(PathBuf::from).unwrap_or_default();
    let episodes = args.episodes.map(|e| e as usize);
    let arms = spec
        .resolve_arms(&base, &cli, episodes, args.seed)
        .with_context(|| format!("experiment file {}", args.file.display()))?;
    let out = args.out.unwrap_or_else(|| PathBuf::from("runs").join(format!("experiment-{}", spec.name)));
    let shard = args.shard.unwrap_or_default();
    RunDir::claim(&out, "experiment", args.force)?;
    let opts =
        ExperimentOptions { out: out.clone(), jobs: args.jobs, quiet: args.quiet, spec_text: text, shard };
    let run = run_experiment(&spec, &arms, &opts)?;
    let mut stdout = io::stdout().lock();
    let mut say = |line: String| match writeln!(stdout, "{line}") {
        Err(e) if e.kind() == io::ErrorKind::BrokenPipe => Ok(()),
        other => other,
    };
    let training = spec.train.is_some();
    let (unit, continued) = if training {
        ("training runs", format!(" ({} continued from a checkpoint)", run.continued))
    } else {
        ("episodes", String::new())
    };
    say(format!(
        "experiment {}: {} arms, {} {unit} run{continued}, {} resumed from {}",
        spec.name,
        arms.len(),
        run.ran,
        run.resumed,
        out.display()
    ))?;
    if run.others > 0 {
        let gather = if training { "ARM/train-K/ directories" } else { "episodes/" };
        say(format!(
            "shard {shard}: {} pairs of other shards are not here yet; gather every shard's {gather} into {} and run again without --shard for the report",
            run.others,
            out.display()
        ))?;
        return Ok(());
    }
    for arm in &run.report.arms {
        if let Some(m) = arm.metrics.first() {
            let ci = m
                .summary
                .ci95_half_width()
                .map_or(String::new(), |h| format!(" +- {h:.4} (95% CI half-width)"));
            say(format!(
                "  {:<16} {} = {:.4}{ci} (n = {})",
                arm.name,
                m.summary.metric,
                m.summary.mean,
                arm.seeds.len()
            ))?;
        }
    }
    for r in &run.report.references {
        say(format!(
            "  {:<16} {} = {:.2} against the published {:.2} (ratio {:.2})",
            r.arm, r.metric, r.measured.mean, r.published, r.ratio
        ))?;
    }
    if training {
        say(format!("training wall time, summed over the runs: {:.0} s", run.wall_seconds))?;
    }
    say(format!("report: {}", out.join("report.md").display()))?;
    Ok(())
}
