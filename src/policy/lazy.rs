//! Two policies that do not try, kept as named baselines so that anyone can check that the
//! reward does not pay for them (issue 33, "no lazy optimum"):
//!
//! - [`NearestGridPolicy`] (`nearest-grid`): every agent goes to the grid point nearest to where
//!   it is at the first decision of the episode and stays there, whatever the targets do;
//! - [`FleePolicy`] (`flee`): every agent goes to the grid point farthest from the pursuer as it
//!   sees it (its own o_i), ignoring the targets; an agent that does not see the pursuer keeps
//!   its goal.
//!
//! Both read only o_i and are deterministic (ties go to the lower goal index).

use crate::math::Vec2;
use crate::world::GoalId;

use super::{Decision, DecisionContext, HighLevelPolicy};

/// The goal whose point is best by `key` (smallest), ties to the lower index; 0 for no points.
fn best_goal(points: &[Vec2], key: impl Fn(Vec2) -> f64) -> GoalId {
    let mut best = (0, f64::INFINITY);
    for (g, p) in points.iter().enumerate() {
        let k = key(*p);
        if k < best.1 {
            best = (g, k);
        }
    }
    best.0
}

/// The `nearest-grid` policy.
#[derive(Clone, Debug, Default)]
pub struct NearestGridPolicy {
    /// Each agent's goal, fixed at the first decision of the episode.
    goals: Vec<GoalId>,
}

impl HighLevelPolicy for NearestGridPolicy {
    fn name(&self) -> &str {
        "nearest-grid"
    }

    fn reset(&mut self, _seed: u64) {
        self.goals.clear();
    }

    fn decide(&mut self, ctx: &DecisionContext<'_>) -> Vec<Decision> {
        let obs = ctx.observations;
        if self.goals.len() != obs.len() {
            self.goals =
                obs.iter().map(|o| best_goal(ctx.goal_points, |p| (p - o.position).norm())).collect();
        }
        self.goals.iter().map(|&g| Decision::goal_only(g)).collect()
    }
}

/// The `flee` policy.
#[derive(Clone, Copy, Debug, Default)]
pub struct FleePolicy;

impl HighLevelPolicy for FleePolicy {
    fn name(&self) -> &str {
        "flee"
    }

    fn decide(&mut self, ctx: &DecisionContext<'_>) -> Vec<Decision> {
        ctx.observations
            .iter()
            .map(|o| {
                let goal = match o.pursuer {
                    Some(e) => best_goal(ctx.goal_points, |p| -(p - e.position).norm()),
                    None => o.goal,
                };
                Decision::goal_only(goal)
            })
            .collect()
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::env::{Observation, PursuerSighting};
    use crate::math::vec2;

    fn ctx<'a>(obs: &'a [Observation], reach: &'a [Vec<usize>], points: &'a [Vec2]) -> DecisionContext<'a> {
        DecisionContext {
            step: 0,
            observations: obs,
            reach,
            goal_points: points,
            max_formation: 8,
            min_formation: 3,
            half_width: 10.0,
            state: &[],
        }
    }

    fn grid() -> Vec<Vec2> {
        [-8.0, 0.0, 8.0].iter().flat_map(|&y| [-8.0, 0.0, 8.0].map(|x| vec2(x, y))).collect()
    }

    #[test]
    fn nearest_grid_keeps_the_first_nearest_point() {
        let points = grid();
        let mut obs = vec![
            Observation { position: vec2(1.0, -0.5), ..Observation::default() },
            Observation { position: vec2(5.0, 6.0), ..Observation::default() },
        ];
        let reach = vec![vec![], vec![]];
        let mut p = NearestGridPolicy::default();
        // (1, -0.5) is nearest (0, 0) = goal 4; (5, 6) nearest (8, 8) = goal 8.
        let goals = |d: Vec<Decision>| d.iter().map(|d| d.goal).collect::<Vec<_>>();
        assert_eq!(goals(p.decide(&ctx(&obs, &reach, &points))), [4, 8]);
        // It stays, even when an agent has been pushed nearer another point ...
        obs[0].position = vec2(-7.0, -7.0);
        assert_eq!(goals(p.decide(&ctx(&obs, &reach, &points))), [4, 8]);
        // ... until the next episode.
        p.reset(1);
        assert_eq!(goals(p.decide(&ctx(&obs, &reach, &points))), [0, 8]);
    }

    #[test]
    fn flee_takes_the_point_farthest_from_the_pursuer_it_sees() {
        let points = grid();
        let seen = |x, y| Some(PursuerSighting { position: vec2(x, y), velocity: vec2(0.0, 0.0) });
        let obs = vec![
            Observation { pursuer: seen(7.0, 7.5), goal: 4, ..Observation::default() },
            Observation { pursuer: seen(-1.0, 8.0), goal: 4, ..Observation::default() },
            Observation { pursuer: None, goal: 5, ..Observation::default() },
        ];
        let reach = vec![vec![], vec![], vec![]];
        let d = FleePolicy.decide(&ctx(&obs, &reach, &points));
        // From (7, 7.5) the farthest point is (-8, -8) = 0; from (-1, 8) it is (8, -8) = 2; unseen keeps 5.
        assert_eq!(d.iter().map(|d| d.goal).collect::<Vec<_>>(), [0, 2, 5]);
    }
}
