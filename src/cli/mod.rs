//! The command line: the clap [`Cli`], the config-layer flags every subcommand shares
//! ([`LayerArgs`]), and the dispatch to one file per subcommand (`eval.rs`, `config.rs`,
//! `replay.rs`, `experiment.rs`, `collect_gpt.rs`, `export_sft.rs`, `merge.rs`, `merge_lora.rs`,
//! `train_pursuer.rs`, `train_rmix.rs`, `train_mappo.rs`, `sitl.rs`); `resume.rs` holds the one `--resume` rule for config flags.
//!
//! Rank 9: uses `runner` and `config`; no simulation logic lives here. Flags are turned into
//! [`Layers`] before any work starts, and the work only ever sees the resolved [`Config`].

mod collect_gpt;
mod config;
mod eval;
mod experiment;
mod export_sft;
mod llm_args;
mod merge;
mod merge_lora;
mod replay;
mod resume;
mod sitl;
mod train_mappo;
mod train_pursuer;
mod train_rmix;

pub use collect_gpt::{CollectGptArgs, run as run_collect_gpt};
pub use config::{ConfigArgs, run as run_config};
pub use eval::{EvalArgs, Format, LiveAddr, run as run_eval};
pub use experiment::{ExperimentArgs, run as run_experiment};
pub use export_sft::{ExportSftArgs, run as run_export_sft};
pub use llm_args::LlmArgs;
pub use merge::{MergeArgs, run as run_merge};
pub use merge_lora::{MergeLoraArgs, run as run_merge_lora};
pub use replay::{ReplayArgs, Size, run as run_replay};
pub use sitl::{SitlArgs, run as run_sitl};
pub use train_mappo::{TrainMappoArgs, run as run_train_mappo};
pub use train_pursuer::{TrainPursuerArgs, run as run_train_pursuer};
pub use train_rmix::{TrainArgs, run as run_train};

use std::io;
use std::path::PathBuf;

use clap::{Args, Parser, Subcommand};

use crate::config::{Config, Layers, MAX_AGENTS, MAX_EPISODES, MAX_JOBS, Sugar, resolve};

/// rally: simulate and evaluate LLM-driven UAV swarms (the RALLY paper's DS-CEFC task).
#[derive(Debug, Parser)]
#[command(name = "rally", version, propagate_version = true)]
pub struct Cli {
    /// What to do.
    #[command(subcommand)]
    pub command: Command,
}

/// The subcommands.
// Parsed once per process: boxing the large `eval` arguments would buy nothing.
#[allow(clippy::large_enum_variant)]
#[derive(Debug, Subcommand)]
pub enum Command {
    /// Run episodes in parallel and print mean, std and 95% CI of every metric.
    Eval(EvalArgs),
    /// Print the resolved configuration as TOML (what a run would write as config.toml).
    Config(ConfigArgs),
    /// Read episode logs (MCAP): print the timeline and totals, re-check them, draw the episode.
    Replay(ReplayArgs),
    /// Run a declared sweep of arms on shared seeds; write results.json, report.md and figures.
    Experiment(ExperimentArgs),
    /// Run episodes with a teacher model (GPT-4o) and record every call; resumable.
    #[command(
        mut_arg("episodes", |a| a.help("Episodes to collect (eval.episodes), in [1, 1000000] [config default: 30]")),
        mut_arg("jobs", |a| a.help("Episodes collected at once (eval.jobs), 0 = one per core, in [0, 1024] [config default: 0]")),
        mut_arg("policy", |a| a.help("The LLM policy that asks the teacher (policy.kind): rally, one-stage or ditto [collect-gpt default: rally]")),
        mut_arg("backend", |a| a.help("LLM backend (llm.backend): openai (the teacher's server), local, replay or rules [collect-gpt default: openai]")),
        mut_arg("model", |a| a.help("Model name sent to the server, or the .gguf file for --llm local (llm.model) [collect-gpt default: gpt-4o]")),
        mut_arg("endpoints", |a| a.help("Server base URL up to /v1 (llm.endpoints); repeatable: agent i uses endpoint i mod count [collect-gpt default: https://api.openai.com/v1]"))
    )]
    CollectGpt(CollectGptArgs),
    /// Filter recorded calls with the Check score into a LLaMA-Factory ShareGPT dataset.
    ExportSft(ExportSftArgs),
    /// Combine the run directories of `rally eval --shard K/N` jobs into the unsharded run's results.
    Merge(MergeArgs),
    /// Write a GGUF model with a LoRA adapter (LLaMA-Factory's PEFT output) merged into it.
    MergeLora(MergeLoraArgs),
    /// Train the PPO pursuer against the swarm; metrics.csv, curve.png and a checkpoint.
    #[command(
        mut_arg("episodes", |a| a.hide(true)),
        mut_arg("jobs", |a| a.hide(true)),
        mut_arg("policy", |a| a.help("The swarm's high-level policy while the pursuer trains (policy.kind) [config default: rules]"))
    )]
    TrainPursuer(TrainPursuerArgs),
    /// Train the RMIX role network (offline buffer from episode logs, then online CTDE episodes).
    #[command(
        mut_arg("episodes", |a| a.hide(true)),
        mut_arg("jobs", |a| a.hide(true)),
        mut_arg("policy", |a| a.hide(true)),
        mut_arg("out", |a| a.help("Run directory [default: runs/train-rmix-<UTC time>]"))
    )]
    TrainRmix(TrainArgs),
    /// Train the CIHRL baseline's goal network (same trainer, goals as actions, no LLM).
    #[command(
        mut_arg("episodes", |a| a.hide(true)),
        mut_arg("jobs", |a| a.hide(true)),
        mut_arg("policy", |a| a.hide(true)),
        mut_arg("out", |a| a.help("Run directory [default: runs/train-cihrl-<UTC time>]"))
    )]
    TrainCihrl(TrainArgs),
    /// Train a MAPPO goal policy of CIHRL's kind (mappo, or cihrl-consensus with messages).
    #[command(
        mut_arg("episodes", |a| a.hide(true)),
        mut_arg("jobs", |a| a.hide(true)),
        mut_arg("policy", |a| a.hide(true))
    )]
    TrainMappo(TrainMappoArgs),
    /// Fly one episode in real time through MAVLink offboard control (PX4 SITL or real
    /// vehicles): rally's high and mid layers, the bodies out there; recorded like any episode.
    #[command(mut_arg("jobs", |a| a.hide(true)), mut_arg("episodes", |a| a.hide(true)))]
    Sitl(SitlArgs),
}

