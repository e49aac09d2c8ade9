//! The `[sft]` section: the Check score of `rally export-sft` (the paper's Eq. QualityEvaluation
//! and Table III): term weights, the keep threshold, tau_r, the token window and the anomalous
//! characters Lambda.

use serde::{Deserialize, Serialize};

use crate::check::{Check, fail};

/// The weights w_1..w_4 of the four Check terms (the paper's Table III: 0.45, 0.25, 0.2, 0.1).
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct CheckWeights {
    /// w_1: the answer names a goal of G. Default 0.45.
    pub goal: f64,
    /// w_2: the reply holds no anomalous character. Default 0.25.
    pub symbols: f64,
    /// w_3: the reply's token length is within [tokens_min, tokens_max]. Default 0.2.
    pub length: f64,
    /// w_4: the reward that followed is >= reward_min. Default 0.1.
    pub reward: f64,
}

impl Default for CheckWeights {
    fn default() -> Self {
        Self { goal: 0.45, symbols: 0.25, length: 0.2, reward: 0.1 }
    }
}

/// The `[sft]` section.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct SftConfig {
    /// The term weights.
    pub weights: CheckWeights,
    /// A sample is kept when its Check score is >= this (to within 1e-9, so that the paper's
    /// weights, whose float sum is 0.9999999999999999, pass 1.0). Default 1.0: every term must hold.
    pub threshold: f64,
    /// tau_r: the reward that followed a call must be at least this. The reward that followed is
    /// the swarm reward R summed over the decision window after the call (the
    /// `episode.decision_interval` steps until the next decision), divided by the number of
    /// agents: the agent's equal share. At the defaults (8 UAVs, 50-step windows, rules backend)
    /// the steps of an episode sum to about -2.5e5 (a window-mean return of about -4,900), i.e.
    /// about -12,500 per window and -1,600 per agent, so -3000 drops the worst windows. Default
    /// -3000 (the paper's table).
    pub reward_min: f64,
    /// L_min: fewest tokens in the reply I*. Tokens are the completion tokens the server reported
    /// for the call; when it reported none, ceil(chars / chars_per_token). Default 200.
    pub tokens_min: u32,
    /// L_max: most tokens in the reply. Default 400.
    pub tokens_max: u32,
    /// Lambda, the anomalous characters: a reply holding any of them (or a control character
    /// other than newline, tab and carriage return, or U+FFFD) fails the symbols term. Default
    /// "#*`<>{}|\\~^$@" (markup, code, template braces; "#8" is the paper's example of illegal output).
    pub anomalous: String,
    /// Characters per token of the approximation used when the server reported no token counts
    /// (OpenAI's rule of thumb for English text: about 4). Default 4.
    pub chars_per_token: f64,
}

impl Default for SftConfig {
    fn default() -> Self {
        Self {
            weights: CheckWeights::default(),
            threshold: 1.0,
            reward_min: -3000.0,
            tokens_min: 200,
            tokens_max: 400,
            anomalous: "#*`<>{}|\\~^$@".to_string(),
            chars_per_token: 4.0,
        }
    }
}

impl SftConfig {
    /// The first value outside its range (keys inside `[sft]`).
    pub fn check(&self) -> Check {
        let bad = |key: &str, value: String, rule: &str| fail(key, value, rule);
        let w = &self.weights;
        for (key, v) in [
            ("weights.goal", w.goal),
            ("weights.symbols", w.symbols),
            ("weights.length", w.length),
            ("weights.reward", w.reward),
        ] {
            if !(v.is_finite() && v >= 0.0) {
                return bad(key, v.to_string(), "finite and >= 0");
            }
        }
        if !(self.threshold.is_finite() && self.threshold >= 0.0) {
            return bad("threshold", self.threshold.to_string(), "finite and >= 0");
        }
        if !self.reward_min.is_finite() {
            return bad("reward_min", self.reward_min.to_string(), "finite");
        }
        if self.tokens_max > 1_000_000 {
            return bad("tokens_max", self.tokens_max.to_string(), "in [sft.tokens_min, 1000000]");
        }
        if self.tokens_min > self.tokens_max {
            return bad("tokens_min", self.tokens_min.to_string(), "<= sft.tokens_max");
        }
        if !(self.chars_per_token.is_finite() && self.chars_per_token > 0.0) {
            return bad("chars_per_token", self.chars_per_token.to_string(), "finite and > 0");
        }
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn defaults_pass_and_bad_values_name_their_key() {
        assert_eq!(SftConfig::default().check(), Ok(()));
        let key = |f: &dyn Fn(&mut SftConfig)| {
            let mut c = SftConfig::default();
            f(&mut c);
            c.check().unwrap_err().key
        };
        assert_eq!(key(&|c| c.weights.length = -0.1), "weights.length");
        assert_eq!(key(&|c| c.threshold = f64::NAN), "threshold");
        assert_eq!(key(&|c| c.tokens_min = 500), "tokens_min");
        assert_eq!(key(&|c| c.chars_per_token = 0.0), "chars_per_token");
    }
}
