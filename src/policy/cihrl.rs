//! [`CihrlPolicy`]: the homogeneous MARL baseline (CIHRL-style): no LLM, no roles; every agent
//! picks its goal g_i = argmax_g Q_i(o_i, own goal, neighbours' goals, g) with one shared
//! network trained by the same value-decomposition trainer as RMIX (`rally train-cihrl`).
//! Neighbour intents are the goals the agents in reach fly to (the messages they broadcast).

use rand::RngExt;

use crate::rng::Rng;
use crate::world::GoalId;

use super::qnet::{FeatureScale, QNet, argmax};
use super::{Decision, DecisionContext, HighLevelPolicy};

/// The `cihrl` policy.
#[derive(Clone)]
pub struct CihrlPolicy {
    net: QNet,
    scale: FeatureScale,
    epsilon: f64,
    rng: Option<Rng>,
    features: Vec<f32>,
}

impl CihrlPolicy {
    /// Greedy goals from `net`.
    pub fn new(net: QNet, scale: FeatureScale) -> Self {
        Self { net, scale, epsilon: 0.0, rng: None, features: Vec::new() }
    }

    /// Epsilon-greedy goals drawing from `rng` (training).
    pub fn exploring(mut self, epsilon: f64, rng: Rng) -> Self {
        self.epsilon = epsilon;
        self.rng = Some(rng);
        self
    }
}

impl HighLevelPolicy for CihrlPolicy {
    fn name(&self) -> &str {
        "cihrl"
    }

    fn decide(&mut self, ctx: &DecisionContext<'_>) -> Vec<Decision> {
        let obs = ctx.observations;
        let spec = *self.net.spec();
        self.features.clear();
        for (i, o) in obs.iter().enumerate() {
            let heard: Vec<GoalId> = ctx.reach[i].iter().map(|&j| obs[j].goal).collect();
            spec.encode(o, &self.scale, o.goal, &heard, &mut self.features);
        }
        let fits = spec.goals == ctx.goal_points.len() && obs.iter().all(|o| o.rays.len() == spec.rays);
        let q = if fits { self.net.q_values(&self.features, obs.len()).ok() } else { None };
        (0..obs.len())
            .map(|i| {
                let eps = self.epsilon;
                let explore = self.rng.as_mut().filter(|_| eps > 0.0).and_then(|rng| {
                    (rng.random::<f64>() < eps).then(|| rng.random_range(0..ctx.goal_points.len()))
                });
                let goal = match (explore, &q) {
                    (Some(g), _) => g,
                    (None, Some(q)) => argmax(&q[i]),
                    // A network that does not fit (the factory refuses those) keeps the goal.
                    (None, None) => obs[i].goal,
                };
                Decision::goal_only(goal)
            })
            .collect()
    }
}