/// Runs the parsed command line.
pub fn run(cli: Cli) -> anyhow::Result<()> {
    match cli.command {
        Command::Eval(args) => eval::run(args),
        Command::Config(args) => config::run(args),
        Command::Replay(args) => replay::run(args),
        Command::Experiment(args) => experiment::run(args),
        Command::CollectGpt(args) => collect_gpt::run(args),
        Command::ExportSft(args) => export_sft::run(args),
        Command::Merge(args) => merge::run(args),
        Command::MergeLora(args) => merge_lora::run(args),
        Command::TrainPursuer(args) => train_pursuer::run(args),
        Command::TrainRmix(args) => train_rmix::run(args, crate::policy::ActionKind::Roles),
        Command::TrainCihrl(args) => train_rmix::run(args, crate::policy::ActionKind::Goals),
        Command::TrainMappo(args) => train_mappo::run(args),
        Command::Sitl(args) => sitl::run(args),
    }
}

/// `flag` was given to a command that has no use for it (the flag is hidden from its help): an
/// error naming what the command uses instead, rather than a value silently ignored.
pub(crate) fn unused_flag(command: &str, flag: &str, given: bool, instead: &str) -> anyhow::Result<()> {
    if given {
        anyhow::bail!("{flag} does not apply to `rally {command}`: {instead}; see `rally {command} --help`");
    }
    Ok(())
}

/// The flags that build the configuration, shared by every subcommand.
///
/// Layers, later wins: built-in defaults (= configs/default.toml) <- `--scenario` <- `--config`
/// files in order <- `--set` in order <- the shorthand flags (`--agents`, `--seed`, ...).
#[derive(Clone, Debug, Default, Args)]
pub struct LayerArgs {
    /// Built-in scenario name, or a path to a scenario .toml file.
    #[arg(long, value_name = "NAME")]
    pub scenario: Option<String>,
    /// A config file layered over the scenario; repeatable, later files win.
    #[arg(long = "config", value_name = "FILE")]
    pub configs: Vec<PathBuf>,
    /// Set one key, e.g. `--set episode.steps=200`; repeatable, applied after the files.
    #[arg(long = "set", value_name = "KEY=VALUE")]
    pub sets: Vec<String>,
    /// Number of UAVs (uav.count), in [1, 4096] [config default: 8].
    #[arg(long, value_name = "N", allow_negative_numbers = true, value_parser = ranged(1, MAX_AGENTS as u64))]
    pub agents: Option<u64>,
    /// Base seed (seed); episode k uses seed + k [config default: 0].
    #[arg(long, value_name = "S", allow_negative_numbers = true, value_parser = whole)]
    pub seed: Option<u64>,
    /// Number of episodes (eval.episodes), in [1, 1000000] [config default: 30].
    #[arg(long, value_name = "E", allow_negative_numbers = true, value_parser = ranged(1, MAX_EPISODES))]
    pub episodes: Option<u64>,
    /// Worker threads (eval.jobs), 0 = one per core, in [0, 1024] [config default: 0].
    #[arg(long, value_name = "J", allow_negative_numbers = true, value_parser = ranged(0, MAX_JOBS))]
    pub jobs: Option<u64>,
    /// High-level policy (policy.kind): rules, rally, one-stage, ditto, conavgpt, cihrl, mappo, cihrl-consensus [config default: rules].
    #[arg(long, value_name = "NAME")]
    pub policy: Option<String>,
}

