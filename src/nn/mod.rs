//! The one module that names the tensor library (candle, CPU, f32): seeded parameter stores,
//! MLP blocks, Adam with gradient-norm clipping, and safetensors checkpoints whose loading checks
//! every tensor's name and shape; and LoRA adapters (PEFT's layout) merged into GGUF models
//! (`lora.rs`) and GGUF weights re-quantised (`gguf.rs`), so the local LLM backend runs a
//! fine-tuned student, on weights of a type this CPU runs fast.
//!
//! Rank 5: uses `rng` and `fsio`. Higher modules (`policy`, `learn`) build networks from
//! [`ParamStore`] + [`Mlp`] and train them with [`Adam`]; they use the re-exported [`Tensor`]
//! rather than naming candle, so swapping the tensor library touches this module and `learn`.
//!
//! Candle's own initialisers draw from an unseeded generator, so every parameter here is drawn
//! from the caller's seeded stream (PyTorch's default `U(-1/sqrt(fan_in), 1/sqrt(fan_in))`):
//! the same seed gives the same network bit for bit.

mod adam;
mod gguf;
mod lora;
mod mlp;
mod params;

pub use adam::{Adam, AdamConfig};
pub use gguf::{
    MergeReport, WeightType, merge_lora, needs_requantizing, rewrite_gguf, write_merged, write_requantized,
};
pub use lora::LoraAdapter;
pub use mlp::{Activation, Mlp};
pub use params::{ParamStore, checkpoint_config_path, load_tensors, save_tensors};

pub use candle_core::{D, DType, Device, Tensor, Var, backprop::GradStore};
pub use candle_nn::ops::{log_softmax, softmax_last_dim};
pub use candle_nn::{Linear, Module};

use std::path::PathBuf;

/// What can go wrong in the tensor layer.
#[derive(Debug, thiserror::Error)]
pub enum NnError {
    /// An operation of the tensor library failed (shape mismatch in a forward pass, ...).
    #[error("tensor: {0}")]
    Candle(#[from] candle_core::Error),
    /// A checkpoint could not be read or written, or does not fit the network.
    #[error("checkpoint {path}: {reason}")]
    Checkpoint {
        /// The file.
        path: PathBuf,
        /// What is wrong, naming the tensor where one is at fault.
        reason: String,
    },
    /// A LoRA adapter or the GGUF model it is merged into is unusable (the reason names the tensor).
    #[error("{path}: {reason}")]
    Model {
        /// The adapter, config or model file at fault.
        path: PathBuf,
        /// What is wrong.
        reason: String,
    },
}

/// Results of the tensor layer.
pub type NnResult<T> = Result<T, NnError>;

/// The device every network lives on (CPU; the machine this targets has no GPU).
pub fn device() -> Device {
    Device::Cpu
}

/// A `[rows, cols]` f32 tensor from row-major data.
pub fn matrix(data: &[f32], rows: usize, cols: usize) -> NnResult<Tensor> {
    Ok(Tensor::from_slice(data, (rows, cols), &Device::Cpu)?)
}

/// A `[len]` f32 tensor.
pub fn vector(data: &[f32]) -> NnResult<Tensor> {
    Ok(Tensor::from_slice(data, data.len(), &Device::Cpu)?)
}

/// The value of a one-element tensor as f64.
pub fn scalar(t: &Tensor) -> NnResult<f64> {
    Ok(t.flatten_all()?.to_dtype(DType::F64)?.to_vec1::<f64>()?.first().copied().unwrap_or(f64::NAN))
}
