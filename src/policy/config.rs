//! The `[policy]` section: which high-level policy, how many roles, and the rules reasoner's weights.
//! The LLM policies' backend is the root `[llm]` section ([`crate::llm::LlmConfig`]).

use serde::{Deserialize, Serialize};

use crate::llm::RulesConfig;

/// Which high-level policy decides.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum PolicyKind {
    /// The deterministic rules reasoner with a neighbour round (no LLM, offline).
    Rules,
    /// RALLY: LLM_init -> roles -> neighbour exchange -> LLM_cons, with the role fallbacks.
    Rally,
    /// One call with the role and no refinement (the ablation of Theorem 1).
    OneStage,
    /// DITTO: the LLM picks its own role and goal; no role network, no refinement.
    Ditto,
    /// CoNavGPT: one centralised call with the global state assigns every agent's goal.
    Conavgpt,
}

impl PolicyKind {
    /// The name used by `--policy` and in results.
    pub fn name(self) -> &'static str {
        match self {
            PolicyKind::Rules => "rules",
            PolicyKind::Rally => "rally",
            PolicyKind::OneStage => "one-stage",
            PolicyKind::Ditto => "ditto",
            PolicyKind::Conavgpt => "conavgpt",
        }
    }

    /// Whether the policy asks the `[llm]` backend.
    pub fn uses_llm(self) -> bool {
        !matches!(self, PolicyKind::Rules)
    }
}

/// The `[policy]` section.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct PolicyConfig {
    /// The policy. Default `rules`.
    pub kind: PolicyKind,
    /// Number of roles (1 = Executor only, 2 = + Commander, 3 = + Coordinator, 4 = + Decoy). Default 3.
    pub roles: usize,
    /// The rules reasoner's scoring weights.
    pub rules: RulesConfig,
}

impl Default for PolicyConfig {
    fn default() -> Self {
        Self { kind: PolicyKind::Rules, roles: 3, rules: RulesConfig::default() }
    }
}