impl LayerArgs {
    /// The config layers these flags describe.
    pub fn layers(&self) -> Layers {
        let mut sugar = Vec::new();
        let mut push = |flag: &str, key: &str, value: toml::Value| {
            sugar.push(Sugar { flag: flag.to_string(), key: key.to_string(), value });
        };
        // The value parsers keep these within i64, so the casts are exact.
        if let Some(n) = self.agents {
            push("--agents", "uav.count", toml::Value::Integer(n as i64));
        }
        if let Some(s) = self.seed {
            push("--seed", "seed", toml::Value::Integer(s as i64));
        }
        if let Some(e) = self.episodes {
            push("--episodes", "eval.episodes", toml::Value::Integer(e as i64));
        }
        if let Some(j) = self.jobs {
            push("--jobs", "eval.jobs", toml::Value::Integer(j as i64));
        }
        if let Some(p) = &self.policy {
            push("--policy", "policy.kind", toml::Value::String(p.clone()));
        }
        Layers {
            scenario: self.scenario.clone(),
            files: self.configs.clone(),
            sets: self.sets.clone(),
            sugar,
        }
    }

    /// Resolves the layers into a validated [`Config`].
    pub fn resolve(&self) -> anyhow::Result<Config> {
        Ok(resolve(&self.layers())?)
    }
}

/// Parses an integer >= 1 that fits a TOML integer.
fn positive(s: &str) -> Result<u64, String> {
    ranged(1, i64::MAX as u64)(s)
}

/// Parses a whole number in [0, 2^63 - 1] (TOML integers are signed 64-bit).
fn whole(s: &str) -> Result<u64, String> {
    ranged(0, i64::MAX as u64)(s)
}

/// A whole-number flag in `[lo, hi]`; the message names the range whatever is wrong (a negative
/// number, one past any integer type, or one outside the config's own limit).
pub(crate) fn ranged(
    lo: u64,
    hi: u64,
) -> impl Fn(&str) -> Result<u64, String> + Clone + Send + Sync + 'static {
    move |s: &str| {
        let t = s.trim();
        let digits = t.strip_prefix('-').unwrap_or(t);
        if digits.is_empty() || !digits.bytes().all(|b| b.is_ascii_digit()) {
            return Err(format!("`{s}` is not a whole number (must be in [{lo}, {hi}])"));
        }
        match t.parse::<u64>() {
            Ok(n) if (lo..=hi).contains(&n) => Ok(n),
            _ => Err(format!("must be in [{lo}, {hi}]")),
        }
    }
}

/// Turns a clap error into what `main` prints, with the exit code: help and version go to stdout
/// as clap renders them (exit 0); usage errors become one line `rally: ...` (exit 2), keeping
/// clap's tip when it has one.
pub fn clap_error_message(err: &clap::Error) -> (String, u8) {
    clap_error_message_for(err, std::env::args().skip(1))
}

