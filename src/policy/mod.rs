//! High-level policies pi_H behind one trait, [`HighLevelPolicy`]: every `decision_interval`
//! steps each agent picks a goal in G (and, for role policies, a role) from what it may see.
//!
//! Rank 6: uses `env`, `llm` and `nn`. Built in: `rules` (no LLM, the offline default); the LLM
//! policies `rally`, `one-stage`, `ditto` and `conavgpt` ([`LlmPolicy`]) ask the `[llm]` backend,
//! which is the rules reasoner by default, so they too run offline unless told otherwise; the
//! learned goal policies without an LLM are `cihrl` ([`CihrlPolicy`], a Q-network) and `mappo` /
//! `cihrl-consensus` ([`MappoPolicy`], MAPPO actors, the latter with consensus messages); and two
//! policies that do not try, `nearest-grid` and `flee` ([`NearestGridPolicy`], [`FleePolicy`]),
//! the baselines a reward must not pay.

mod checkpoint;
mod cihrl;
mod config;
mod factory;
mod lazy;
mod llm_policy;
mod mappo;
mod mappo_net;
mod model_file;
mod pursuer;
mod qnet;
mod rmix_roles;
mod roles;
mod rules;

pub use checkpoint::{
    PolicyError, QCheckpointHeader, SHIPPED_CIHRL, SHIPPED_RMIX, from_parts, load_agent_net, run_scale,
    run_spec, section,
};
pub use cihrl::CihrlPolicy;
pub use config::{PolicyConfig, PolicyKind, RoleSource};
pub use factory::{PolicyFactory, PursuerFactory, task_facts};
pub use lazy::{FleePolicy, NearestGridPolicy};
pub use llm_policy::LlmPolicy;
pub use mappo::{MappoPolicy, MappoStep, log_prob_of, reach_matrix, sample};
pub use mappo_net::{MappoHeader, MappoMethod, MappoNet, load_mappo, mappo_from_parts};
pub use pursuer::{
    ACTION_DIM, BUILTIN_CONFIG, BUILTIN_WEIGHTS, DenseMlp, DensePolicy, Features, PpoPursuer,
    PursuerCheckpoint, PursuerCheckpointHeader, PursuerNet, PursuerNetConfig, PursuerRewardConfig,
    action_to_accel, gaussian_log_prob, net_config_of, pursuer_clearance, pursuer_reward, ray_cast,
};
pub use qnet::{ActionKind, FeatureScale, FeatureSpec, QNet, QNetConfig, argmax};
pub use rmix_roles::RmixRoles;
pub use roles::{RandomRoles, RoleSelector, RuleRoles, role_fallback};
pub use rules::RulesPolicy;

/// The round's context lives in `decision` (the LLM layer's round borrows it).
pub use crate::decision::DecisionContext;

use serde::Serialize;

use crate::decision::{Fallback, Role};
use crate::llm::{CallTrace, LlmConfig, LlmStats};
use crate::world::GoalId;

/// One agent's decision.
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct Decision {
    /// The final (consensus) goal g_i.
    pub goal: GoalId,
    /// The role k_i.
    pub role: Role,
    /// The role the LLM proposed in its stage-1 answer (k_GPT of Algorithm 1), whatever the role
    /// source then chose; `None` when the policy asks for no proposal or the answer named none.
    pub proposed_role: Option<Role>,
    /// The initial intent g'_i.
    pub intent: GoalId,
    /// Stage-1 text ("My priority is P, next target point is [x, y]").
    pub initial_text: String,
    /// Stage-2 text ("I recommend going to target [x, y]"); empty for one-stage policies.
    pub consensus_text: String,
    /// Set when the final goal came from a fallback rule rather than the consensus answer.
    pub fallback: Option<Fallback>,
}

impl Decision {
    /// The decision of a learned goal policy (no LLM, no role): goal = intent = `goal`, Executor.
    pub fn goal_only(goal: GoalId) -> Self {
        Decision {
            goal,
            role: Role::Executor,
            proposed_role: None,
            intent: goal,
            initial_text: String::new(),
            consensus_text: String::new(),
            fallback: None,
        }
    }
}

/// A high-level policy.
pub trait HighLevelPolicy: Send {
    /// Short name, as in `--policy`.
    fn name(&self) -> &str;
    /// Called at the start of every episode with the episode seed.
    fn reset(&mut self, _seed: u64) {}
    /// One decision round: a decision per agent, in agent order.
    fn decide(&mut self, ctx: &DecisionContext<'_>) -> Vec<Decision>;
    /// The LLM figures of the episode so far (LLM policies only).
    fn llm_stats(&self) -> Option<&LlmStats> {
        None
    }
    /// The calls of the last decision round: prompts, replies, how they read (LLM policies only).
    fn last_calls(&self) -> &[CallTrace] {
        &[]
    }
}

/// The policy `cfg` names for a run with the default environment layout; LLM policies answer
/// with the built-in `rules` backend (use a [`PolicyFactory`] for the `[llm]` section's backend
/// and another environment). Fails as [`PolicyFactory::new`] does: a trained network that does
/// not load is an error, never replaced by another policy.
pub fn make_policy(cfg: &PolicyConfig) -> Result<Box<dyn HighLevelPolicy>, PolicyError> {
    Ok(PolicyFactory::new(cfg, &LlmConfig::default(), &crate::env::EnvConfig::default())?.make())
}

/// A pursuer for `cfg` (see [`PursuerFactory`]; build the factory once for many episodes).
pub fn make_pursuer(
    cfg: &crate::world::PursuerConfig,
) -> Result<Box<dyn crate::env::PursuerPolicy>, PolicyError> {
    Ok(PursuerFactory::new(cfg)?.make())
}
