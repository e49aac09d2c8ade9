//! The `[llm.local]` section: how the embedded GGUF backend (`llm.backend = "local"`, the model
//! file in `llm.model`, run by llama.cpp) sizes its KV cache and decodes. Compiled with or without
//! the `local-llm` feature, so a config stays valid on a build without the backend.

use serde::{Deserialize, Serialize};

use crate::check::{Check, config_section, require};

config_section! {
    /// The `[llm.local]` section.
    #[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
    #[serde(default, deny_unknown_fields)]
    pub struct LocalConfig {
        /// llama.cpp's threads, for the prompt and for generation; 0 = one per core the process may
        /// use. The answers depend on it (llama.cpp's sums are split by thread), so the default is a
        /// number, not the machine's core count.
        pub threads: usize = 2 => int_in(0, 256),
        /// Compute the KV cache of the static prompt prefix (chat header, X_task, M_CoT) once per
        /// model and start every call from a copy of it.
        pub prefix_cache: bool = true,
        /// Mask the logits so the answer is always one of the legal sentences with a point of G.
        /// `false` samples free text, to study the paper's illegal outputs.
        pub constrain: bool = true,
        /// With `constrain`: most tokens of free reasoning before the constrained answer sentence;
        /// 0 = the answer sentence at once. Default (a 135M model reasons little).
        pub reasoning_tokens: u32 = 0,
        /// Decode the calls of one stage as one batch (their prompts prefilled together, one
        /// forward pass per step for all of them, each in a KV stream of its own) instead of one
        /// call after another.
        pub batch: bool = true,
        /// Longest prompt plus answer of one call, in tokens: the KV cells of each sequence. Longer
        /// prompts fail (and go to the role fallbacks); an answer that reaches it ends (`length`).
        /// In [64, 32768]. Default (the stage prompts of 8-11 UAVs take ~700).
        pub context: usize = 1024 => int_in(64, 32768),
        /// Calls decoded together at most; a stage with more calls runs as several batches. Each
        /// batch slot, and each of the four cached prefixes (stage 1, and stage 2 per role), is a KV
        /// stream of `context` cells, so the cache holds `(sequences + 4) x context` cells (~283 MB
        /// of F16 for SmolLM2-135M at the defaults). In [1, 64].
        pub sequences: usize = 8 => int_in(1, 64),
        /// llama.cpp's flash attention. On, the prompt runs ~15% faster and generation ~10-30% slower
        /// (its one-token kernel; see the speed table in docs/llm.md); a stage is mostly prompt, hence on.
        pub flash_attention: bool = true,
        /// A LoRA adapter in PEFT's layout (the directory LLaMA-Factory writes, with
        /// `adapter_model.safetensors` and `adapter_config.json`, or that `.safetensors` file) merged
        /// into `llm.model` when the model loads: every adapted weight becomes `W + s B A`
        /// (`s = lora_scale * lora_alpha / r`). `rally merge-lora` writes the same merge to a file
        /// for a llama.cpp server. Empty = the model as it is.
        pub lora: String = String::new(),
        /// The adapter's strength: 1 = as trained, 0 = the base model. In [0, 4].
        pub lora_scale: f64 = 1.0 => float_in(0.0, 4.0, false),
        /// The type the model's block-quantised weights run as: `q8_0`, `f16`, `f32`, `q4_0`, or
        /// `as-stored` (the file's own). Another type than the file's is made once when the model
        /// first loads and cached as a GGUF file under `$XDG_CACHE_HOME/rally/models` (else
        /// `~/.cache/rally/models`, else beside the model), named by the SHA-256 of the source; F32
        /// and F16 tensors (norms, a merged LoRA's weights) keep their type. Default
        /// (on this machine's AVX2 cores SmolLM2-135M's Q4_1 prefills at ~180 prompt tok/s, Q8_0 at
        /// ~300, F32 at ~330 with 3.7x the memory; docs/llm.md).
        pub weights: Weights = Weights::Q8_0,
    }
}

/// What `llm.local.weights` runs the model's block-quantised weights as.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Serialize, Deserialize)]
pub enum Weights {
    /// The file's own types.
    #[serde(rename = "as-stored")]
    AsStored,
    /// 8-bit blocks.
    #[default]
    #[serde(rename = "q8_0")]
    Q8_0,
    /// 4-bit blocks with one scale.
    #[serde(rename = "q4_0")]
    Q4_0,
    /// Half precision.
    #[serde(rename = "f16")]
    F16,
    /// Single precision.
    #[serde(rename = "f32")]
    F32,
}

impl LocalConfig {
    /// Checks what serde cannot: the first value outside its range (keys inside `[llm.local]`).
    pub fn check(&self) -> Check {
        self.check_fields()?;
        require(
            (self.reasoning_tokens as usize) < self.context,
            "reasoning_tokens",
            self.reasoning_tokens,
            "below llm.local.context",
        )?;
        Ok(())
    }

    /// The threads to run: `threads`, or one per core the process may use when 0.
    pub fn threads(&self) -> usize {
        match self.threads {
            0 => std::thread::available_parallelism().map_or(1, |n| n.get()),
            n => n,
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn defaults_pass_and_bad_values_name_their_key() {
        assert_eq!(LocalConfig::default().check(), Ok(()));
        let c = LocalConfig { context: 10, ..LocalConfig::default() };
        assert_eq!(c.check().unwrap_err().key, "context");
        let c = LocalConfig { reasoning_tokens: 5000, ..LocalConfig::default() };
        assert_eq!(c.check().unwrap_err().key, "reasoning_tokens");
        let c = LocalConfig { sequences: 0, ..LocalConfig::default() };
        assert_eq!(c.check().unwrap_err().key, "sequences");
        let c = LocalConfig { threads: 1000, ..LocalConfig::default() };
        assert_eq!(c.check().unwrap_err().key, "threads");
        let c = LocalConfig { lora_scale: f64::NAN, ..LocalConfig::default() };
        assert_eq!(c.check().unwrap_err().key, "lora_scale");
    }

    #[test]
    fn threads_zero_means_the_cores_and_old_keys_are_refused() {
        assert_eq!(LocalConfig::default().threads(), 2);
        assert!(LocalConfig { threads: 0, ..LocalConfig::default() }.threads() >= 1);
        assert_eq!(LocalConfig { threads: 3, ..LocalConfig::default() }.threads(), 3);
        let c: LocalConfig = toml::from_str("threads = 2\nbatch = false\nflash_attention = false").unwrap();
        assert_eq!((c.threads, c.batch, c.flash_attention, c.weights), (2, false, false, Weights::Q8_0));
        let c: LocalConfig = toml::from_str("weights = \"as-stored\"").unwrap();
        assert_eq!(c.weights, Weights::AsStored);
        assert!(toml::from_str::<LocalConfig>("weights = \"q4_1\"").is_err());
        // candle's re-quantisation went with candle: the key is now unknown.
        assert!(toml::from_str::<LocalConfig>("requantize = \"q8_0\"").is_err());
    }
}
