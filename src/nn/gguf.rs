//! GGUF models rewritten tensor by tensor: a LoRA adapter merged into its weights (`lora.rs`)
//! and, or, the block-quantised weights re-quantised to a type the CPU runs faster
//! ([`WeightType`]; measured in docs/llm.md: SmolLM2-135M's Q4_1 prefill at ~180 prompt tok/s,
//! Q8_0 at ~300, on this machine's two AVX2 cores). One pass reads every tensor of the base,
//! replaces what is asked and writes a GGUF file whose metadata (tokenizer, chat template) is the
//! base's, plus `rally.*` keys naming what was done.
//!
//! Re-quantisation dequantises each block-quantised tensor (Q4_0, Q4_1, Q8_0, the K-quants, ...)
//! to f32 and quantises it to the target; F32 and F16 tensors (the norms, a merged adapter's
//! weights) keep their bytes, as does a tensor already of the target type or one whose rows do
//! not split into the target's blocks. Going up (Q4_1 to Q8_0 or F16) keeps the base's values to
//! within the target's rounding; it adds no precision the base did not have.

use std::fs::File;
use std::io::{BufReader, Cursor};
use std::path::Path;

use candle_core::Device;
use candle_core::quantized::gguf_file::{self, Value};
use candle_core::quantized::{GgmlDType, QTensor};

use super::NnResult;
use super::lora::{LoraAdapter, bad, merge_one, rotary_permutation};

/// A tensor type the block-quantised weights of a model can be re-quantised to.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum WeightType {
    /// 8-bit blocks of 32 with one f16 scale.
    Q8_0,
    /// 4-bit blocks of 32 with one f16 scale.
    Q4_0,
    /// Half precision.
    F16,
    /// Single precision.
    F32,
}

impl WeightType {
    fn dtype(self) -> GgmlDType {
        match self {
            Self::Q8_0 => GgmlDType::Q8_0,
            Self::Q4_0 => GgmlDType::Q4_0,
            Self::F16 => GgmlDType::F16,
            Self::F32 => GgmlDType::F32,
        }
    }

    /// The lowercase name (`q8_0`), as in file names and metadata.
    pub fn name(self) -> &'static str {
        match self {
            Self::Q8_0 => "q8_0",
            Self::Q4_0 => "q4_0",
            Self::F16 => "f16",
            Self::F32 => "f32",
        }
    }
}

/// What a rewrite did.
#[derive(Clone, Debug, PartialEq)]
pub struct MergeReport {
    /// Weights replaced by `W + s B A`.
    pub merged: usize,
    /// Tensors re-quantised to the target type.
    pub requantized: usize,
    /// Tensors of the written file.
    pub tensors: usize,
    /// `s`: the caller's scale times `alpha / r` (0 without an adapter).
    pub scaling: f64,
    /// Bytes of the written file.
    pub bytes: usize,
}

/// Whether re-quantising to `to` changes a tensor of type `t` and shape `dims`: a block
/// quantisation (not a float type) other than the target, whose rows split into the target's blocks.
fn changes(t: GgmlDType, dims: &[usize], to: WeightType) -> bool {
    let (target, row) = (to.dtype(), dims.last().copied().unwrap_or(0));
    !matches!(t, GgmlDType::F32 | GgmlDType::F16 | GgmlDType::BF16)
        && t != target
        && row.is_multiple_of(target.block_size())
}

/// `q` re-quantised to `to` when it is block-quantised and its rows split into `to`'s blocks;
/// `None` when it stays as it is.
fn requantize_one(q: &QTensor, to: WeightType, name: &str, base: &Path) -> NnResult<Option<QTensor>> {
    if !changes(q.dtype(), q.shape().dims(), to) {
        return Ok(None);
    }
    let fail =
        |e: candle_core::Error| bad(base, format!("tensor {name}: re-quantising to {}: {e}", to.name()));
    let f = q.dequantize(&Device::Cpu).map_err(fail)?;
    QTensor::quantize(&f, to.dtype()).map(Some).map_err(fail)
}

