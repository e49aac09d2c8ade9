//! The `[policy]` section: which high-level policy, how many roles, and the rules reasoner's weights.
//! The LLM policies' backend is the root `[llm]` section ([`crate::llm::LlmConfig`]).

use serde::{Deserialize, Serialize};

use crate::check::{Check, config_section, within};
use crate::reason::RulesConfig;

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
    /// CIHRL-style homogeneous MARL: a learned shared goal network, no LLM, no roles.
    Cihrl,
    /// MAPPO goal policy (shared actor over o_i; trained with a centralised critic).
    Mappo,
    /// CIHRL's method: MAPPO with learned consensus messages pooled from the neighbours.
    CihrlConsensus,
    /// A lazy baseline: every agent to the grid point nearest its first position, for good.
    NearestGrid,
    /// A lazy baseline: every agent to the grid point farthest from the pursuer, targets ignored.
    Flee,
}

/// Where the role seam of `rally` and `one-stage` takes its roles from.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum RoleSource {
    /// The LLM's own proposal, read from its stage-1 answer ("My role is R."): the paper's
    /// offline-collection policy pi_GPT of Algorithm 1. `rally` only (one-stage has no stage 1).
    Llm,
    /// The RMIX role network, k_i = argmax_k Q_i(o_i, g'_i, k), which overrides the proposal
    /// (the paper's deployment).
    Rmix,
    /// The rules reasoner's role rule (rank of the intent's score among the agents in reach).
    /// The default: it fits every setting, and the shipped network is not significantly better
    /// on the rules backend (docs/rmix.md).
    #[default]
    Rules,
    /// Uniformly random roles, drawn per agent and round from the episode's seeded stream: the
    /// baseline a role network must beat.
    Random,
}

impl RoleSource {
    /// The name in configs and results.
    pub fn name(self) -> &'static str {
        match self {
            RoleSource::Llm => "llm",
            RoleSource::Rmix => "rmix",
            RoleSource::Rules => "rules",
            RoleSource::Random => "random",
        }
    }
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
            PolicyKind::Cihrl => "cihrl",
            PolicyKind::Mappo => "mappo",
            PolicyKind::CihrlConsensus => "cihrl-consensus",
            PolicyKind::NearestGrid => "nearest-grid",
            PolicyKind::Flee => "flee",
        }
    }

    /// Whether the policy asks the `[llm]` backend.
    pub fn uses_llm(self) -> bool {
        !matches!(
            self,
            PolicyKind::Rules
                | PolicyKind::Cihrl
                | PolicyKind::Mappo
                | PolicyKind::CihrlConsensus
                | PolicyKind::NearestGrid
                | PolicyKind::Flee
        )
    }

    /// Whether the policy asks the role seam (and so uses `policy.roles_from`).
    pub fn uses_role_seam(self) -> bool {
        matches!(self, PolicyKind::Rally | PolicyKind::OneStage)
    }
}

config_section! {
    /// The `[policy]` section.
    #[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
    #[serde(default, deny_unknown_fields)]
    pub struct PolicyConfig {
        /// The policy.
        pub kind: PolicyKind = PolicyKind::Rules,
        /// Number of roles (1 = Executor only, 2 = + Commander, 3 = + Coordinator, 4 = + Decoy).
        pub roles: usize = 3 => int_in(1, 4),
        /// Role source of `rally` and `one-stage`: `llm` (the stage-1 proposal; `rally` only), `rmix`
        /// (the role network), `rules` or `random` (uniform, seeded).
        pub roles_from: RoleSource = RoleSource::Rules,
        /// RMIX checkpoint (`.safetensors` with its `.toml` beside it); "" = the shipped
        /// `models/rmix.safetensors`, built into the binary.
        pub rmix_checkpoint: String = String::new(),
        /// CIHRL checkpoint for `kind = "cihrl"`; "" = the shipped `models/cihrl.safetensors`.
        pub cihrl_checkpoint: String = String::new(),
        /// MAPPO checkpoint for `kind = "mappo"`: a file, "builtin:NAME" for the shipped
        /// `models/NAME.safetensors`, "" = the shipped `models/mappo.safetensors` (CIHRL's setting).
        pub mappo_checkpoint: String = String::new(),
        /// Checkpoint for `kind = "cihrl-consensus"`, as `mappo_checkpoint`; "" = the shipped
        /// `models/cihrl-consensus.safetensors` (CIHRL's setting; "builtin:cihrl-consensus-rally" is
        /// the one trained on RALLY's).
        pub consensus_checkpoint: String = String::new(),
        /// The rules reasoner's scoring weights.
        pub rules: RulesConfig = RulesConfig::default(),
    }
}

impl PolicyConfig {
    /// The network files of the section follow the rule every file key does (pursuer.checkpoint,
    /// llm.local.lora): a file named for a component the run does not use would be ignored
    /// without a word, so it is an error naming the key and the component.
    fn check_files(&self) -> Check {
        let rmix = self.kind.uses_role_seam() && self.roles_from == RoleSource::Rmix && self.roles > 1;
        let files = [
            (
                "rmix_checkpoint",
                &self.rmix_checkpoint,
                rmix,
                "policy.kind = \"rally\" or \"one-stage\" with policy.roles_from = \"rmix\" and policy.roles > 1",
            ),
            (
                "cihrl_checkpoint",
                &self.cihrl_checkpoint,
                self.kind == PolicyKind::Cihrl,
                "policy.kind = \"cihrl\"",
            ),
            (
                "mappo_checkpoint",
                &self.mappo_checkpoint,
                self.kind == PolicyKind::Mappo,
                "policy.kind = \"mappo\"",
            ),
            (
                "consensus_checkpoint",
                &self.consensus_checkpoint,
                self.kind == PolicyKind::CihrlConsensus,
                "policy.kind = \"cihrl-consensus\"",
            ),
        ];
        for (key, file, used, when) in files {
            if !file.is_empty() && !used {
                let rule = format!("\"\" unless {when}: only then is the network read (it would be ignored)");
                crate::check::fail(key, format!("{file:?}"), rule)?;
            }
        }
        Ok(())
    }

    /// The first value outside its range (keys inside `[policy]`).
    pub fn check(&self) -> Check {
        self.check_fields()?;
        if self.kind == PolicyKind::OneStage && self.roles_from == RoleSource::Llm {
            return crate::check::fail(
                "roles_from",
                "\"llm\"",
                "\"rules\", \"rmix\" or \"random\" for one-stage (it has no stage-1 role proposal)",
            );
        }
        self.check_files()?;
        within("rules", self.rules.check_fields())
    }
}
