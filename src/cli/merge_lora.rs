//! `rally merge-lora`: write a GGUF model with a LoRA adapter merged into it (PEFT's layout, as
//! LLaMA-Factory writes it), the same merge `llm.local.lora` does at load, for a llama.cpp server
//! (`python -m llama_cpp.server --model MERGED.gguf`) or to skip the merge on every run.

use std::io::{self, Write};
use std::path::PathBuf;

use anyhow::{Context, bail};
use clap::Args;

use crate::runner::{LoraAdapter, write_merged};

/// `rally merge-lora --model BASE.gguf --lora ADAPTER --out MERGED.gguf`.
#[derive(Clone, Debug, Args)]
pub struct MergeLoraArgs {
    /// The base model, a GGUF file (the one the adapter was trained on).
    #[arg(long, value_name = "FILE")]
    pub model: PathBuf,
    /// The adapter: LLaMA-Factory's output directory (adapter_model.safetensors and
    /// adapter_config.json), or that .safetensors file.
    #[arg(long, value_name = "DIR")]
    pub lora: PathBuf,
    /// The adapter's strength, in [0, 4]: 1 = as trained (llm.local.lora_scale).
    #[arg(long, value_name = "S", default_value_t = 1.0)]
    pub scale: f64,
    /// The merged GGUF file to write (atomically).
    #[arg(long, value_name = "FILE")]
    pub out: PathBuf,
}

/// Runs `rally merge-lora`.
pub fn run(args: MergeLoraArgs) -> anyhow::Result<()> {
    if !(0.0..=4.0).contains(&args.scale) {
        bail!("--scale {}: want a number in [0, 4]", args.scale);
    }
    if args.out == args.model {
        bail!("--out {}: the same file as --model (the base would be overwritten)", args.out.display());
    }
    let adapter = LoraAdapter::open(&args.lora).context("cannot read the LoRA adapter")?;
    let report = write_merged(&args.model, &adapter, args.scale, &args.out)
        .context("cannot merge the LoRA adapter")?;
    writeln!(
        io::stdout(),
        "{}: {} of {} tensors merged (r {}, alpha {}, s = {:.4}), {:.1} MB",
        args.out.display(),
        report.merged,
        report.tensors,
        adapter.rank,
        adapter.alpha,
        report.scaling,
        report.bytes as f64 / 1e6
    )?;
    Ok(())
}
