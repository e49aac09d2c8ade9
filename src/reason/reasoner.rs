//! The rules reasoner: the prompts' chain-of-thought rules (threat, urgency, distance, cluster
//! size) applied deterministically, writing the same sentences an LLM is asked for. Policy logic:
//! the `rules` policy and the role rule call it directly, and the `rules` backend of the LLM
//! service (`llm/rules.rs`) answers every stage with it.
//!
//! Stage 1 ([`RulesReasoner::intent`]) sees only o_i. Stage 2 ([`RulesReasoner::consensus`]) sees
//! o_i plus what the agents in reach said (z_i, [`NeighbourView`]) and applies the role rules: a
//! Commander keeps its intent, a Coordinator follows the best Commander in reach, an Executor
//! follows the goal most backed by Commanders and Coordinators; non-Commanders then join a goal
//! that can form a cluster of `min_formation` when theirs cannot. A Decoy leads the pursuer away
//! from the team. Pure functions of their inputs: no clock, no randomness.

use crate::check::config_section;
use serde::{Deserialize, Serialize};

use crate::decision::{Role, Stage};
use crate::env::Observation;
use crate::math::{Real, Vec2};
use crate::world::GoalId;

use super::sentence::{intent_sentence, recommend_sentence};

config_section! {
    /// Scoring weights of the rules reasoner (dimensionless; scores compare goals of one agent).
    #[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
    #[serde(default, deny_unknown_fields)]
    pub struct RulesConfig {
        /// Weight of the goal's urgency (0 for goals that are not active targets).
        pub urgency_weight: Real = 1.0 => non_negative,
        /// Weight of the distance to the goal, per arena width.
        pub distance_weight: Real = 0.6 => non_negative,
        /// Weight of the pursuer threat on the goal and on the way there.
        pub threat_weight: Real = 1.5 => non_negative,
        /// The pursuer threatens goals and paths within this distance, in m.
        pub threat_radius: Real = 4.0 => positive,
        /// Hysteresis of stage 1: an agent keeps the goal it flies to unless another goal scores
        /// more than this much higher or the pursuer threatens it (score units; 0 = always the
        /// best-scored goal; a negative margin would act as 0, the margin only ever keeps a goal).
        pub switch_margin: Real = 0.0 => non_negative,
    }
}

/// An agent's stage-1 result.
#[derive(Clone, Debug, PartialEq)]
pub struct Intent {
    /// The intended goal g'_i.
    pub goal: GoalId,
    /// Its score (higher is better); neighbours compare these.
    pub score: Real,
    /// The priority phrase of the sentence.
    pub priority: &'static str,
    /// "My priority is P, next target point is [x, y]".
    pub text: String,
}

/// What a neighbour says after stage 1, as z_i describes it: (p_j, v_j, g'_j, k_j) and its
/// rules score. The one neighbour message of a round: the prompts show it, the reasoner and the
/// role fallbacks read it.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct NeighbourView {
    /// Its index.
    pub agent: usize,
    /// Position, in m.
    pub position: Vec2,
    /// Velocity, in m/s.
    pub velocity: Vec2,
    /// Its initial intent g'_j, `None` when its stage-1 answer was not usable.
    pub intent: Option<GoalId>,
    /// Its role k_j.
    pub role: Role,
    /// The rules score of its intent (what the rules reasoner ranks by; not shown to an LLM).
    pub score: Real,
}

/// One call of a decision round: what one agent is asked (the LLM service sends it to a
/// backend; the rules reasoner's answer and chain of thought read it).
#[derive(Clone, Debug, PartialEq)]
pub struct Ask {
    /// Which call.
    pub stage: Stage,
    /// The agent asking (0 for the central call).
    pub agent: usize,
    /// Its role (stage 2 and one-stage).
    pub role: Option<Role>,
    /// Its initial intent and that intent's rules score (stage 2); `None` goal when unusable.
    pub intent: Option<(Option<GoalId>, Real)>,
    /// z_i's neighbours (stage 2).
    pub neighbours: Vec<NeighbourView>,
}

impl Ask {
    /// A call with only a stage and an agent.
    pub fn new(stage: Stage, agent: usize) -> Self {
        Self { stage, agent, role: None, intent: None, neighbours: Vec::new() }
    }
}

/// A neighbour whose intent is known (the consensus reads only these).
struct Heard {
    agent: usize,
    intent: GoalId,
    role: Role,
    score: Real,
}

/// The deterministic reasoner.
#[derive(Clone, Debug, Default)]
pub struct RulesReasoner {
    cfg: RulesConfig,
}

/// Distance from `q` to the segment `a`-`b`.
fn point_segment_distance(q: Vec2, a: Vec2, b: Vec2) -> Real {
    let ab = b - a;
    let t =
        if ab.norm_squared() > 0.0 { ((q - a).dot(&ab) / ab.norm_squared()).clamp(0.0, 1.0) } else { 0.0 };
    (q - (a + ab * t)).norm()
}

