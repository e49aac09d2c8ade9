//! LoRA adapters merged into a GGUF model, so llama.cpp (the `local` backend, or a llama.cpp
//! server given the merged file) runs a fine-tuned student without any Python at run time.
//!
//! The adapter is PEFT's layout, as LLaMA-Factory writes it: `adapter_config.json` (`r`,
//! `lora_alpha`, `use_rslora`, ...) next to `adapter_model.safetensors`, whose tensors are
//! `base_model.model.<module>.lora_A.weight` (`[r, in]`) and `...lora_B.weight` (`[out, r]`) for
//! every adapted linear layer. [`LoraAdapter::open`] reads and checks it; `gguf.rs`'s [`merge_lora`](super::merge_lora) writes a
//! GGUF file that is the base model with every adapted weight replaced by
//! `W + s B A`, where `s = scale * alpha / r` (`alpha / sqrt(r)` with rsLoRA) — what PEFT's
//! `merge_and_unload` computes. The merged weight is stored as F32 when the base stored it so, and
//! as F16 otherwise (a 4-bit block quantisation would round a fine-tuning delta away); every other
//! tensor and all the metadata (tokenizer, chat template) are the base file's, bytes unchanged.
//!
//! Hugging Face names map to llama.cpp's (`model.layers.3.self_attn.q_proj` ->
//! `blk.3.attn_q.weight`); for the `llama` architecture the rows of B of `q_proj` and `k_proj` are
//! permuted as llama.cpp's converter permutes those weights (its rotary layout). Anything the
//! merge cannot honour (DoRA, biases, embedding or head adapters, a rank or shape that does not
//! fit the base) is an error naming the file and the tensor, never a silent partial merge.

use std::collections::{BTreeMap, HashMap};
use std::path::{Path, PathBuf};

use candle_core::quantized::gguf_file::Value;
use candle_core::quantized::{GgmlDType, QTensor};
use candle_core::{DType, Device, Tensor};
use serde::Deserialize;

use super::{NnError, NnResult};

/// What `adapter_config.json` says (PEFT's `LoraConfig`; only the fields the merge depends on).
#[derive(Clone, Debug, Deserialize)]
struct PeftConfig {
    #[serde(default)]
    peft_type: Option<String>,
    r: usize,
    lora_alpha: f64,
    #[serde(default)]
    use_rslora: bool,
    #[serde(default)]
    use_dora: bool,
    #[serde(default)]
    fan_in_fan_out: bool,
    #[serde(default)]
    bias: Option<String>,
    #[serde(default)]
    lora_bias: bool,
    #[serde(default)]
    modules_to_save: Option<Vec<String>>,
    #[serde(default)]
    rank_pattern: HashMap<String, serde_json::Value>,
    #[serde(default)]
    alpha_pattern: HashMap<String, serde_json::Value>,
}

/// One adapted weight: its low-rank factors, as f32.
#[derive(Clone, Debug)]
pub(super) struct Pair {
    /// The PEFT module (`model.layers.0.self_attn.q_proj`), for errors.
    pub(super) module: String,
    /// `[r, in]`.
    a: Tensor,
    /// `[out, r]`.
    b: Tensor,
}

/// A PEFT LoRA adapter, read and checked on its own (not yet against a base model).
#[derive(Clone, Debug)]
pub struct LoraAdapter {
    /// The `adapter_model.safetensors` file.
    pub file: PathBuf,
    /// The rank `r`.
    pub rank: usize,
    /// `lora_alpha`.
    pub alpha: f64,
    /// rsLoRA scaling (`alpha / sqrt(r)`) instead of `alpha / r`.
    pub rslora: bool,
    /// By llama.cpp tensor name (`blk.0.attn_q.weight`).
    pub(super) pairs: BTreeMap<String, Pair>,
}

pub(super) fn bad(path: &Path, reason: impl Into<String>) -> NnError {
    NnError::Model { path: path.to_path_buf(), reason: reason.into() }
}

/// llama.cpp's name for the weight of the Hugging Face linear layer `module`, for the layers a
/// LoRA of a llama-like model adapts.
fn gguf_name(module: &str) -> Option<String> {
    let rest = module.strip_prefix("model.layers.")?;
    let (layer, proj) = rest.split_once('.')?;
    let layer: usize = layer.parse().ok()?;
    let short = match proj {
        "self_attn.q_proj" => "attn_q",
        "self_attn.k_proj" => "attn_k",
        "self_attn.v_proj" => "attn_v",
        "self_attn.o_proj" => "attn_output",
        "mlp.gate_proj" => "ffn_gate",
        "mlp.up_proj" => "ffn_up",
        "mlp.down_proj" => "ffn_down",
        _ => return None,
    };
    Some(format!("blk.{layer}.{short}.weight"))
}