/// The base GGUF `base` with `lora` (an adapter and the caller's scale) merged and the
/// block-quantised weights it leaves re-quantised to `to`, as the bytes of a GGUF file. Errors
/// name the file and the tensor.
pub fn rewrite_gguf(
    base: &Path,
    lora: Option<(&LoraAdapter, f64)>,
    to: Option<WeightType>,
) -> NnResult<(Vec<u8>, MergeReport)> {
    let file = File::open(base).map_err(|e| bad(base, e.to_string()))?;
    let mut reader = BufReader::new(file);
    let content =
        gguf_file::Content::read(&mut reader).map_err(|e| bad(base, format!("not a GGUF file: {e}")))?;
    let rotary = if lora.is_some() { rotary_permutation(&content.metadata, base)? } else { None };
    if let Some((adapter, _)) = lora {
        for name in adapter.targets() {
            if !content.tensor_infos.contains_key(name) {
                let module = &adapter.pairs[name].module;
                return Err(bad(
                    &adapter.file,
                    format!("module {module}: the base model has no tensor {name}"),
                ));
            }
        }
    }
    let scaling = lora.map_or(0.0, |(a, scale)| scale * a.scaling());
    let mut names: Vec<&String> = content.tensor_infos.keys().collect();
    names.sort();
    let mut tensors: Vec<(String, QTensor)> = Vec::with_capacity(names.len());
    let (mut merged, mut requantized) = (0, 0);
    for name in names {
        let q = content
            .tensor(&mut reader, name, &Device::Cpu)
            .map_err(|e| bad(base, format!("tensor {name}: {e}")))?;
        let pair = lora.and_then(|(a, _)| a.pairs.get(name.as_str()).map(|p| (a, p)));
        let q = match (pair, to) {
            (Some((a, p)), _) => {
                merged += 1;
                merge_one(q, p, name, rotary, scaling, &a.file)?
            }
            (None, Some(to)) => match requantize_one(&q, to, name, base)? {
                Some(r) => {
                    requantized += 1;
                    r
                }
                None => q,
            },
            (None, None) => q,
        };
        tensors.push((name.clone(), q));
    }
    // The base's own `rally.*` keys (a re-quantised copy merged with an adapter, say) give way to
    // the ones written here: a GGUF file may not hold a key twice.
    let mut meta: Vec<(String, Value)> = content
        .metadata
        .iter()
        .filter(|(k, _)| k.as_str() != "general.alignment")
        .filter(|(k, _)| !(lora.is_some() && k.starts_with("rally.lora.")))
        .filter(|(k, _)| !(to.is_some() && k.starts_with("rally.requantized.")))
        .map(|(k, v)| (k.clone(), v.clone()))
        .collect();
    if let Some((adapter, _)) = lora {
        let source = adapter
            .file
            .parent()
            .and_then(Path::file_name)
            .unwrap_or_default()
            .to_string_lossy()
            .into_owned();
        meta.push(("rally.lora.adapter".into(), Value::String(source)));
        meta.push(("rally.lora.scaling".into(), Value::F32(scaling as f32)));
        meta.push(("rally.lora.merged".into(), Value::U32(merged as u32)));
    }
    if let Some(to) = to {
        meta.push(("rally.requantized.type".into(), Value::String(to.name().into())));
        meta.push(("rally.requantized.tensors".into(), Value::U32(requantized as u32)));
    }
    meta.sort_by(|a, b| a.0.cmp(&b.0));
    let meta_refs: Vec<(&str, &Value)> = meta.iter().map(|(k, v)| (k.as_str(), v)).collect();
    let tensor_refs: Vec<(&str, &QTensor)> = tensors.iter().map(|(k, q)| (k.as_str(), q)).collect();
    let mut out = Cursor::new(Vec::new());
    gguf_file::write(&mut out, &meta_refs, &tensor_refs)
        .map_err(|e| bad(base, format!("writing the GGUF file: {e}")))?;
    let bytes = out.into_inner();
    let report = MergeReport { merged, requantized, tensors: tensors.len(), scaling, bytes: bytes.len() };
    Ok((bytes, report))
}

/// Whether re-quantising `base` to `to` would change any tensor. A file that cannot be read as
/// GGUF gives `false`: loading it then names the fault.
pub fn needs_requantizing(base: &Path, to: WeightType) -> NnResult<bool> {
    let Ok(file) = File::open(base) else { return Ok(false) };
    let Ok(content) = gguf_file::Content::read(&mut BufReader::new(file)) else { return Ok(false) };
    Ok(content.tensor_infos.values().any(|t| changes(t.ggml_dtype, t.shape.dims(), to)))
}

/// The base GGUF `base` with `adapter` merged at `scale` (1 = as trained), as the bytes of a GGUF
/// file. Errors name the file and the tensor.
pub fn merge_lora(base: &Path, adapter: &LoraAdapter, scale: f64) -> NnResult<(Vec<u8>, MergeReport)> {
    rewrite_gguf(base, Some((adapter, scale)), None)
}

/// Merges `adapter` into `base` and writes the result to `out` atomically.
pub fn write_merged(base: &Path, adapter: &LoraAdapter, scale: f64, out: &Path) -> NnResult<MergeReport> {
    let (bytes, report) = merge_lora(base, adapter, scale)?;
    crate::fsio::write_atomic(out, &bytes).map_err(|e| bad(out, e.to_string()))?;
    Ok(report)
}

/// `base` with its block-quantised weights re-quantised to `to`, written to `out` atomically.
pub fn write_requantized(base: &Path, to: WeightType, out: &Path) -> NnResult<MergeReport> {
    let (bytes, report) = rewrite_gguf(base, None, Some(to))?;
    crate::fsio::write_atomic(out, &bytes).map_err(|e| bad(out, e.to_string()))?;
    Ok(report)
}
