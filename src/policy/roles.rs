//! The role seam, k_i = RL_HI(o_i; g'_i), and the paper's fallbacks for unusable answers.
//!
//! [`RoleSelector`] is where the RMIX role network ([`super::RmixRoles`]) plugs in; by default
//! [`RuleRoles`] fills it with the rules reasoner's role rule (rank of the intent's score among the agents in reach;
//! the agent nearest the seen pursuer may become the Decoy). [`RandomRoles`] draws them uniformly,
//! the baseline a role network must beat. [`role_fallback`] applies RALLY's
//! contingency rules: a Commander keeps its intent; a Coordinator defers to a valid Commander in
//! reach, else keeps its own; an Executor follows any Commander or Coordinator in reach, else its
//! own.

use crate::decision::{Fallback, Role};
use crate::math::{Real, Vec2};
use crate::reason::{NeighbourView, RulesReasoner};
use crate::rng::{Rng, Stream, substream};
use crate::world::GoalId;

use rand::RngExt;

use super::DecisionContext;

/// Chooses every agent's role from its observation and initial intent.
pub trait RoleSelector: Send {
    /// k_i for every agent, given the initial intents g'_i and the rules score of each
    /// ([`RuleRoles::scores`], computed once per round by the caller), within the first `roles`
    /// roles of [`Role::set`].
    fn roles(
        &mut self,
        ctx: &DecisionContext<'_>,
        intents: &[GoalId],
        scores: &[Real],
        roles: usize,
    ) -> Vec<Role>;

    /// Called at the start of every episode with its seed (a seeded selector restarts its stream).
    fn reset(&mut self, _seed: u64) {}
}

/// Uniformly random roles (`policy.roles_from = "random"`): each agent's role drawn from the
/// first `roles` roles of [`Role::set`] every round, from the episode's `Stream::Policy`
/// substream [`RandomRoles::STREAM_INDEX`], so an episode's roles depend on its seed alone.
#[derive(Clone, Debug)]
pub struct RandomRoles {
    rng: Rng,
}

impl RandomRoles {
    /// The substream index of the role draws within `Stream::Policy` ("ROLE"; the local LLM's
    /// sampling streams have bit 63 set, so the two never meet).
    pub const STREAM_INDEX: u64 = 0x524f_4c45;

    /// Roles drawn from episode `seed`'s stream.
    pub fn new(seed: u64) -> Self {
        Self { rng: substream(seed, Stream::Policy, Self::STREAM_INDEX) }
    }
}

impl Default for RandomRoles {
    fn default() -> Self {
        Self::new(0)
    }
}

impl RoleSelector for RandomRoles {
    fn roles(&mut self, ctx: &DecisionContext<'_>, _: &[GoalId], _: &[Real], roles: usize) -> Vec<Role> {
        let set = Role::set(roles);
        (0..ctx.observations.len()).map(|_| set[self.rng.random_range(0..set.len())]).collect()
    }

    fn reset(&mut self, seed: u64) {
        *self = Self::new(seed);
    }
}

/// The rules reasoner's role rule (the default role source; the alternative to RMIX).
#[derive(Clone, Debug, Default)]
pub struct RuleRoles {
    reasoner: RulesReasoner,
}

impl RuleRoles {
    /// With the reasoner whose scores rank the intents.
    pub fn new(reasoner: RulesReasoner) -> Self {
        Self { reasoner }
    }

    /// The rules score of every agent's intent.
    pub fn scores(&self, ctx: &DecisionContext<'_>, intents: &[GoalId]) -> Vec<Real> {
        ctx.observations
            .iter()
            .zip(intents)
            .map(|(o, &g)| self.reasoner.score(o, g, ctx.goal_points, ctx.half_width))
            .collect()
    }
}

impl RoleSelector for RuleRoles {
    fn roles(&mut self, ctx: &DecisionContext<'_>, _: &[GoalId], scores: &[Real], roles: usize) -> Vec<Role> {
        rank_roles(&self.reasoner, ctx, scores, roles)
    }
}

