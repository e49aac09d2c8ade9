//! The per-step reward components F, N, C, E, K and their weighted total, as CIHRL defines them
//! (TNNLS 2025, Appendix A, Eqs. 15-22), which RALLY adopts.
//!
//! Each term is a pure function of the quantities it is defined on, so tests can check it on a
//! hand-built scene; [`crate::env::SwarmEnv`] gathers those quantities every step.

use serde::{Deserialize, Serialize};

use crate::math::{Real, Vec2};
use crate::world::Target;

use super::config::{AgentSum, EnemyForm, RewardWeights};

/// The five reward components of one step (or their sums over an episode).
#[derive(Clone, Copy, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct RewardTerms {
    /// Formation F: sum over formations of the Hausdorff distance to the ideal shape, in m, less
    /// the formation lag times the previous step's F (Eq. 15).
    pub formation: Real,
    /// Navigation N: urgency-weighted distances in m, every agent to every active target (Eq. 16)
    /// or each agent to its own goal.
    pub navigation: Real,
    /// Completion C: sum over targets of urgency x the members of the formations covering it (Eq. 17-18).
    pub completion: Real,
    /// Enemy E (Eq. 20) as `reward.enemy_form` / `enemy_agents` read it: by default the share of
    /// the agents within the enemy radius; with depth, max(enemy_radius - distance, 0) in m.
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

    /// Every component times its weight (all >= 0 for non-negative components).
    pub fn weighted(&self, w: &RewardWeights) -> RewardTerms {
        RewardTerms {
            formation: w.formation * self.formation,
            navigation: w.navigation * self.navigation,
            completion: w.completion * self.completion,
            enemy: w.enemy * self.enemy,
            collision: w.collision * self.collision,
        }
    }

    /// Every component times `s`.
    pub fn scaled(&self, s: Real) -> RewardTerms {
        RewardTerms {
            formation: self.formation * s,
            navigation: self.navigation * s,
            completion: self.completion * s,
            enemy: self.enemy * s,
            collision: self.collision * s,
        }
    }
}

/// N of CIHRL Eq. 16: sum_i sum_T kappa_T |p_i - p_T| over the active targets, in m.
pub fn navigation_all_targets(positions: &[Vec2], targets: &[Target]) -> Real {
    positions.iter().map(|p| targets.iter().map(|t| t.urgency * (p - t.position).norm()).sum::<Real>()).sum()
}

/// N of CIHRL Eq. 16 with the target sum averaged: sum_i (1/|T|) sum_T kappa_T |p_i - p_T| over
/// the active targets, in m (0 without an active target).
pub fn navigation_all_targets_mean(positions: &[Vec2], targets: &[Target]) -> Real {
    match targets.len() {
        0 => 0.0,
        n => navigation_all_targets(positions, targets) / n as Real,
    }
}

/// N to the own goal: sum_i kappa_{g_i} |p_i - p_{g_i}|, in m, where `urgency[i]` is kappa of
/// agent i's goal.
pub fn navigation_own_goal(positions: &[Vec2], goal_points: &[Vec2], urgency: &[Real]) -> Real {
    positions.iter().zip(goal_points).zip(urgency).map(|((p, g), k)| k * (p - g).norm()).sum()
}

/// F of CIHRL Eq. 15, R_f(t) = -sum_k HD_k - w_l R_f(t-1) with F = -R_f: `hausdorff_sum - lag *
/// previous`, where `previous` is F(t-1) (0 at the first step).
pub fn lagged_formation(hausdorff_sum: Real, previous: Real, lag: Real) -> Real {
    hausdorff_sum - lag * previous
}

/// E = sum_i max(radius - |p_i - p_e|, 0): [`enemy_term_of`] with depth, summed.
pub fn enemy_term(positions: &[Vec2], pursuer: Vec2, radius: Real) -> Real {
    enemy_term_of(positions, pursuer, radius, EnemyForm::Depth, AgentSum::Sum)
}

