//! `rally collect-gpt`: gather teacher-model experience into episode logs
//! ([`crate::runner::collect`]): the two-stage `rally` consensus with every call recorded, several
//! episodes at once within the client's limits, a progress line with episodes, calls, tokens and
//! spend per minute, and `--resume` after Ctrl-C, SIGTERM or SIGKILL.
//!
//! Ctrl-C or SIGTERM stops gracefully (the calls in flight finish, the logs are closed, and the
//! error line says how to resume); a second one quits at once (exit 130).

use std::io::{self, Write};
use std::path::PathBuf;
use std::sync::Arc;
use std::sync::atomic::AtomicBool;
use std::time::Duration;

use anyhow::{Context, bail};
use clap::Args;
use signal_hook::consts::{SIGINT, SIGTERM};

use crate::config::{Layers, resolve, resolve_traced};
use crate::runner::{CollectOptions, RunDir, collect};

use super::resume::{RUN_ONLY, any_config_flag, resume_config};
use super::{LayerArgs, LlmArgs};

/// What collect-gpt sets unless a later layer (`--set`, a flag) says otherwise: the paper's
/// teacher through the two-stage consensus with its own role proposals as the roles flown (the
/// offline collection of Algorithm 1, so the logs seed `train-rmix --offline`), one few-shot
/// example, room for 200-400 tokens; with `--llm rules`, the offline teacher's reasoning.
const COLLECT_DEFAULTS: &[&str] = &[
    "policy.kind=\"rally\"",
    "policy.roles_from=\"llm\"",
    "llm.backend=\"openai\"",
    "llm.model=\"gpt-4o\"",
    "llm.endpoints=[\"https://api.openai.com/v1\"]",
    "llm.few_shot=1",
    "llm.max_tokens=512",
    "llm.rules_reasoning=true",
];

/// `rally collect-gpt`: run episodes with a teacher model and record every call.
#[derive(Clone, Debug, Args)]
pub struct CollectGptArgs {
    /// The config layers (`--episodes N` sets how many episodes to collect).
    #[command(flatten)]
    pub layers: LayerArgs,
    /// The LLM flags (`--model`, `--endpoint`, ...).
    #[command(flatten)]
    pub llm: LlmArgs,
    /// Collection directory: config.toml, episodes/ (one MCAP log per episode), collect.json.
    #[arg(long, value_name = "DIR")]
    pub out: PathBuf,
    /// Write into --out even when it is not empty and not a run of this command (files of the
    /// same names are overwritten).
    #[arg(long)]
    pub force: bool,
    /// Continue the collection in DIR with its config.toml: finished episodes (by seed) are
    /// skipped, unfinished ones run again. Config flags may be repeated if they give the same
    /// config (thread counts and prices may differ); other ones are refused, naming the key.
    #[arg(long)]
    pub resume: bool,
    /// Few-shot examples per call (llm.few_shot), from prompts/few_shot.md [default: 1].
    #[arg(long, value_name = "N", value_parser = clap::value_parser!(u8).range(0..=8))]
    pub few_shot: Option<u8>,
    /// Seconds between progress lines on stderr.
    #[arg(long, value_name = "S", default_value_t = 10.0, value_parser = positive_secs)]
    pub progress: f64,
    /// No progress lines.
    #[arg(long, short)]
    pub quiet: bool,
}

fn positive_secs(s: &str) -> Result<f64, String> {
    match s.trim().parse::<f64>() {
        Ok(v) if v.is_finite() && v > 0.0 => Ok(v),
        _ => Err(format!("`{s}` is not a number of seconds > 0")),
    }
}

/// The layers of a fresh collection: collect-gpt's defaults sit between the config files and
/// `--set`, so both `--set` and the flags override them.
fn fresh_layers(args: &CollectGptArgs) -> Layers {
    let mut layers = args.layers.layers();
    let mut sets: Vec<String> = COLLECT_DEFAULTS.iter().map(|s| s.to_string()).collect();
    sets.append(&mut layers.sets);
    layers.sets = sets;
    layers.sugar.extend(args.llm.sugar());
    if let Some(n) = args.few_shot {
        layers.sugar.push(crate::config::Sugar {
            flag: "--few-shot".into(),
            key: "llm.few_shot".into(),
            value: toml::Value::Integer(i64::from(n)),
        });
    }
    layers
}