impl LoraAdapter {
    /// Reads the adapter at `path`: a directory holding `adapter_model.safetensors` and
    /// `adapter_config.json`, or the `.safetensors` file itself (its config beside it).
    pub fn open(path: &Path) -> NnResult<Self> {
        let file = if path.is_dir() { path.join("adapter_model.safetensors") } else { path.to_path_buf() };
        let config_path = file.with_file_name("adapter_config.json");
        let text = std::fs::read_to_string(&config_path).map_err(|e| bad(&config_path, e.to_string()))?;
        let cfg: PeftConfig = serde_json::from_str(&text).map_err(|e| bad(&config_path, e.to_string()))?;
        Self::check_config(&cfg, &config_path)?;
        let bytes = std::fs::read(&file).map_err(|e| bad(&file, e.to_string()))?;
        let tensors = candle_core::safetensors::load_buffer(&bytes, &Device::Cpu)
            .map_err(|e| bad(&file, format!("not a safetensors file: {e}")))?;
        let mut halves: BTreeMap<String, (Option<Tensor>, Option<Tensor>)> = BTreeMap::new();
        for (key, t) in tensors {
            let inner = key.strip_prefix("base_model.model.").unwrap_or(&key);
            let (module, half) = if let Some(m) = inner.strip_suffix(".lora_A.weight") {
                (m, 0)
            } else if let Some(m) = inner.strip_suffix(".lora_B.weight") {
                (m, 1)
            } else {
                return Err(bad(&file, format!("tensor {key}: not a LoRA factor (lora_A / lora_B weight)")));
            };
            if t.rank() != 2 {
                return Err(bad(&file, format!("tensor {key}: shape {:?}, a LoRA factor is 2-D", t.dims())));
            }
            let t = t.to_dtype(DType::F32).map_err(|e| bad(&file, format!("tensor {key}: {e}")))?;
            let slot = halves.entry(module.to_string()).or_default();
            if half == 0 { slot.0 = Some(t) } else { slot.1 = Some(t) }
        }
        if halves.is_empty() {
            return Err(bad(&file, "no LoRA tensors"));
        }
        let mut pairs = BTreeMap::new();
        for (module, (a, b)) in halves {
            let (Some(a), Some(b)) = (a, b) else {
                return Err(bad(&file, format!("module {module}: lora_A or lora_B is missing")));
            };
            let (r_a, r_b) = (a.dims()[0], b.dims()[1]);
            if r_a != cfg.r || r_b != cfg.r {
                return Err(bad(
                    &file,
                    format!(
                        "module {module}: rank {r_a} (lora_A) / {r_b} (lora_B), adapter_config.json says r = {}",
                        cfg.r
                    ),
                ));
            }
            let Some(name) = gguf_name(&module) else {
                return Err(bad(
                    &file,
                    format!(
                        "module {module}: no llama.cpp weight for it (the merge adapts q/k/v/o and gate/up/down projections)"
                    ),
                ));
            };
            pairs.insert(name, Pair { module, a, b });
        }
        Ok(Self { file, rank: cfg.r, alpha: cfg.lora_alpha, rslora: cfg.use_rslora, pairs })
    }

    fn check_config(cfg: &PeftConfig, path: &Path) -> NnResult<()> {
        let refuse = |what: &str| Err(bad(path, format!("{what}: the merge supports plain LoRA only")));
        if cfg.peft_type.as_deref().is_some_and(|t| t != "LORA") {
            return refuse(&format!("peft_type {:?}", cfg.peft_type.as_deref().unwrap_or("")));
        }
        if cfg.r == 0 || !cfg.lora_alpha.is_finite() {
            return Err(bad(
                path,
                format!("r = {}, lora_alpha = {}: want r >= 1 and a finite alpha", cfg.r, cfg.lora_alpha),
            ));
        }
        if cfg.use_dora {
            return refuse("use_dora = true (DoRA)");
        }
        if cfg.fan_in_fan_out {
            return refuse("fan_in_fan_out = true (Conv1D layers)");
        }
        if cfg.lora_bias || cfg.bias.as_deref().is_some_and(|b| b != "none") {
            return refuse("trained biases");
        }
        if cfg.modules_to_save.as_ref().is_some_and(|m| !m.is_empty()) {
            return refuse("modules_to_save (fully trained modules)");
        }
        if !cfg.rank_pattern.is_empty() || !cfg.alpha_pattern.is_empty() {
            return refuse("rank_pattern / alpha_pattern (per-module ranks)");
        }
        Ok(())
    }

    /// `alpha / r` (or `alpha / sqrt(r)` with rsLoRA): PEFT's scaling of `B A`.
    pub fn scaling(&self) -> f64 {
        let r = self.rank as f64;
        if self.rslora { self.alpha / r.sqrt() } else { self.alpha / r }
    }