/// E of CIHRL Eq. 20 in any of its readings: each agent's share is its depth inside the enemy
/// radius, max(radius - |p_i - p_e|, 0) in m, or the indicator [|p_i - p_e| < radius]; the shares
/// are summed or averaged over the agents (0 for no agent).
pub fn enemy_term_of(
    positions: &[Vec2],
    pursuer: Vec2,
    radius: Real,
    form: EnemyForm,
    agents: AgentSum,
) -> Real {
    let share = |p: &Vec2| {
        let d = (p - pursuer).norm();
        match form {
            EnemyForm::Depth => (radius - d).max(0.0),
            EnemyForm::Indicator => Real::from(u8::from(d < radius)),
        }
    };
    let sum: Real = positions.iter().map(share).sum();
    match agents {
        AgentSum::Sum => sum,
        AgentSum::Mean => sum / positions.len().max(1) as Real,
    }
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
        // 0.5 x 5 m + 1.0 x 0 m.
        assert!((navigation_own_goal(&p, &g, &[0.5, 1.0]) - 2.5).abs() < 1e-12);
        assert!((enemy_term(&p, vec2(0.0, 1.5), 2.0) - 0.5).abs() < 1e-12);
        // Two targets at (0, 0) with urgency 0.5 and at (3, 0) with urgency 1: agent 0 is 5 m and
        // 4 m away, agent 1 is 0 m and 3 m away: 0.5 x 5 + 4 + 0 + 3 = 9.5.
        let t = [
            Target { goal: 0, position: vec2(0.0, 0.0), urgency: 0.5 },
            Target { goal: 1, position: vec2(3.0, 0.0), urgency: 1.0 },
        ];
        assert!((navigation_all_targets(&p, &t) - 9.5).abs() < 1e-12);
    }

    #[test]
    fn every_reading_of_eq_16_and_eq_20_by_hand() {
        // Agents 0.5 m and 1.5 m from the pursuer, a third 3 m away (outside the 2 m radius).
        let p = [vec2(0.5, 0.0), vec2(-1.5, 0.0), vec2(0.0, 3.0)];
        let e = vec2(0.0, 0.0);
        let of = |f, a| enemy_term_of(&p, e, 2.0, f, a);
        assert!((of(EnemyForm::Depth, AgentSum::Sum) - 2.0).abs() < 1e-12); // 1.5 + 0.5
        assert!((of(EnemyForm::Depth, AgentSum::Mean) - 2.0 / 3.0).abs() < 1e-12);
        assert_eq!(of(EnemyForm::Indicator, AgentSum::Sum), 2.0);
        assert!((of(EnemyForm::Indicator, AgentSum::Mean) - 2.0 / 3.0).abs() < 1e-12);
        // Exactly on the radius is outside (d < radius), for both forms.
        assert_eq!(enemy_term_of(&[vec2(2.0, 0.0)], e, 2.0, EnemyForm::Indicator, AgentSum::Sum), 0.0);
        assert_eq!(enemy_term_of(&[], e, 2.0, EnemyForm::Indicator, AgentSum::Mean), 0.0);
        // Targets (0, 0) at urgency 0.5 and (3, 0) at 1; one agent at (3, 4): 0.5 x 5 + 1 x 4 =
        // 6.5 summed over the targets, 3.25 as their mean.
        let t = [
            Target { goal: 0, position: vec2(0.0, 0.0), urgency: 0.5 },
            Target { goal: 1, position: vec2(3.0, 0.0), urgency: 1.0 },
        ];
        let a = [vec2(3.0, 4.0)];
        assert!((navigation_all_targets(&a, &t) - 6.5).abs() < 1e-12);
        assert!((navigation_all_targets_mean(&a, &t) - 3.25).abs() < 1e-12);
        assert_eq!(navigation_all_targets_mean(&a, &[]), 0.0);
    }

    #[test]
    fn the_formation_lag_subtracts_a_share_of_the_last_step() {
        // HD sums 1.0, 1.0, 0.2 with w_l = 0.3: F = 1.0, 1.0 - 0.3 = 0.7, 0.2 - 0.21 = -0.01.
        let f1 = lagged_formation(1.0, 0.0, 0.3);
        let f2 = lagged_formation(1.0, f1, 0.3);
        let f3 = lagged_formation(0.2, f2, 0.3);
        assert_eq!(f1, 1.0);
        assert!((f2 - 0.7).abs() < 1e-12);
        assert!((f3 + 0.01).abs() < 1e-12);
        // A constant HD sum h settles at h / (1 + w_l).
        let mut f = 0.0;
        for _ in 0..200 {
            f = lagged_formation(1.3, f, 0.3);
        }
        assert!((f - 1.0).abs() < 1e-12);
        assert_eq!(lagged_formation(0.8, 5.0, 0.0), 0.8);
    }
}
