//! The bytes the loaded model holds: every tensor in the type candle's quantised llama keeps it
//! in ([`weight_bytes`]), and the KV cache of one sequence at the configured context
//! ([`KvShape::cache_bytes`]). Counted from the tensors that were loaded (after the optional
//! re-quantisation), not from the file's size.
//!
//! Not counted: the RoPE tables (4096 x head_dim f32, twice), the prefix cache's sessions, and
//! the repacked copies of quantised blocks candle 0.11 may build at a first matmul on x86; the
//! measured RSS growth ([`crate::llm::Footprint::rss_growth_mb`]) is the check on them.

use candle_core::quantized::GgmlDType;
use candle_core::quantized::gguf_file::Content;

use super::LocalError;

/// The storage of `elems` elements of `dtype`: whole blocks of `type_size` bytes (f32 / f16 /
/// bf16 are blocks of one element).
pub fn tensor_bytes(dtype: GgmlDType, elems: usize) -> u64 {
    (elems / dtype.block_size() * dtype.type_size()) as u64
}

/// The bytes of one tensor as `ModelWeights::from_gguf` (candle-transformers 0.11) keeps it:
/// norms and f32 / f16 / bf16 matrices dequantised to f32, the other matrices as their
/// quantised blocks.
fn kept_bytes(name: &str, dtype: GgmlDType, elems: usize) -> u64 {
    let dense = matches!(dtype, GgmlDType::F32 | GgmlDType::F16 | GgmlDType::BF16);
    if name.ends_with("_norm.weight") || dense { (elems * 4) as u64 } else { tensor_bytes(dtype, elems) }
}

/// The resident bytes of a llama model's tensors `(name, type, elements)`, as loaded: each
/// tensor as [`kept_bytes`] says, except the token embedding, which is dequantised to f32 for the
/// lookup and, when the file has no `output.weight` (tied embeddings), also kept in its own type
/// as the output matrix. Tensors the model does not read (none in a llama file) count too.
pub fn weight_bytes<'a>(tensors: impl IntoIterator<Item = (&'a str, GgmlDType, usize)>) -> u64 {
    let tensors: Vec<(&str, GgmlDType, usize)> = tensors.into_iter().collect();
    let tied = !tensors.iter().any(|(n, _, _)| *n == "output.weight");
    tensors
        .iter()
        .map(|&(name, dtype, elems)| match name {
            "token_embd.weight" => (elems * 4) as u64 + if tied { kept_bytes(name, dtype, elems) } else { 0 },
            _ => kept_bytes(name, dtype, elems),
        })
        .sum()
}

/// The weight bytes of a GGUF content's tensors ([`weight_bytes`]).
pub fn content_weight_bytes(ct: &Content) -> u64 {
    weight_bytes(ct.tensor_infos.iter().map(|(n, t)| (n.as_str(), t.ggml_dtype, t.shape.elem_count())))
}

/// What sets the size of a llama model's KV cache.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct KvShape {
    /// Layers (`llama.block_count`).
    pub layers: usize,
    /// K / V heads (`llama.attention.head_count_kv`).
    pub kv_heads: usize,
    /// Size of a head: `llama.embedding_length / llama.attention.head_count`.
    pub head_dim: usize,
}

impl KvShape {
    /// Read from the file's metadata (the keys `ModelWeights::from_gguf` reads).
    pub fn of(ct: &Content) -> Result<Self, LocalError> {
        let get = |key: &str| -> Result<usize, LocalError> {
            ct.metadata
                .get(key)
                .and_then(|v| v.to_u32().ok())
                .map(|v| v as usize)
                .ok_or_else(|| LocalError::Format(format!("no {key} in the metadata")))
        };
        let heads = get("llama.attention.head_count")?.max(1);
        Ok(Self {
            layers: get("llama.block_count")?,
            kv_heads: get("llama.attention.head_count_kv")?,
            head_dim: get("llama.embedding_length")? / heads,
        })
    }

    /// The f32 K and V caches of one sequence holding `context` tokens, every layer, in bytes.
    pub fn cache_bytes(&self, context: usize) -> u64 {
        (2 * self.layers * self.kv_heads * self.head_dim * context * 4) as u64
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use candle_core::quantized::QTensor;
    use candle_core::{Device, Tensor};

    #[test]
    fn tensor_bytes_match_candle_s_storage() {
        let t = Tensor::zeros((4, 64), candle_core::DType::F32, &Device::Cpu).unwrap();
        for dtype in [GgmlDType::F32, GgmlDType::F16, GgmlDType::Q8_0, GgmlDType::Q4_0, GgmlDType::Q4_1] {
            let q = QTensor::quantize(&t, dtype).unwrap();
            assert_eq!(tensor_bytes(dtype, 256), q.storage_size_in_bytes() as u64, "{dtype:?}");
        }
        // By hand: a Q8_0 block is 32 int8 and an f16 scale (34 bytes), a Q4_0 block 16 bytes of
        // nibbles and the scale (18), a Q4_1 block also an f16 minimum (20).
        assert_eq!(tensor_bytes(GgmlDType::Q8_0, 256), 8 * 34);
        assert_eq!(tensor_bytes(GgmlDType::Q4_0, 256), 8 * 18);
        assert_eq!(tensor_bytes(GgmlDType::Q4_1, 256), 8 * 20);
        assert_eq!(tensor_bytes(GgmlDType::F16, 256), 512);
    }

    #[test]
    fn weights_count_the_embedding_as_f32_and_the_tied_output_as_stored() {
        // A two-token, 64-wide model with one layer's worth of matrices and norms.
        let mut tensors = vec![
            ("token_embd.weight", GgmlDType::Q8_0, 128),
            ("output_norm.weight", GgmlDType::F32, 64),
            ("blk.0.attn_norm.weight", GgmlDType::F16, 64),
            ("blk.0.attn_q.weight", GgmlDType::Q8_0, 64 * 64),
            ("blk.0.ffn_up.weight", GgmlDType::Q4_0, 64 * 128),
            ("blk.0.ffn_down.weight", GgmlDType::F16, 128 * 64),
        ];
        let rest = 64 * 4 + 64 * 4 + 128 * 34 + 256 * 18 + 128 * 64 * 4;
        // Tied: the f32 lookup table (128 x 4) and the Q8_0 output matrix (4 blocks of 34).
        assert_eq!(weight_bytes(tensors.iter().copied()), (128 * 4 + 4 * 34 + rest) as u64);
        tensors.push(("output.weight", GgmlDType::Q4_0, 128));
        assert_eq!(weight_bytes(tensors.iter().copied()), (128 * 4 + rest + 4 * 18) as u64);
    }

    #[test]
    fn kv_cache_by_hand() {
        // SmolLM2-135M: 30 layers, 3 K/V heads of 64 (576 / 9): 2 x 30 x 3 x 64 x 4 bytes a token.
        let kv = KvShape { layers: 30, kv_heads: 3, head_dim: 64 };
        assert_eq!(kv.cache_bytes(1), 46_080);
        assert_eq!(kv.cache_bytes(2048), 46_080 * 2048);
    }
}
