//! [`LocalModel`]: a llama-architecture GGUF file loaded into candle's quantised llama (with the
//! optional re-quantisation of slow block types to Q8_0), and [`Session`]: one sequence's KV cache
//! and position. A session is cheap to clone (tensors are shared), which is how the prefix cache
//! hands every call its own copy of the cached prefix. The only file naming candle-transformers.

use std::io::{Cursor, Seek};
use std::path::Path;

use candle_core::quantized::gguf_file::{self, Content};
use candle_core::quantized::{GgmlDType, QTensor};
use candle_core::{Device, Tensor};
use candle_transformers::models::quantized_llama::ModelWeights;

use super::LocalError;
use super::config::Requantize;
use super::footprint::{KvShape, content_weight_bytes};
use super::tokenizer::GgufTokenizer;

fn candle(e: candle_core::Error) -> LocalError {
    LocalError::Candle(e.to_string())
}

/// A loaded model: its weights (with an empty cache) and its tokenizer.
pub struct LocalModel {
    weights: ModelWeights,
    tokenizer: GgufTokenizer,
    device: Device,
    /// Tensors re-quantised at load, and the type they had.
    requantized: Vec<(String, GgmlDType)>,
    /// The loaded tensors' resident bytes.
    weight_bytes: u64,
    /// What sets the KV cache's size.
    kv: KvShape,
}

impl std::fmt::Debug for LocalModel {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("LocalModel").field("requantized", &self.requantized.len()).finish()
    }
}

/// Block types without a SIMD dot product in candle 0.11 on x86-64 (scalar code, ~10x slower).
fn slow(t: GgmlDType) -> bool {
    matches!(t, GgmlDType::Q4_1 | GgmlDType::Q5_0 | GgmlDType::Q5_1)
}

impl LocalModel {
    /// Loads `path`: llama architecture, byte-level BPE tokenizer, on the CPU.
    pub fn load(path: &Path, requantize: Requantize) -> Result<Self, LocalError> {
        let io =
            |e: std::io::Error| LocalError::Io { path: path.display().to_string(), error: e.to_string() };
        let mut file = std::fs::File::open(path).map_err(io)?;
        let ct = Content::read(&mut file).map_err(|e| LocalError::Format(format!("not a GGUF file: {e}")))?;
        let arch = ct.metadata.get("general.architecture").and_then(|v| v.to_string().ok()).cloned();
        if arch.as_deref() != Some("llama") {
            return Err(LocalError::Unsupported(format!(
                "architecture {:?} (only \"llama\": SmolLM2, Llama, Mistral-style files)",
                arch.unwrap_or_default()
            )));
        }
        let tokenizer = GgufTokenizer::from_gguf(&ct)?;
        let kv = KvShape::of(&ct)?;
        let device = Device::Cpu;
        let mut requantized = Vec::new();
        let (weights, weight_bytes) =
            if requantize == Requantize::Q8_0 && ct.tensor_infos.values().any(|t| slow(t.ggml_dtype)) {
                let mut names: Vec<&String> = ct.tensor_infos.keys().collect();
                names.sort();
                let mut tensors: Vec<(String, QTensor)> = Vec::with_capacity(names.len());
                for name in names {
                    let q = ct.tensor(&mut file, name, &device).map_err(candle)?;
                    let q = if slow(q.dtype()) && q.shape().dims().last().is_some_and(|d| d % 32 == 0) {
                        requantized.push((name.clone(), q.dtype()));
                        QTensor::quantize(&q.dequantize(&device).map_err(candle)?, GgmlDType::Q8_0)
                            .map_err(candle)?
                    } else {
                        q
                    };
                    tensors.push((name.clone(), q));
                }
                let metadata: Vec<(&str, &gguf_file::Value)> =
                    ct.metadata.iter().map(|(k, v)| (k.as_str(), v)).collect();
                let refs: Vec<(&str, &QTensor)> = tensors.iter().map(|(n, t)| (n.as_str(), t)).collect();
                let mut buf = Cursor::new(Vec::new());
                gguf_file::write(&mut buf, &metadata, &refs).map_err(candle)?;
                drop(tensors);
                buf.rewind().map_err(io)?;
                let ct = Content::read(&mut buf).map_err(candle)?;
                let bytes = content_weight_bytes(&ct);
                (ModelWeights::from_gguf(ct, &mut buf, &device).map_err(candle)?, bytes)
            } else {
                let bytes = content_weight_bytes(&ct);
                (ModelWeights::from_gguf(ct, &mut file, &device).map_err(candle)?, bytes)
            };
        Ok(Self { weights, tokenizer, device, requantized, weight_bytes, kv })
    }

    /// The weights' resident bytes, as loaded (after re-quantisation; see `footprint.rs`).
    pub fn weight_bytes(&self) -> u64 {
        self.weight_bytes
    }

    /// The f32 K and V caches of one sequence of `context` tokens, in bytes.
    pub fn kv_cache_bytes(&self, context: usize) -> u64 {
        self.kv.cache_bytes(context)
    }

    /// The tokenizer.
    pub fn tokenizer(&self) -> &GgufTokenizer {
        &self.tokenizer
    }

    /// How many tensors were re-quantised to Q8_0 at load.
    pub fn requantized(&self) -> usize {
        self.requantized.len()
    }

    /// A session with an empty cache.
    pub fn session(&self) -> Session {
        Session { weights: self.weights.clone(), pos: 0, rows: 1 }
    }
}

/// One sequence (or `rows` sequences in lockstep): the model's KV cache and the next position.
#[derive(Clone)]
pub struct Session {
    weights: ModelWeights,
    pos: usize,
    rows: usize,
}

impl Session {
    /// Tokens in the cache.
    pub fn len(&self) -> usize {
        self.pos
    }

    /// Whether the cache is empty.
    pub fn is_empty(&self) -> bool {
        self.pos == 0
    }

    /// Feeds `ids` (one sequence) and returns the logits after the last one.
    pub fn feed(&mut self, ids: &[u32], device: &Device) -> Result<Vec<f32>, LocalError> {
        debug_assert_eq!(self.rows, 1);
        if ids.is_empty() {
            return Err(LocalError::Candle("nothing to feed".into()));
        }
        let x = Tensor::new(ids, device).and_then(|t| t.unsqueeze(0)).map_err(candle)?;
        let logits = self.weights.forward(&x, self.pos).map_err(candle)?;
        self.pos += ids.len();
        logits.squeeze(0).and_then(|l| l.to_vec1::<f32>()).map_err(candle)
    }

    /// Feeds `ids[r]` to row `r` of a lockstep batch (every row has the same length) and returns
    /// each row's logits after its last token.
    pub fn feed_rows(&mut self, ids: &[Vec<u32>], device: &Device) -> Result<Vec<Vec<f32>>, LocalError> {
        let len = ids.first().map_or(0, Vec::len);
        if len == 0 || ids.iter().any(|r| r.len() != len) {
            return Err(LocalError::Candle("lockstep rows of unequal length".into()));
        }
        let flat: Vec<u32> = ids.iter().flatten().copied().collect();
        let x = Tensor::from_vec(flat, (ids.len(), len), device).map_err(candle)?;
        let logits = self.weights.forward(&x, self.pos).map_err(candle)?;
        self.pos += len;
        self.rows = ids.len();
        logits.to_vec2::<f32>().map_err(candle)
    }
}

impl LocalModel {
    /// The device tensors live on (the CPU).
    pub fn device(&self) -> &Device {
        &self.device
    }
}
