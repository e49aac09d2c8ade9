//! [`RulesPolicy`]: the two-stage round run by the `rules` reasoner, the offline default pi_H.
//!
//! Stage 1 gives each agent an intent from o_i alone; agents broadcast their intent score and get
//! a role by rank among the agents in reach (the stand-in for the RMIX role choice); they exchange
//! (p, v, g', k); stage 2 refines each goal by the role rules.

use crate::decision::Role;
use crate::reason::{Intent, NeighbourView, RulesReasoner};

use super::roles::rank_roles;
use super::{Decision, DecisionContext, HighLevelPolicy, PolicyConfig};

/// The `rules` policy.
#[derive(Clone, Debug)]
pub struct RulesPolicy {
    cfg: PolicyConfig,
    reasoner: RulesReasoner,
}

impl RulesPolicy {
    /// A rules policy with the `[policy]` settings.
    pub fn new(cfg: PolicyConfig) -> Self {
        let reasoner = RulesReasoner::new(cfg.rules.clone());
        Self { cfg, reasoner }
    }
}

impl HighLevelPolicy for RulesPolicy {
    fn name(&self) -> &str {
        "rules"
    }

    fn decide(&mut self, ctx: &DecisionContext<'_>) -> Vec<Decision> {
        let obs = ctx.observations;
        let intents: Vec<Intent> =
            obs.iter().map(|o| self.reasoner.intent(o, ctx.goal_points, ctx.half_width)).collect();
        let scores: Vec<f64> = intents.iter().map(|t| t.score).collect();
        let roles: Vec<Role> = rank_roles(&self.reasoner, ctx, &scores, self.cfg.roles);
        (0..obs.len())
            .map(|i| {
                let msgs: Vec<NeighbourView> = ctx.reach[i]
                    .iter()
                    .map(|&j| NeighbourView {
                        agent: j,
                        position: obs[j].position,
                        velocity: obs[j].velocity,
                        intent: Some(intents[j].goal),
                        role: roles[j],
                        score: intents[j].score,
                    })
                    .collect();
                let (goal, text) =
                    self.reasoner.consensus(&intents[i], roles[i], &msgs, ctx.goal_points, ctx.min_formation);
                Decision {
                    goal,
                    role: roles[i],
                    proposed_role: None,
                    intent: intents[i].goal,
                    initial_text: intents[i].text.clone(),
                    consensus_text: text,
                    fallback: None,
                }
            })
            .collect()
    }
}