/// Before the first episode: an OpenAI-compatible endpoint that cannot answer (no key for a
/// remote one, nothing listening) would make every call fail, so it is an error here.
fn check_backend(cfg: &crate::config::Config) -> anyhow::Result<()> {
    if cfg.llm.backend == crate::llm::BackendKind::Openai {
        crate::llm::preflight(&cfg.llm).map_err(|e| anyhow::anyhow!("collect-gpt: {e}"))?;
    }
    Ok(())
}

/// Runs `rally collect-gpt`.
pub fn run(args: CollectGptArgs) -> anyhow::Result<()> {
    let dir = RunDir::claim(&args.out, "collect-gpt", args.force)?;
    let saved = dir.path().join(RunDir::CONFIG);
    let cfg = if args.resume {
        if !saved.is_file() {
            bail!("{} is not a collection to resume (no {})", dir.path().display(), RunDir::CONFIG);
        }
        let given =
            any_config_flag(&args.layers.layers()) || !args.llm.sugar().is_empty() || args.few_shot.is_some();
        let fresh = if given { Some(resolve_traced(&fresh_layers(&args))?) } else { None };
        let cfg = resume_config(dir.path(), &saved, fresh, RUN_ONLY)?;
        check_backend(&cfg)?;
        cfg
    } else {
        let cfg = resolve(&fresh_layers(&args))?;
        if saved.exists() {
            bail!("{} already holds a collection; pass --resume to continue it", dir.path().display());
        }
        check_backend(&cfg)?;
        // The config goes first, so even a run killed at once can be resumed.
        dir.write_config(&cfg)?;
        cfg
    };
    if !cfg.policy.kind.uses_llm() {
        bail!(
            "collect-gpt needs an LLM policy (policy.kind = rally, one-stage or ditto), not {}",
            cfg.policy.kind.name()
        );
    }
    let stop = Arc::new(AtomicBool::new(false));
    for sig in [SIGINT, SIGTERM] {
        // Registered first: a second signal (the flag already set) exits at once.
        signal_hook::flag::register_conditional_shutdown(sig, 130, Arc::clone(&stop))
            .and_then(|_| signal_hook::flag::register(sig, Arc::clone(&stop)))
            .context("cannot install the Ctrl-C / SIGTERM handler")?;
    }
    let opts = CollectOptions {
        dir: dir.path().to_path_buf(),
        resume: args.resume,
        progress_every: (!args.quiet).then(|| Duration::from_secs_f64(args.progress)),
        stop,
    };
    let report = collect(&cfg, &opts)?;
    let total = report.already_finished.len() + report.finished.len();
    if let Some(error) = &report.gave_up {
        bail!(
            "collect-gpt stopped: {} calls in a row got no answer (collect.max_consecutive_failures), the last: {error}; {total} of {} episodes finished in {}; fix the endpoint, then resume with: rally collect-gpt --resume --out {}",
            cfg.collect.max_consecutive_failures,
            report.episodes,
            dir.path().display(),
            dir.path().display()
        );
    }
    if report.interrupted {
        bail!(
            "collect-gpt interrupted: {total} of {} episodes finished in {} (unfinished ones are re-run); resume with: rally collect-gpt --resume --out {}",
            report.episodes,
            dir.path().display(),
            dir.path().display()
        );
    }
    let c = &report.calls;
    let line = format!(
        "collect-gpt: {total} episodes in {} ({} new, {} already there) | {} calls ({} to the network, {} failed) | {} prompt + {} completion tokens | ${:.2} | {:.1} s\n",
        dir.path().display(),
        report.finished.len(),
        report.already_finished.len(),
        c.calls,
        c.network_calls,
        c.failed_calls,
        c.prompt_tokens,
        c.completion_tokens,
        c.spend_usd,
        report.wall_seconds,
    );
    let mut out = io::stdout().lock();
    out.write_all(line.as_bytes()).and_then(|()| out.flush()).context("cannot write to stdout")?;
    Ok(())
}
