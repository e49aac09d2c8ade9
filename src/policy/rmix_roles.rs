//! [`RmixRoles`]: the RMIX role choice k_i = argmax_k Q_i(o_i, g'_i, k) in the role seam of the
//! `rally` and `one-stage` policies, epsilon-greedy while training (uniform over the roles with
//! probability epsilon, from the policy's seeded stream).

use crate::decision::Role;
use crate::math::Real;
use crate::rng::Rng;
use crate::world::GoalId;

use super::DecisionContext;
use super::qnet::{FeatureScale, QNet, argmax};
use super::roles::{RoleSelector, RuleRoles};

use rand::RngExt;

/// The role network as a [`RoleSelector`].
#[derive(Clone)]
pub struct RmixRoles {
    net: QNet,
    scale: FeatureScale,
    epsilon: f64,
    rng: Option<Rng>,
    fallback: RuleRoles,
    features: Vec<f32>,
}

impl std::fmt::Debug for RmixRoles {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("RmixRoles").field("spec", self.net.spec()).field("epsilon", &self.epsilon).finish()
    }
}

impl RmixRoles {
    /// Greedy roles from `net` (evaluation).
    pub fn new(net: QNet, scale: FeatureScale, fallback: RuleRoles) -> Self {
        Self { net, scale, epsilon: 0.0, rng: None, fallback, features: Vec::new() }
    }

    /// Epsilon-greedy roles drawing from `rng` (training).
    pub fn exploring(mut self, epsilon: f64, rng: Rng) -> Self {
        self.epsilon = epsilon;
        self.rng = Some(rng);
        self
    }

    /// The network.
    pub fn net(&self) -> &QNet {
        &self.net
    }

    /// Whether the round's observations have the layout the network was trained on.
    fn fits(&self, ctx: &DecisionContext<'_>, roles: usize) -> bool {
        let spec = self.net.spec();
        spec.actions == Role::set(roles).len()
            && spec.goals == ctx.goal_points.len()
            && spec.agents.is_none_or(|n| n == ctx.observations.len())
            && ctx.observations.iter().all(|o| o.rays.len() == spec.rays && o.targets.len() <= spec.targets)
    }
}

impl RoleSelector for RmixRoles {
    fn roles(
        &mut self,
        ctx: &DecisionContext<'_>,
        intents: &[GoalId],
        scores: &[Real],
        roles: usize,
    ) -> Vec<Role> {
        let set = Role::set(roles);
        // The factory refuses networks that do not fit the run; this guards direct use.
        if set.len() == 1 || !self.fits(ctx, roles) {
            return self.fallback.roles(ctx, intents, scores, roles);
        }
        let spec = *self.net.spec();
        self.features.clear();
        for (i, (o, &g)) in ctx.observations.iter().zip(intents).enumerate() {
            let heard: Vec<GoalId> = ctx.reach[i].iter().map(|&j| intents[j]).collect();
            spec.encode(o, &self.scale, g, &heard, &mut self.features);
        }
        let Ok(q) = self.net.q_values(&self.features, intents.len()) else {
            return self.fallback.roles(ctx, intents, scores, roles);
        };
        q.iter()
            .map(|row| {
                let eps = self.epsilon;
                let explore = self
                    .rng
                    .as_mut()
                    .filter(|_| eps > 0.0)
                    .and_then(|rng| (rng.random::<f64>() < eps).then(|| rng.random_range(0..set.len())));
                let pick = explore.unwrap_or_else(|| argmax(row));
                set[pick.min(set.len() - 1)]
            })
            .collect()
    }
}