impl RulesReasoner {
    /// A reasoner with the given weights.
    pub fn new(cfg: RulesConfig) -> Self {
        Self { cfg }
    }

    /// Threat of the seen pursuer to going to `g`: closeness of the pursuer to the goal and to the
    /// straight path, amplified by how fast it closes in on the agent. In [0, 2].
    pub fn threat(&self, o: &Observation, g: Vec2) -> Real {
        let Some(e) = o.pursuer else { return 0.0 };
        let r = self.cfg.threat_radius.max(1e-9);
        let at_goal = (1.0 - (g - e.position).norm() / r).max(0.0);
        let on_path = 0.5 * (1.0 - point_segment_distance(e.position, o.position, g) / r).max(0.0);
        let to_me = o.position - e.position;
        let closing =
            if to_me.norm() > 1e-9 { (e.velocity.dot(&to_me) / to_me.norm()).max(0.0) } else { 0.0 };
        at_goal.max(on_path) * (1.0 + closing.min(1.0))
    }

    /// Score of goal `g` for the agent observing `o`.
    pub fn score(&self, o: &Observation, g: GoalId, grid: &[Vec2], half_width: Real) -> Real {
        let p = grid[g];
        let urgency = o.targets.iter().find(|t| t.goal == g).map_or(0.0, |t| t.urgency);
        let dist = (p - o.position).norm() / (2.0 * half_width);
        self.cfg.urgency_weight * urgency
            - self.cfg.distance_weight * dist
            - self.cfg.threat_weight * self.threat(o, p)
    }

    /// Stage 1: the best goal by score (ties to the lower index) and its sentence; the goal the
    /// agent flies to stays unless the best beats it by more than `switch_margin` or the pursuer
    /// threatens it.
    pub fn intent(&self, o: &Observation, grid: &[Vec2], half_width: Real) -> Intent {
        let mut best = (0, Real::NEG_INFINITY);
        for g in 0..grid.len() {
            let s = self.score(o, g, grid, half_width);
            if s > best.1 {
                best = (g, s);
            }
        }
        // A goal the pursuer threatens is never kept for the margin's sake.
        if self.cfg.switch_margin > 0.0
            && o.goal < grid.len()
            && o.goal != best.0
            && self.threat(o, grid[o.goal]) == 0.0
        {
            let keep = self.score(o, o.goal, grid, half_width);
            if keep >= best.1 - self.cfg.switch_margin {
                best = (o.goal, keep);
            }
        }
        let (goal, score) = best;
        let threat = self.threat(o, grid[goal]);
        let urgent = o.targets.iter().any(|t| t.goal == goal);
        let priority = if o.pursuer.is_some()
            && threat == 0.0
            && o.targets.iter().any(|t| self.threat(o, t.position) > 0.0)
        {
            "evading the enemy"
        } else if urgent {
            "the most urgent target"
        } else {
            "the nearest safe point"
        };
        Intent { goal, score, priority, text: intent_sentence(priority, grid[goal]) }
    }

    /// The role of an agent from its intent score and its neighbours' (rank 0 leads), within the
    /// role set of `roles` roles. `closest_to_pursuer` marks the agent nearest the seen pursuer.
    pub fn role(&self, own: Real, others: &[Real], roles: usize, closest_to_pursuer: bool) -> Role {
        let rank = others.iter().filter(|&&s| s > own).count();
        let m = others.len() + 1;
        match roles {
            0 | 1 => Role::Executor,
            2 => {
                if rank == 0 {
                    Role::Commander
                } else {
                    Role::Executor
                }
            }
            _ => {
                if roles >= 4 && closest_to_pursuer && m >= 4 && rank != 0 {
                    Role::Decoy
                } else if rank == 0 {
                    Role::Commander
                } else if rank < 1 + (m - 1) / 2 {
                    Role::Coordinator
                } else {
                    Role::Executor
                }
            }
        }
    }

