//! The candidate goal grid G and the K active target regions with their urgency.
//!
//! Urgency starts at 1 and falls by `urgency_decay` per step per unit of coverage (CIHRL Eq. 19:
//! a covering formation counts its members; which formations cover, and what each counts, is
//! decided by the environment from the controller's grouping, and passed in). At zero the target is completed and resampled to an inactive grid point.

use rand::RngExt;

use crate::math::{Real, Vec2, vec2};
use crate::rng::Rng;

use super::config::TargetConfig;

/// Index of a point of the goal grid G.
pub type GoalId = usize;

/// An active target region.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Target {
    /// Which grid point it sits on.
    pub goal: GoalId,
    /// Its position, in m.
    pub position: Vec2,
    /// Its urgency kappa, in [0, 1].
    pub urgency: Real,
}

/// The goal grid and the active targets, with the stream that resamples them.
#[derive(Clone, Debug)]
pub struct TargetSet {
    grid: Vec<Vec2>,
    active: Vec<Target>,
    decay: Real,
    rng: Rng,
    completed: usize,
}

impl TargetSet {
    /// The grid `xs x ys` (row-major: y outer, x inner) with `cfg.active` distinct targets drawn
    /// uniformly from it by `rng` (the `targets` stream).
    pub fn new(cfg: &TargetConfig, mut rng: Rng) -> Self {
        let grid: Vec<Vec2> = cfg.ys.iter().flat_map(|&y| cfg.xs.iter().map(move |&x| vec2(x, y))).collect();
        let k = cfg.active.min(grid.len());
        let mut active = Vec::with_capacity(k);
        for _ in 0..k {
            let goal = draw_inactive(&grid, &active, &mut rng);
            active.push(Target { goal, position: grid[goal], urgency: 1.0 });
        }
        Self { grid, active, decay: cfg.urgency_decay, rng, completed: 0 }
    }

    /// The goal grid G.
    pub fn grid(&self) -> &[Vec2] {
        &self.grid
    }

    /// The active targets, in slot order (slot k keeps its index when resampled).
    pub fn active(&self) -> &[Target] {
        &self.active
    }

    /// Urgency of grid point `goal` if it is an active target.
    pub fn urgency_of(&self, goal: GoalId) -> Option<Real> {
        self.active.iter().find(|t| t.goal == goal).map(|t| t.urgency)
    }

    /// Targets completed (urgency reached 0) since construction.
    pub fn completed(&self) -> usize {
        self.completed
    }

    /// Applies one step of coverage: active target `k` is covered `covering[k]` times (its
    /// covering members, or formations, as [`super::DecayPer`] says).
    ///
    /// Returns how many targets completed this step. A completed target is replaced by an
    /// inactive grid point (never one of the currently active ones) with urgency 1.
    pub fn apply_coverage(&mut self, covering: &[usize]) -> usize {
        debug_assert_eq!(covering.len(), self.active.len());
        let mut done = 0;
        for k in 0..self.active.len() {
            let n = covering.get(k).copied().unwrap_or(0);
            if n == 0 {
                continue;
            }
            let t = &mut self.active[k];
            t.urgency = (t.urgency - self.decay * n as Real).max(0.0);
            // Compare against a tolerance so 1/0.003 steps finish on step 334, not one late
            // through rounding.
            if t.urgency <= 1e-9 {
                done += 1;
                let goal = draw_inactive(&self.grid, &self.active, &mut self.rng);
                self.active[k] = Target { goal, position: self.grid[goal], urgency: 1.0 };
            }
        }
        self.completed += done;
        done
    }
}

/// A uniformly drawn grid point that is not an active target (any point if all are active).
fn draw_inactive(grid: &[Vec2], active: &[Target], rng: &mut Rng) -> GoalId {
    let free = grid.len() - active.len().min(grid.len());
    if free == 0 {
        return rng.random_range(0..grid.len());
    }
    let mut pick = rng.random_range(0..free);
    for g in 0..grid.len() {
        if active.iter().any(|t| t.goal == g) {
            continue;
        }
        if pick == 0 {
            return g;
        }
        pick -= 1;
    }
    unreachable!("free count matches the inactive grid points")
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::rng::{Stream, stream};

    #[test]
    fn grid_is_row_major_and_initial_targets_are_distinct() {
        let cfg = TargetConfig::default();
        let ts = TargetSet::new(&cfg, stream(3, Stream::Targets));
        assert_eq!(ts.grid().len(), 9);
        assert_eq!(ts.grid()[0], vec2(-8.0, -8.0));
        assert_eq!(ts.grid()[1], vec2(0.0, -8.0));
        assert_eq!(ts.grid()[8], vec2(8.0, 8.0));
        assert_eq!(ts.active().len(), 2);
        assert_ne!(ts.active()[0].goal, ts.active()[1].goal);
    }

    #[test]
    fn urgency_decays_per_unit_of_coverage_and_resamples_to_an_inactive_point() {
        let cfg = TargetConfig::default();
        for seed in 0..20 {
            let mut ts = TargetSet::new(&cfg, stream(seed, Stream::Targets));
            ts.apply_coverage(&[2, 0]);
            assert!((ts.active()[0].urgency - 0.994).abs() < 1e-12);
            assert_eq!(ts.active()[1].urgency, 1.0);
            let before: Vec<GoalId> = ts.active().iter().map(|t| t.goal).collect();
            let mut steps = 1;
            loop {
                steps += 1;
                if ts.apply_coverage(&[1, 0]) > 0 {
                    break;
                }
            }
            // 0.994 / 0.003 = 331.3, so the 332nd single-formation step completes it: 333 in all.
            assert_eq!(steps, 333);
            let t = ts.active()[0];
            assert_eq!(t.urgency, 1.0);
            assert!(!before.contains(&t.goal), "resampled onto an active point");
            assert_eq!(ts.completed(), 1);
        }
    }

    #[test]
    fn a_count_of_m_finishes_a_target_in_ceil_one_over_m_w_d_steps() {
        let cfg = TargetConfig::default();
        for m in 3..=8usize {
            let mut ts = TargetSet::new(&cfg, stream(1, Stream::Targets));
            let mut k = 0;
            loop {
                k += 1;
                let expected = 1.0 - 0.003 * m as Real * k as Real;
                if ts.apply_coverage(&[m, 0]) > 0 {
                    assert!(expected <= 1e-9, "m = {m}: finished early at step {k}");
                    break;
                }
                assert!((ts.active()[0].urgency - expected).abs() < 1e-9, "m = {m}, step {k}");
            }
            // 1 / (0.003 m) steps, rounded up: 112, 84, 67, 56, 48, 42 for m = 3..8.
            let want = [112, 84, 67, 56, 48, 42][m - 3];
            assert_eq!(k, want, "m = {m}");
        }
    }
}
