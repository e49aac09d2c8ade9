//! `rally export-sft`: turn collected episode logs into a LLaMA-Factory LoRA dataset
//! ([`crate::runner::export_sft`]): every recorded call scored with the paper's Check (`[sft]`),
//! the kept ones written as ShareGPT JSON with a `dataset_info.json` entry, a side JSONL of every
//! candidate and a summary of what was kept and dropped.

use std::io::{self, Write};
use std::path::PathBuf;

use anyhow::Context;
use clap::Args;

use crate::config::{Layers, resolve};
use crate::runner::{RunDir, check_dataset_name, export_sft, write_dataset};

/// `rally export-sft DIR... --out DATA`.
#[derive(Clone, Debug, Args)]
pub struct ExportSftArgs {
    /// Collection directories (their episodes/), directories of episode logs, or .mcap files.
    #[arg(value_name = "DIR", required = true)]
    pub inputs: Vec<PathBuf>,
    /// Output directory (e.g. LLaMA-Factory's data/; an existing dataset_info.json gets the entry added).
    #[arg(long, value_name = "DATA")]
    pub out: PathBuf,
    /// Write into --out even when it is not empty and not a run of this command, and replace an
    /// earlier dataset of the same name that differs (without it, that is refused).
    #[arg(long)]
    pub force: bool,
    /// Dataset name: NAME.json, its dataset_info.json key, NAME.samples.jsonl, NAME.summary.json.
    #[arg(long, value_name = "NAME", default_value = "rally_sft")]
    pub name: String,
    /// A config file whose [sft] section sets the Check; repeatable.
    #[arg(long = "config", value_name = "FILE")]
    pub configs: Vec<PathBuf>,
    /// Set one key, e.g. `--set sft.tokens_min=150`; repeatable.
    #[arg(long = "set", value_name = "KEY=VALUE")]
    pub sets: Vec<String>,
    /// Only the summary on stdout: no lines about skipped logs on stderr.
    #[arg(long, short)]
    pub quiet: bool,
}

/// Runs `rally export-sft`.
pub fn run(args: ExportSftArgs) -> anyhow::Result<()> {
    check_dataset_name(&args.name)?;
    let cfg = resolve(&Layers { files: args.configs.clone(), sets: args.sets.clone(), ..Layers::default() })?;
    let export = export_sft(&args.inputs, &cfg.sft)?;
    if !args.quiet {
        for line in &export.skipped {
            let _ = writeln!(io::stderr(), "export-sft: {line}");
        }
    }
    RunDir::claim(&args.out, "export-sft", args.force)?;
    let files = write_dataset(&export.dataset, &args.out, &args.name, args.force)?;
    let mut text = export.dataset.render();
    text.push_str(&format!(
        "wrote {}\n",
        files.iter().map(|f| f.display().to_string()).collect::<Vec<_>>().join(", ")
    ));
    let mut out = io::stdout().lock();
    out.write_all(text.as_bytes()).and_then(|()| out.flush()).context("cannot write to stdout")?;
    Ok(())
}
