//! What the loaded model holds in memory: its tensors as llama.cpp keeps them (the file's types;
//! `llama_model_size`), and the KV cache the context allocates ([`KvShape::cache_bytes`]): F16 K
//! and V for `llm.local.context` cells in each of the `llm.local.sequences` batch slots and the
//! four cached prompt prefixes.
//!
//! Not counted: llama.cpp's compute buffers (sized for one micro-batch of 512 tokens) and the
//! logits buffer; the measured RSS growth ([`crate::llm::Footprint::rss_growth_mb`]) is the check
//! on them.

/// What sets the size of a transformer's KV cache.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct KvShape {
    /// Layers.
    pub layers: usize,
    /// K / V heads (grouped-query attention: fewer than the query heads).
    pub kv_heads: usize,
    /// Size of a head: the embedding width over the query heads.
    pub head_dim: usize,
}

/// Bytes of one cached K or V element (llama.cpp's default cache type, F16).
const KV_ELEMENT_BYTES: usize = 2;

impl KvShape {
    /// The F16 K and V caches of `cells` cells, every layer, in bytes.
    pub fn cache_bytes(&self, cells: usize) -> u64 {
        (2 * self.layers * self.kv_heads * self.head_dim * cells * KV_ELEMENT_BYTES) as u64
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn kv_cache_by_hand() {
        // SmolLM2-135M: 30 layers, 3 K/V heads of 64 (576 / 9): 2 x 30 x 3 x 64 x 2 bytes a cell.
        let kv = KvShape { layers: 30, kv_heads: 3, head_dim: 64 };
        assert_eq!(kv.cache_bytes(1), 23_040);
        assert_eq!(kv.cache_bytes(10 * 1024), 23_040 * 10_240);
    }
}
