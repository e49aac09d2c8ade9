//! The `[sft]` section: the Check score of `rally export-sft` (the paper's Eq. QualityEvaluation
//! and Table III): term weights, the keep threshold, tau_r, the token window and the anomalous
//! characters Lambda.

use serde::{Deserialize, Serialize};

use crate::check::{Check, config_section, non_negative, require};

config_section! {
    /// The weights w_1..w_4 of the four Check terms (the paper's Table III: 0.45, 0.25, 0.2, 0.1).
    #[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
    #[serde(default, deny_unknown_fields)]
    pub struct CheckWeights {
        /// w_1: the answer names a goal of G.
        pub goal: f64 = 0.45,
        /// w_2: the reply holds no anomalous character.
        pub symbols: f64 = 0.25,
        /// w_3: the reply's token length is within [tokens_min, tokens_max].
        pub length: f64 = 0.2,
        /// w_4: the reward that followed is >= reward_min.
        pub reward: f64 = 0.1,
    }
}

config_section! {
    /// The `[sft]` section.
    #[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
    #[serde(default, deny_unknown_fields)]
    pub struct SftConfig {
        /// The term weights.
        pub weights: CheckWeights = CheckWeights::default(),
        /// A sample is kept when its Check score is >= this (to within 1e-9, so that the paper's
        /// weights, whose float sum is 0.9999999999999999, pass 1.0). The default: every term must hold.
        pub threshold: f64 = 1.0 => non_negative,
        /// tau_r: the reward that followed a call must be at least this. The reward that followed is
        /// the swarm reward R summed over the decision window after the call (the
        /// `episode.decision_interval` steps until the next decision), divided by the number of
        /// agents: the agent's equal share. At the defaults (8 UAVs, 50-step windows, rules backend)
        /// the steps of an episode sum to about -2.5e5 (a window-mean return of about -4,900), i.e.
        /// about -12,500 per window and -1,600 per agent, so -3000 drops the worst windows. Default
        /// (the paper's table).
        pub reward_min: f64 = -3000.0,
        /// L_min: fewest tokens in the reply I*. Tokens are the completion tokens the server reported
        /// for the call; when it reported none, ceil(chars / chars_per_token).
        pub tokens_min: u32 = 200,
        /// L_max: most tokens in the reply.
        pub tokens_max: u32 = 400,
        /// Lambda, the anomalous characters: a reply holding any of them (or a control character
        /// other than newline, tab and carriage return, or U+FFFD) fails the symbols term. Default
        /// (markup, code, template braces; "#8" is the paper's example of illegal output).
        pub anomalous: String = "#*`<>{}|\\~^$@".to_string(),
        /// Characters per token of the approximation used when the server reported no token counts
        /// (OpenAI's rule of thumb for English text: about 4).
        pub chars_per_token: f64 = 4.0 => positive,
        /// What a kept sample's gpt turn holds: `with-reasoning` (the teacher's reply as recorded:
        /// its chain of thought, then the answer sentence) or `answer-only` (the reply's last line,
        /// the answer sentence alone: a student that answers at once decodes ~10x fewer tokens).
        /// The Check always scores the reply as recorded.
        pub target: SftTarget = SftTarget::WithReasoning,
        /// Keep as many samples of each stage (among those the Check keeps): the larger stages are
        /// thinned to the smallest one's count, evenly over the log order, so a student learns both
        /// RALLY stages alike.
        pub balance_stages: bool = false,
    }
}

/// What `sft.target` writes as the gpt turn.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum SftTarget {
    /// The reply as recorded.
    #[default]
    WithReasoning,
    /// The reply's last non-empty line.
    AnswerOnly,
}

impl SftTarget {
    /// The gpt turn for `reply`.
    pub fn of(self, reply: &str) -> String {
        match self {
            Self::WithReasoning => reply.to_string(),
            Self::AnswerOnly => {
                reply.lines().rev().find(|l| !l.trim().is_empty()).unwrap_or("").trim().to_string()
            }
        }
    }
}

impl SftConfig {
    /// The first value outside its range (keys inside `[sft]`).
    pub fn check(&self) -> Check {
        self.check_fields()?;
        let w = &self.weights;
        for (key, v) in [
            ("weights.goal", w.goal),
            ("weights.symbols", w.symbols),
            ("weights.length", w.length),
            ("weights.reward", w.reward),
        ] {
            non_negative(key, v)?;
        }
        require(self.reward_min.is_finite(), "reward_min", self.reward_min, "finite")?;
        require(self.tokens_max <= 1_000_000, "tokens_max", self.tokens_max, "in [sft.tokens_min, 1000000]")?;
        require(self.tokens_min <= self.tokens_max, "tokens_min", self.tokens_min, "<= sft.tokens_max")?;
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

    #[test]
    fn the_answer_only_target_is_the_replys_last_line() {
        let reply = "Threat: none.\nScores: [0, 8] 0.7.\nMy role is Executor. My priority is speed, next target point is [0, 8]\n\n";
        assert_eq!(
            SftTarget::AnswerOnly.of(reply),
            "My role is Executor. My priority is speed, next target point is [0, 8]"
        );
        assert_eq!(SftTarget::WithReasoning.of(reply), reply);
        assert_eq!(SftTarget::AnswerOnly.of(""), "");
        let c: SftConfig = toml::from_str("target = \"answer-only\"\nbalance_stages = true").unwrap();
        assert_eq!((c.target, c.balance_stages), (SftTarget::AnswerOnly, true));
        assert!(toml::from_str::<SftConfig>("target = \"answer\"").is_err());
    }
}
