//! The vocabulary of a decision round, shared by the LLM layer, the policies, the episode logs
//! and the fine-tuning export, so each names the same thing the same way and logs serialise
//! these types directly: the [`Role`] an agent takes, the [`Stage`] of a call, the [`Verdict`]
//! on its answer, the [`Source`] of the answer and the [`Fallback`] rule that set a goal; and
//! the round itself, [`DecisionContext`], which the policies receive and the LLM layer's round
//! borrows.
//!
//! Rank 4.5: above `env`, below `reason`, `llm`, `policy`, `record` and `sft`; uses serde, and
//! env's o_i, math and world for the round's context.

mod role;
mod stage;

pub use role::Role;
pub use stage::Stage;

use serde::{Deserialize, Serialize};

use crate::env::Observation;
use crate::math::Vec2;

/// Everything a decision round may use. Policies must give agent `i` only `observations[i]` and
/// the messages of `reach[i]` (its neighbours within `comm.hops`); only a centralised baseline may
/// read `state`.
#[derive(Clone, Copy, Debug)]
pub struct DecisionContext<'a> {
    /// Simulation step of this decision.
    pub step: usize,
    /// o_i for every agent.
    pub observations: &'a [Observation],
    /// For each agent, the agents whose messages reach it (excluding itself).
    pub reach: &'a [Vec<usize>],
    /// The candidate goals G.
    pub goal_points: &'a [Vec2],
    /// Largest formation size (C_max), for the prompts.
    pub max_formation: usize,
    /// Smallest formation size (C_min).
    pub min_formation: usize,
    /// Arena half width, in m.
    pub half_width: f64,
    /// The global state vector s (centralised baselines only).
    pub state: &'a [f32],
}

/// How one answer read.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum Verdict {
    /// A legal goal.
    Parsed,
    /// An answer without a legal goal.
    Illegal,
    /// No answer.
    Failed,
}

/// Where an answer came from.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum Source {
    /// The built-in rules reasoner.
    Rules,
    /// The response cache.
    Cache,
    /// A server.
    Network,
    /// A recorded decision.
    Replay,
    /// The in-process GGUF model.
    Local,
}

/// How an agent's final goal came about when its consensus answer was not usable.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum Fallback {
    /// Kept its initial intent (a Commander's rule, or no leader in reach).
    OwnIntent,
    /// Took a Commander's goal.
    Commander,
    /// Took a Commander's or Coordinator's goal.
    Leader,
}

impl Verdict {
    /// The name logs and reports give it.
    pub fn name(self) -> &'static str {
        match self {
            Verdict::Parsed => "parsed",
            Verdict::Illegal => "illegal",
            Verdict::Failed => "failed",
        }
    }
}

impl Source {
    /// The name logs and reports give it.
    pub fn name(self) -> &'static str {
        match self {
            Source::Rules => "rules",
            Source::Cache => "cache",
            Source::Network => "network",
            Source::Replay => "replay",
            Source::Local => "local",
        }
    }
}

impl Fallback {
    /// The name logs and reports give it.
    pub fn name(self) -> &'static str {
        match self {
            Fallback::OwnIntent => "own-intent",
            Fallback::Commander => "commander",
            Fallback::Leader => "leader",
        }
    }
}

macro_rules! display_by_name {
    ($($t:ty),*) => {$(
        impl std::fmt::Display for $t {
            fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
                f.write_str(self.name())
            }
        }
    )*};
}
display_by_name!(Stage, Verdict, Source, Fallback);

/// Serialises a role as the prompts name it (`Commander`), where a report shows the prompt's word.
pub fn role_name<S: serde::Serializer>(role: &Role, s: S) -> Result<S::Ok, S::Error> {
    s.serialize_str(role.name())
}

/// Serde for `Option<Fallback>` as one word, `none` for no fallback (the episode logs' field).
pub mod fallback_or_none {
    use serde::{Deserialize, Deserializer, Serialize, Serializer};

    use super::Fallback;

