//! `rally merge DIR...`: combine the run directories of the shards of one evaluation
//! (`rally eval --shard K/N`) into one run directory whose `results.json` is byte-identical to
//! the unsharded run's, so a sweep can run as a Slurm job array (or any batch scheduler) and be
//! summarised afterwards.

use std::fs;
use std::io::{self, Write};
use std::path::{Path, PathBuf};

use anyhow::{Context, bail};
use clap::Args;

use crate::config::Config;
use crate::runner::{EvalReport, RunDir, RunIdentity, merge_reports, to_json};

use super::Format;
use super::eval::render_table;

/// `rally merge`: combine shard run directories into one.
#[derive(Clone, Debug, Args)]
pub struct MergeArgs {
    /// The shards' run directories (each with results.json and config.toml), in any order.
    #[arg(value_name = "DIR", required = true)]
    pub dirs: Vec<PathBuf>,
    /// Run directory for the merged results.json and config.toml.
    #[arg(long, value_name = "DIR")]
    pub out: PathBuf,
    /// Write into --out even when it is not empty and not a run of this command (files of the
    /// same names are overwritten).
    #[arg(long)]
    pub force: bool,
    /// Output on stdout.
    #[arg(long, value_enum, default_value_t = Format::Table)]
    pub format: Format,
}

/// One shard's run directory, read back.
struct ShardDir {
    config_text: String,
    config: Config,
    report: EvalReport,
}

fn read_shard(dir: &Path) -> anyhow::Result<ShardDir> {
    let cfg_path = dir.join(RunDir::CONFIG);
    let config_text =
        fs::read_to_string(&cfg_path).with_context(|| format!("cannot read {}", cfg_path.display()))?;
    let config: Config = toml::from_str(&config_text)
        .map_err(|e| anyhow::anyhow!("{} is not a rally config: {}", cfg_path.display(), e.message()))?;
    let res_path = dir.join(RunDir::RESULTS);
    let bytes = fs::read(&res_path).with_context(|| format!("cannot read {}", res_path.display()))?;
    let report: EvalReport = serde_json::from_slice(&bytes)
        .with_context(|| format!("{} is not a rally eval results file", res_path.display()))?;
    Ok(ShardDir { config_text, config, report })
}

/// Runs `rally merge`.
pub fn run(args: MergeArgs) -> anyhow::Result<()> {
    let shards: Vec<ShardDir> = args.dirs.iter().map(|d| read_shard(d)).collect::<anyhow::Result<_>>()?;
    let first = &shards[0];
    let hash = first.config.results_hash();
    for (s, dir) in shards.iter().zip(&args.dirs) {
        let h = s.config.results_hash();
        if h != hash {
            bail!(
                "{} ran another configuration than {} (config hash {h} vs {hash})",
                dir.display(),
                args.dirs[0].display()
            );
        }
        if s.report.config_hash != h {
            bail!("{}: results.json does not belong to its config.toml", dir.display());
        }
    }
    let total = first.config.eval.episodes;
    let reports: Vec<EvalReport> = shards.iter().map(|s| s.report.clone()).collect();
    let merged = merge_reports(&reports, total).context("cannot merge the shards")?;
    // A merged run is an eval run (its results.json is what one eval would write).
    let dir = RunDir::claim(&args.out, "eval", args.force)?;
    let seeds = merged.episodes.iter().map(|e| e.seed).collect();
    RunIdentity { config_hash: merged.config_hash.clone(), seeds }.may_write_into(dir.path(), args.force)?;
    dir.write(RunDir::CONFIG, first.config_text.as_bytes())?;
    let json = to_json(&merged)?;
    dir.write(RunDir::RESULTS, json.as_bytes())?;
    let text = match args.format {
        Format::Json => json,
        Format::Table => render_table(&merged, dir.path(), first.config.dynamics.kind),
    };
    let mut out = io::stdout().lock();
    out.write_all(text.as_bytes()).and_then(|()| out.flush()).context("cannot write to stdout")?;
    Ok(())
}
