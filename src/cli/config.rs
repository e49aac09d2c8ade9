//! `rally config`: print the resolved configuration as TOML, exactly what a run writes as
//! `config.toml`, so layering can be checked without running anything.

use std::io::{self, Write};

use anyhow::Context;
use clap::Args;

use super::LayerArgs;

/// `rally config`: resolve the layers and print the config.
#[derive(Clone, Debug, Args)]
pub struct ConfigArgs {
    /// The config layers.
    #[command(flatten)]
    pub layers: LayerArgs,
    /// Print only the config hash (what results.json calls `config_hash`, with eval.jobs cleared).
    #[arg(long)]
    pub hash: bool,
}

/// Runs `rally config`.
pub fn run(args: ConfigArgs) -> anyhow::Result<()> {
    let cfg = args.layers.resolve()?;
    let text = if args.hash { format!("{}\n", cfg.results_hash()) } else { cfg.to_toml_string() };
    let mut out = io::stdout().lock();
    out.write_all(text.as_bytes()).and_then(|()| out.flush()).context("cannot write to stdout")?;
    Ok(())
}