/// [`clap_error_message`] for the command line `args` (without the program name): a usage error
/// points to the help of the subcommand they name.
pub fn clap_error_message_for(err: &clap::Error, args: impl IntoIterator<Item = String>) -> (String, u8) {
    use clap::error::ErrorKind;
    let rendered = err.render().to_string();
    if matches!(err.kind(), ErrorKind::DisplayHelp | ErrorKind::DisplayVersion) {
        return (rendered, 0);
    }
    if err.kind() == ErrorKind::DisplayHelpOnMissingArgumentOrSubcommand {
        // `rally` alone: the help, but as an error.
        return (rendered, 2);
    }
    let lines: Vec<&str> = rendered.lines().map(str::trim).filter(|l| !l.is_empty()).collect();
    let first = lines.first().copied().unwrap_or("invalid arguments");
    let first = first.strip_prefix("error: ").unwrap_or(first);
    // What clap lists under the first line (the missing arguments, say), up to the usage.
    let listed: Vec<&str> = lines
        .iter()
        .skip(1)
        .take_while(|l| !l.starts_with("Usage:") && !l.starts_with("tip:") && !l.starts_with("For more"))
        .copied()
        .collect();
    let tips: Vec<&str> = lines.iter().filter_map(|l| l.strip_prefix("tip: ")).collect();
    let mut msg = format!("rally: {first}");
    if !listed.is_empty() {
        msg.push(' ');
        msg.push_str(&listed.join(", "));
    }
    if !tips.is_empty() {
        msg.push_str(&format!(" ({})", tips.join("; ")));
    }
    // Point to the subcommand's own help when the command line names one.
    let known: Vec<String> = {
        use clap::CommandFactory;
        Cli::command().get_subcommands().map(|c| c.get_name().to_string()).collect()
    };
    match args.into_iter().find(|a| !a.starts_with('-')).filter(|a| known.contains(a)) {
        Some(sub) => msg.push_str(&format!("; see `rally {sub} --help`")),
        None => msg.push_str("; see `rally --help`"),
    }
    (msg, 2)
}

/// Whether `err` is, somewhere in its chain, a closed pipe (`rally eval | head`): not an error.
pub fn is_broken_pipe(err: &anyhow::Error) -> bool {
    err.chain().any(|e| e.downcast_ref::<io::Error>().is_some_and(|e| e.kind() == io::ErrorKind::BrokenPipe))
}

#[cfg(test)]
mod tests {
    use super::*;
    use clap::CommandFactory;

    #[test]
    fn cli_definition_is_consistent() {
        Cli::command().debug_assert();
    }

    #[test]
    fn sugar_flags_map_to_their_keys() {
        let cli = Cli::try_parse_from(["rally", "eval", "--agents", "11", "--seed", "7", "--set", "a.b=1"])
            .unwrap();
        let Command::Eval(args) = cli.command else { panic!("not eval") };
        let layers = args.layers.layers();
        let keys: Vec<(&str, &str)> =
            layers.sugar.iter().map(|s| (s.flag.as_str(), s.key.as_str())).collect();
        assert_eq!(keys, vec![("--agents", "uav.count"), ("--seed", "seed")]);
        assert_eq!(layers.sugar[0].value, toml::Value::Integer(11));
        assert_eq!(layers.sets, vec!["a.b=1".to_string()]);
    }

    #[test]
    fn zero_agents_is_a_one_line_usage_error() {
        let args = ["eval", "--agents", "0"];
        let err = Cli::try_parse_from(std::iter::once("rally").chain(args)).unwrap_err();
        let (msg, code) = clap_error_message_for(&err, args.map(String::from));
        assert_eq!(code, 2);
        assert!(msg.starts_with("rally: ") && !msg.contains('\n'), "{msg}");
        assert!(msg.contains("--agents") && msg.contains("in [1, 4096]"), "{msg}");
        assert!(msg.ends_with("see `rally eval --help`"), "{msg}");
    }

    #[test]
    fn counts_out_of_range_name_the_range_not_the_integer_type() {
        for (args, want) in [
            (vec!["eval", "--agents", "-3"], "--agents <N>': must be in [1, 4096]"),
            (vec!["eval", "--jobs", "-1"], "--jobs <J>': must be in [0, 1024]"),
            (vec!["eval", "--episodes", "99999999999999999999"], "must be in [1, 1000000]"),
            (vec!["eval", "--episodes", "0"], "must be in [1, 1000000]"),
            (vec!["experiment", "x.toml", "--episodes", "0"], "must be in [1, 1000000]"),
            (vec!["eval", "--agents", "ten"], "`ten` is not a whole number (must be in [1, 4096])"),
        ] {
            let err = Cli::try_parse_from(std::iter::once("rally").chain(args.iter().copied())).unwrap_err();
            let (msg, code) = clap_error_message_for(&err, args.iter().map(|a| a.to_string()));
            assert_eq!(code, 2, "{msg}");
            assert!(msg.contains(want) && !msg.contains('\n'), "{args:?}: {msg}");
        }
    }

    #[test]
    fn a_missing_argument_is_named() {
        let err = Cli::try_parse_from(["rally", "replay"]).unwrap_err();
        let (msg, _) = clap_error_message_for(&err, ["replay".to_string()]);
        assert!(msg.contains("not provided: <FILE>..."), "{msg}");
        assert!(msg.ends_with("see `rally replay --help`"), "{msg}");
    }
}