    /// The llama.cpp weights the adapter changes, sorted.
    pub fn targets(&self) -> impl Iterator<Item = &str> {
        self.pairs.keys().map(String::as_str)
    }
}

/// How the base's architecture lays out the rows of `q` and `k` (llama.cpp's converter permutes
/// them for `llama` only): `Some((heads, kv_heads))` when B's rows must be permuted.
pub(super) fn rotary_permutation(
    meta: &HashMap<String, Value>,
    base: &Path,
) -> NnResult<Option<(usize, usize)>> {
    let arch = meta
        .get("general.architecture")
        .and_then(|v| v.to_string().ok())
        .ok_or_else(|| bad(base, "no general.architecture in the GGUF metadata"))?
        .clone();
    match arch.as_str() {
        "llama" => {
            let num = |key: &str| {
                meta.get(&format!("llama.{key}")).and_then(|v| v.to_u32().ok()).map(|n| n as usize)
            };
            let heads =
                num("attention.head_count").ok_or_else(|| bad(base, "no llama.attention.head_count"))?;
            Ok(Some((heads, num("attention.head_count_kv").unwrap_or(heads))))
        }
        "qwen2" | "qwen3" | "gemma2" | "gemma3" | "mistral3" => Ok(None),
        other => Err(bad(
            base,
            format!(
                "architecture {other:?}: the LoRA merge knows the layouts of llama, qwen2, qwen3, gemma2, gemma3"
            ),
        )),
    }
}

/// The rows of `b` (`[out, r]`) reordered as llama.cpp's converter reorders the rows of a q or k
/// weight of `heads` heads: row `h hd + 2 j + t` of the result is row `h hd + t hd/2 + j` of `b`.
fn permute_rows(b: &Tensor, heads: usize) -> candle_core::Result<Tensor> {
    let (out, r) = b.dims2()?;
    let hd = out / heads;
    let half = hd / 2;
    let src = b.flatten_all()?.to_vec1::<f32>()?;
    let mut dst = vec![0f32; src.len()];
    for h in 0..heads {
        for j in 0..half {
            for t in 0..2 {
                let (to, from) = (h * hd + 2 * j + t, h * hd + t * half + j);
                dst[to * r..(to + 1) * r].copy_from_slice(&src[from * r..(from + 1) * r]);
            }
        }
    }
    Tensor::from_vec(dst, (out, r), &Device::Cpu)
}

/// `W + s B A` for one weight, checked against the base's shape.
pub(super) fn merge_one(
    q: QTensor,
    pair: &Pair,
    name: &str,
    rotary: Option<(usize, usize)>,
    scaling: f64,
    file: &Path,
) -> NnResult<QTensor> {
    let module = &pair.module;
    let fail = |e: candle_core::Error| bad(file, format!("module {module} -> {name}: {e}"));
    let dims = q.shape().dims().to_vec();
    let (out, inp) = match dims[..] {
        [out, inp] => (out, inp),
        _ => {
            return Err(bad(
                file,
                format!("module {module}: base tensor {name} has shape {dims:?}, not 2-D"),
            ));
        }
    };
    let (a_dims, b_dims) = (pair.a.dims(), pair.b.dims());
    if a_dims[1] != inp || b_dims[0] != out {
        return Err(bad(
            file,
            format!(
                "module {module}: lora_A {a_dims:?} and lora_B {b_dims:?} do not fit {name} of [out {out}, in {inp}] (want lora_A [r, {inp}], lora_B [{out}, r])"
            ),
        ));
    }
    let b = match (rotary, name.rsplit('.').nth(1)) {
        (Some((heads, _)), Some("attn_q")) => permute_checked(&pair.b, heads, module, file)?,
        (Some((_, kv_heads)), Some("attn_k")) => permute_checked(&pair.b, kv_heads, module, file)?,
        _ => pair.b.clone(),
    };
    let w = q.dequantize(&Device::Cpu).map_err(fail)?;
    let delta = (b.matmul(&pair.a).map_err(fail)? * scaling).map_err(fail)?;
    let merged = (w + delta).map_err(fail)?;
    let dtype = if q.dtype() == GgmlDType::F32 { GgmlDType::F32 } else { GgmlDType::F16 };
    QTensor::quantize(&merged, dtype).map_err(fail)
}

fn permute_checked(b: &Tensor, heads: usize, module: &str, file: &Path) -> NnResult<Tensor> {
    let out = b.dims()[0];
    if heads == 0 || !out.is_multiple_of(2 * heads) {
        return Err(bad(file, format!("module {module}: {out} rows do not split into {heads} rotary heads")));
    }
    permute_rows(b, heads).map_err(|e| bad(file, format!("module {module}: {e}")))
}