/// Roles by the rank of `scores[i]` among the agents in reach (shared with the rules policy).
pub(crate) fn rank_roles(
    reasoner: &RulesReasoner,
    ctx: &DecisionContext<'_>,
    scores: &[Real],
    roles: usize,
) -> Vec<Role> {
    let obs = ctx.observations;
    (0..obs.len())
        .map(|i| {
            let reach = &ctx.reach[i];
            let others: Vec<Real> = reach.iter().map(|&j| scores[j]).collect();
            let closest = obs[i].pursuer.is_some_and(|e| {
                let d = (obs[i].position - e.position).norm();
                reach.iter().all(|&j| (obs[j].position - e.position).norm() > d)
            });
            reasoner.role(scores[i], &others, roles, closest)
        })
        .collect()
}

/// The nearest neighbour with a valid intent among those `pick` accepts (ties to the lower index).
fn nearest(me: Vec2, neighbours: &[NeighbourView], pick: impl Fn(&NeighbourView) -> bool) -> Option<GoalId> {
    neighbours
        .iter()
        .filter(|n| n.intent.is_some() && pick(n))
        .min_by(|a, b| {
            (a.position - me).norm().total_cmp(&(b.position - me).norm()).then(a.agent.cmp(&b.agent))
        })
        .and_then(|n| n.intent)
}

/// The final goal of an agent of `role` at `me` whose deciding answer was unusable: its own
/// intent `own`, or a leader's intent from `neighbours` (only neighbours with a valid intent count).
pub fn role_fallback(role: Role, own: GoalId, me: Vec2, neighbours: &[NeighbourView]) -> (GoalId, Fallback) {
    let mine = (own, Fallback::OwnIntent);
    match role {
        Role::Commander | Role::Decoy => mine,
        Role::Coordinator => {
            nearest(me, neighbours, |n| n.role == Role::Commander).map_or(mine, |g| (g, Fallback::Commander))
        }
        Role::Executor => nearest(me, neighbours, |n| n.role == Role::Commander)
            .or_else(|| nearest(me, neighbours, |n| n.role == Role::Coordinator))
            .map_or(mine, |g| (g, Fallback::Leader)),
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::math::vec2;

    fn n(agent: usize, x: Real, intent: Option<GoalId>, role: Role) -> NeighbourView {
        NeighbourView { agent, position: vec2(x, 0.0), velocity: Vec2::zeros(), intent, role, score: 0.0 }
    }

    #[test]
    fn the_papers_fallbacks_by_role() {
        let me = Vec2::zeros();
        let hood = [
            n(1, 2.0, Some(4), Role::Coordinator),
            n(2, 1.0, Some(6), Role::Commander),
            n(3, 0.5, Some(8), Role::Executor),
        ];
        assert_eq!(role_fallback(Role::Commander, 0, me, &hood), (0, Fallback::OwnIntent));
        assert_eq!(role_fallback(Role::Coordinator, 0, me, &hood), (6, Fallback::Commander));
        assert_eq!(role_fallback(Role::Executor, 0, me, &hood), (6, Fallback::Leader));
        assert_eq!(role_fallback(Role::Decoy, 0, me, &hood), (0, Fallback::OwnIntent));
        // Without a Commander: the Coordinator keeps its own, the Executor follows the Coordinator.
        let no_cmd = [n(1, 2.0, Some(4), Role::Coordinator), n(3, 0.5, Some(8), Role::Executor)];
        assert_eq!(role_fallback(Role::Coordinator, 0, me, &no_cmd), (0, Fallback::OwnIntent));
        assert_eq!(role_fallback(Role::Executor, 0, me, &no_cmd), (4, Fallback::Leader));
        // A leader whose own intent was unusable is not followed.
        let invalid = [n(2, 1.0, None, Role::Commander)];
        assert_eq!(role_fallback(Role::Executor, 0, me, &invalid), (0, Fallback::OwnIntent));
        assert_eq!(role_fallback(Role::Executor, 0, me, &[]), (0, Fallback::OwnIntent));
    }

    #[test]
    fn the_nearest_commander_wins() {
        let hood = [n(5, 3.0, Some(1), Role::Commander), n(2, -1.0, Some(2), Role::Commander)];
        assert_eq!(role_fallback(Role::Coordinator, 0, Vec2::zeros(), &hood), (2, Fallback::Commander));
    }
}