    /// Writes `none` or the rule's name.
    pub fn serialize<S: Serializer>(f: &Option<Fallback>, s: S) -> Result<S::Ok, S::Error> {
        match f {
            None => s.serialize_str("none"),
            Some(f) => f.serialize(s),
        }
    }

    /// Reads `none` or a rule's name.
    pub fn deserialize<'de, D: Deserializer<'de>>(d: D) -> Result<Option<Fallback>, D::Error> {
        let word = String::deserialize(d)?;
        if word == "none" {
            return Ok(None);
        }
        Fallback::deserialize(serde::de::value::StrDeserializer::<D::Error>::new(&word)).map(Some)
    }
}

/// Serde for `Option<Role>` as one word, `none` for no role (the logs' `proposed_role`; absent
/// in logs written before proposals existed, read as `none`).
pub mod role_or_none {
    use serde::{Deserialize, Deserializer, Serialize, Serializer};

    use super::Role;

    /// Writes `none` or the role's word.
    pub fn serialize<S: Serializer>(r: &Option<Role>, s: S) -> Result<S::Ok, S::Error> {
        match r {
            None => s.serialize_str("none"),
            Some(r) => r.serialize(s),
        }
    }

    /// Reads `none` or a role's word.
    pub fn deserialize<'de, D: Deserializer<'de>>(d: D) -> Result<Option<Role>, D::Error> {
        let word = String::deserialize(d)?;
        if word == "none" {
            return Ok(None);
        }
        Role::deserialize(serde::de::value::StrDeserializer::<D::Error>::new(&word)).map(Some)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[derive(Debug, PartialEq, Serialize, Deserialize)]
    struct Logged {
        #[serde(with = "fallback_or_none")]
        fallback: Option<Fallback>,
        #[serde(with = "role_or_none", default)]
        proposed_role: Option<Role>,
        source: Source,
        verdict: Verdict,
        stage: Stage,
    }

    /// A word's JSON and its Display text, quoted.
    fn word<T: Serialize + std::fmt::Display>(v: T) -> (String, String) {
        (serde_json::to_string(&v).unwrap(), format!("\"{v}\""))
    }

    #[test]
    fn the_log_words_are_the_ones_the_schema_lists() {
        let a = Logged {
            fallback: None,
            proposed_role: None,
            source: Source::Network,
            verdict: Verdict::Illegal,
            stage: Stage::OneStage,
        };
        let text = serde_json::to_string(&a).unwrap();
        assert_eq!(
            text,
            r#"{"fallback":"none","proposed_role":"none","source":"network","verdict":"illegal","stage":"one-stage"}"#
        );
        assert_eq!(serde_json::from_str::<Logged>(&text).unwrap(), a);
        // An old log without the field reads as no proposal.
        let old = text.replace(r#""proposed_role":"none","#, "");
        assert_eq!(serde_json::from_str::<Logged>(&old).unwrap(), a);
        let c = Logged { proposed_role: Some(Role::Coordinator), ..a };
        let text_c = serde_json::to_string(&c).unwrap();
        assert!(text_c.contains(r#""proposed_role":"coordinator""#), "{text_c}");
        assert_eq!(serde_json::from_str::<Logged>(&text_c).unwrap(), c);
        let b = Logged { fallback: Some(Fallback::OwnIntent), ..c };
        let text = serde_json::to_string(&b).unwrap();
        assert!(text.contains(r#""fallback":"own-intent""#), "{text}");
        assert_eq!(serde_json::from_str::<Logged>(&text).unwrap(), b);
        assert!(serde_json::from_str::<Logged>(&text.replace("own-intent", "nobody")).is_err());
        assert!(serde_json::from_str::<Logged>(&text.replace("coordinator", "boss")).is_err());
        // Display is the serde word.
        for (json, shown) in
            [word(Fallback::Leader), word(Source::Local), word(Verdict::Failed), word(Stage::Central)]
        {
            assert_eq!(json, shown);
        }
    }
}
