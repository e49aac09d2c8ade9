//! The per-step reward components F, N, C, E, K (all >= 0) and their weighted total.
//!
//! Each term is a pure function of the quantities it is defined on, so tests can check it on a
//! hand-built scene; [`crate::env::SwarmEnv`] gathers those quantities every step.

use serde::{Deserialize, Serialize};

use crate::math::{Real, Vec2};

use super::config::RewardWeights;

/// The five reward components of one step (or their sums over an episode).
#[derive(Clone, Copy, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct RewardTerms {
    /// Formation F: sum over formations of the Hausdorff distance to the ideal shape, in m.
    pub formation: Real,
    /// Navigation N: sum over agents of urgency x distance to goal / arena half width.
    pub navigation: Real,
    /// Completion C: sum over covered targets of urgency x covering members.
    pub completion: Real,
    /// Enemy E: sum over agents of max(enemy_radius - distance to pursuer, 0), in m.
    pub enemy: Real,
    /// Collision K: sum over agents of the piecewise clearance penalty.
    pub collision: Real,
}

impl RewardTerms {
    /// R = -w_f F - w_n N + w_c C - w_e E - w_k K.
    pub fn total(&self, w: &RewardWeights) -> Real {
        -w.formation * self.formation - w.navigation * self.navigation + w.completion * self.completion
            - w.enemy * self.enemy
            - w.collision * self.collision
    }

    /// Component-wise sum.
    pub fn add(&mut self, o: &RewardTerms) {
        self.formation += o.formation;
        self.navigation += o.navigation;
        self.completion += o.completion;
        self.enemy += o.enemy;
        self.collision += o.collision;
    }
}

/// N = sum_i kappa_{g_i} |p_i - p_{g_i}| / half_width, where `urgency[i]` is kappa of agent i's goal.
pub fn navigation_term(positions: &[Vec2], goal_points: &[Vec2], urgency: &[Real], half_width: Real) -> Real {
    positions.iter().zip(goal_points).zip(urgency).map(|((p, g), k)| k * (p - g).norm() / half_width).sum()
}

/// E = sum_i max(radius - |p_i - p_e|, 0).
pub fn enemy_term(positions: &[Vec2], pursuer: Vec2, radius: Real) -> Real {
    positions.iter().map(|p| (radius - (p - pursuer).norm()).max(0.0)).sum()
}

/// The collision penalty of one agent whose closest obstacle, agent or wall is `d` m away
/// (surface to surface): 24 (0.2 - d) + 3 if d < 0.2, 8 (0.5 - d) + 1 if d < 0.5, else 0.
pub fn collision_penalty(d: Real) -> Real {
    if d < 0.2 {
        24.0 * (0.2 - d) + 3.0
    } else if d < 0.5 {
        8.0 * (0.5 - d) + 1.0
    } else {
        0.0
    }
}

/// K = sum_i collision_penalty(d_i).
pub fn collision_term(clearances: &[Real]) -> Real {
    clearances.iter().map(|&d| collision_penalty(d)).sum()
}

/// C = sum over covering formations of kappa_T x members (`covers` holds (kappa_T, members)).
pub fn completion_term(covers: &[(Real, usize)]) -> Real {
    covers.iter().map(|&(k, m)| k * m as Real).sum()
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::math::vec2;

    #[test]
    fn collision_penalty_tiers_by_hand() {
        assert_eq!(collision_penalty(0.0), 24.0 * 0.2 + 3.0);
        assert!((collision_penalty(0.1) - 5.4).abs() < 1e-12);
        assert!((collision_penalty(0.3) - 2.6).abs() < 1e-12);
        assert_eq!(collision_penalty(0.5), 0.0);
        // The tiers meet with a jump at 0.2 (3 vs 3.4): the paper's piecewise form.
        assert!((collision_penalty(0.2) - 3.4).abs() < 1e-12);
    }

    #[test]
    fn weighted_total_matches_the_paper_weights() {
        let t = RewardTerms { formation: 1.0, navigation: 2.0, completion: 3.0, enemy: 0.5, collision: 0.25 };
        let w = RewardWeights::default();
        assert!((t.total(&w) - (-15.0 - 8.0 + 30.0 - 50.0 - 25.0)).abs() < 1e-12);
    }

    #[test]
    fn navigation_and_enemy_by_hand() {
        let p = [vec2(3.0, 4.0), vec2(0.0, 0.0)];
        let g = [vec2(0.0, 0.0), vec2(0.0, 0.0)];
        assert!((navigation_term(&p, &g, &[0.5, 1.0], 10.0) - 0.25).abs() < 1e-12);
        assert!((enemy_term(&p, vec2(0.0, 1.5), 2.0) - 0.5).abs() < 1e-12);
    }
}