    /// Stage 2: the consensus goal of an agent with intent `own` and role `role` after hearing
    /// `neighbours` (those without a usable intent are not heard), and its sentence.
    pub fn consensus(
        &self,
        own: &Intent,
        role: Role,
        neighbours: &[NeighbourView],
        grid: &[Vec2],
        min_formation: usize,
    ) -> (GoalId, String) {
        let msgs: Vec<Heard> = neighbours
            .iter()
            .filter_map(|n| Some(Heard { agent: n.agent, intent: n.intent?, role: n.role, score: n.score }))
            .collect();
        let support = |g: GoalId| usize::from(own.goal == g) + msgs.iter().filter(|m| m.intent == g).count();
        let best_of = |pred: &dyn Fn(&Heard) -> bool| {
            msgs.iter().filter(|m| pred(m)).fold(None::<&Heard>, |b, m| match b {
                Some(b) if b.score > m.score || (b.score == m.score && b.agent < m.agent) => Some(b),
                _ => Some(m),
            })
        };
        let mut goal = match role {
            Role::Commander => own.goal,
            Role::Coordinator => best_of(&|m| m.role == Role::Commander).map_or(own.goal, |m| m.intent),
            Role::Executor => {
                // The goal most backed by leaders; ties to the best-scored leader.
                let leaders = |m: &Heard| matches!(m.role, Role::Commander | Role::Coordinator);
                let backing = |g: GoalId| msgs.iter().filter(|m| leaders(m) && m.intent == g).count();
                best_of(&|m| {
                    leaders(m) && msgs.iter().all(|n| !leaders(n) || backing(n.intent) <= backing(m.intent))
                })
                .map_or(own.goal, |m| m.intent)
            }
            Role::Decoy => {
                // Away from the team: the grid point farthest from where the others go.
                let team: Vec<Vec2> = msgs.iter().map(|m| grid[m.intent]).collect();
                let far =
                    |g: GoalId| team.iter().map(|q| (grid[g] - q).norm()).fold(Real::INFINITY, Real::min);
                (0..grid.len()).fold(own.goal, |b, g| if far(g) > far(b) { g } else { b })
            }
        };
        if matches!(role, Role::Coordinator | Role::Executor) && support(goal) < min_formation {
            // Join the most supported goal in reach when it can make a formation and ours cannot.
            if let Some(g) = (0..grid.len())
                .filter(|&g| support(g) >= min_formation)
                .max_by_key(|&g| (support(g), usize::MAX - g))
            {
                goal = g;
            }
        }
        (goal, recommend_sentence(grid[goal]))
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::env::PursuerSighting;
    use crate::math::vec2;
    use crate::world::Target;

    fn grid() -> Vec<Vec2> {
        let v = [-8.0, 0.0, 8.0];
        v.iter().flat_map(|&y| v.iter().map(move |&x| vec2(x, y))).collect()
    }

    fn obs(p: Vec2, targets: &[(GoalId, Real)]) -> Observation {
        let g = grid();
        Observation {
            position: p,
            targets: targets.iter().map(|&(k, u)| Target { goal: k, position: g[k], urgency: u }).collect(),
            ..Observation::default()
        }
    }

    #[test]
    fn picks_the_urgent_target_and_avoids_a_threatened_one() {
        let r = RulesReasoner::default();
        // Targets at (8, 8) (goal 8) and (-8, -8) (goal 0), equally far from the origin.
        let mut o = obs(vec2(0.0, 0.0), &[(8, 1.0), (0, 0.5)]);
        let i = r.intent(&o, &grid(), 10.0);
        assert_eq!(i.goal, 8);
        assert_eq!(i.text, "My priority is the most urgent target, next target point is [8, 8]");
        // The pursuer sits on (8, 8) and comes towards us: go to the other target instead.
        o.pursuer = Some(PursuerSighting { position: vec2(7.0, 7.0), velocity: vec2(-0.5, -0.5) });
        let i = r.intent(&o, &grid(), 10.0);
        assert_eq!(i.goal, 0);
    }

    #[test]
    fn roles_follow_the_ranking() {
        let r = RulesReasoner::default();
        assert_eq!(r.role(1.0, &[0.5, 0.2], 3, false), Role::Commander);
        assert_eq!(r.role(0.5, &[1.0, 0.2], 3, false), Role::Coordinator);
        assert_eq!(r.role(0.2, &[1.0, 0.5], 3, false), Role::Executor);
        assert_eq!(r.role(0.2, &[], 3, false), Role::Commander, "alone, an agent leads itself");
        assert_eq!(r.role(0.5, &[1.0], 1, false), Role::Executor);
        assert_eq!(r.role(0.5, &[1.0], 2, false), Role::Executor);
        assert_eq!(r.role(0.5, &[1.0, 0.1, 0.0], 4, true), Role::Decoy);
    }

    #[test]
    fn followers_adopt_leaders_and_commanders_keep() {
        let r = RulesReasoner::default();
        let g = grid();
        let own = Intent { goal: 0, score: 0.1, priority: "x", text: String::new() };
        let msg = |agent, intent, role, score| NeighbourView {
            agent,
            position: Vec2::zeros(),
            velocity: Vec2::zeros(),
            intent: Some(intent),
            role,
            score,
        };
        let msgs = [msg(1, 8, Role::Commander, 0.9), msg(2, 8, Role::Executor, 0.2)];
        assert_eq!(r.consensus(&own, Role::Commander, &msgs, &g, 3).0, 0);
        let (goal, text) = r.consensus(&own, Role::Coordinator, &msgs, &g, 3);
        assert_eq!(goal, 8);
        assert_eq!(text, "I recommend going to target [8, 8]");
        assert_eq!(r.consensus(&own, Role::Executor, &msgs, &g, 3).0, 8);
        // No leader in reach and no cluster possible: keep the own intent.
        let lone = [msg(3, 2, Role::Executor, 0.0)];
        assert_eq!(r.consensus(&own, Role::Executor, &lone, &g, 3).0, 0);
    }
}
