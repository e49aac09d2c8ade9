//! The `[llm.local]` section: how the embedded GGUF backend (`llm.backend = "local"`, the model
//! file in `llm.model`) loads the weights and decodes. Compiled with or without the `local-llm`
//! feature, so a config stays valid on a build without the backend.

use serde::{Deserialize, Serialize};

use crate::check::{Check, fail};

/// What the loader does with weights stored in a quantisation without a SIMD kernel in candle.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum Requantize {
    /// Keep the file's types (Q4_1 runs at ~15-20 prompt tokens/s here).
    Off,
    /// Re-quantise Q4_1, Q5_0 and Q5_1 weights to Q8_0 once at load (~7-10x faster, twice the
    /// memory of Q4_1; Q8_0 loses less than the file's type already lost).
    #[serde(rename = "q8_0")]
    Q8_0,
}

/// The `[llm.local]` section.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct LocalConfig {
    /// Re-quantisation at load. Default `q8_0`.
    pub requantize: Requantize,
    /// Compute the KV cache of the static prompt prefix (chat header, X_task, M_CoT) once per
    /// model and start every call from it. Default `true`.
    pub prefix_cache: bool,
    /// Mask the logits so the answer is always one of the legal sentences with a point of G.
    /// `false` samples free text, to study the paper's illegal outputs. Default `true`.
    pub constrain: bool,
    /// With `constrain`: most tokens of free reasoning before the constrained answer sentence;
    /// 0 = the answer sentence at once. Default 0 (a 135M model reasons little; each token costs
    /// ~20 ms on one core).
    pub reasoning_tokens: u32,
    /// Decode the agents of one stage in lockstep, one batched forward pass per token, instead of
    /// one call after another. Default `false` (measured slower on CPU; see the README).
    pub batch: bool,
    /// Longest prompt plus answer, in tokens; longer calls fail (and go to the role fallbacks).
    /// In [64, 4096] (candle's quantised llama precomputes RoPE for 4096). Default 2048.
    pub context: usize,
}

impl Default for LocalConfig {
    fn default() -> Self {
        Self {
            requantize: Requantize::Q8_0,
            prefix_cache: true,
            constrain: true,
            reasoning_tokens: 0,
            batch: false,
            context: 2048,
        }
    }
}

impl LocalConfig {
    /// Checks what serde cannot: the first value outside its range (keys inside `[llm.local]`).
    pub fn check(&self) -> Check {
        let bad = |key: &str, value: String, rule: &str| fail(key, value, rule);
        if !(64..=4096).contains(&self.context) {
            return bad("context", self.context.to_string(), "in [64, 4096]");
        }
        if self.reasoning_tokens as usize >= self.context {
            return bad("reasoning_tokens", self.reasoning_tokens.to_string(), "below llm.local.context");
        }
        Ok(())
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
    }

    #[test]
    fn requantize_reads_its_toml_names() {
        let c: LocalConfig = toml::from_str("requantize = \"off\"").unwrap();
        assert_eq!(c.requantize, Requantize::Off);
        let c: LocalConfig = toml::from_str("requantize = \"q8_0\"").unwrap();
        assert_eq!(c.requantize, Requantize::Q8_0);
        assert!(toml::from_str::<LocalConfig>("requantize = \"q4\"").is_err());
    }
}
