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
    sites: Vec<GoalId>,
    active: Vec<Target>,
    decay: Real,
    rng: Rng,
    completed: usize,
}

impl TargetSet {
    /// The grid `xs x ys` (row-major: y outer, x inner) with `cfg.active` distinct targets drawn
    /// uniformly from its target sites (`cfg.sites`, by default the whole grid) by `rng` (the
    /// `targets` stream).
    pub fn new(cfg: &TargetConfig, mut rng: Rng) -> Self {
        let grid: Vec<Vec2> = cfg.ys.iter().flat_map(|&y| cfg.xs.iter().map(move |&x| vec2(x, y))).collect();
        let mut sites = cfg.site_ids();
        if sites.is_empty() {
            sites = (0..grid.len()).collect();
        }
        let k = cfg.active.min(sites.len());
        let mut active = Vec::with_capacity(k);
        for _ in 0..k {
            let goal = draw_inactive(&sites, &active, &mut rng);
            active.push(Target { goal, position: grid[goal], urgency: 1.0 });
        }
        Self { grid, sites, active, decay: cfg.urgency_decay, rng, completed: 0 }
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
                let goal = draw_inactive(&self.sites, &self.active, &mut self.rng);
                self.active[k] = Target { goal, position: self.grid[goal], urgency: 1.0 };
            }
        }
        self.completed += done;
        done
    }
}

/// A uniformly drawn site (ascending grid indices) that is not an active target (any site if all
/// are active). With every grid point a site this is the draw of the whole grid, unchanged.
fn draw_inactive(sites: &[GoalId], active: &[Target], rng: &mut Rng) -> GoalId {
    let is_active = |g: GoalId| active.iter().any(|t| t.goal == g);
    let free = sites.iter().filter(|&&g| !is_active(g)).count();
    if free == 0 {
        return sites[rng.random_range(0..sites.len())];
    }
    let pick = rng.random_range(0..free);
    sites.iter().copied().filter(|&g| !is_active(g)).nth(pick).unwrap_or(sites[0])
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

    #[test]
    fn targets_appear_only_at_the_sites_and_alternate_between_the_two_free_corners() {
        // CIHRL's setting: 9 anchors, targets only at the four corners (grid ids 0, 2, 6, 8).
        let corners = [[-8.0, -8.0], [8.0, -8.0], [-8.0, 8.0], [8.0, 8.0]];
        let cfg = TargetConfig { sites: corners.to_vec(), ..TargetConfig::default() };
        assert_eq!(cfg.site_ids(), vec![0, 2, 6, 8]);
        let mut seen = std::collections::BTreeSet::new();
        for seed in 0..40 {
            let mut ts = TargetSet::new(&cfg, stream(seed, Stream::Targets));
            for _ in 0..5 {
                let goals: Vec<GoalId> = ts.active().iter().map(|t| t.goal).collect();
                assert!(goals.iter().all(|g| [0, 2, 6, 8].contains(g)), "{goals:?}");
                assert_ne!(goals[0], goals[1]);
                seen.extend(goals.iter().copied());
                // Finish slot 0 at once: its replacement is one of the two corners not active.
                while ts.apply_coverage(&[400, 0]) == 0 {}
                let after = ts.active()[0].goal;
                assert!(!goals.contains(&after) && [0, 2, 6, 8].contains(&after));
            }
        }
        assert_eq!(seen.len(), 4, "every corner is drawn");
        // Every grid point a site: the same draws as the default (no sites).
        let all: Vec<[Real; 2]> = TargetSet::new(&TargetConfig::default(), stream(0, Stream::Targets))
            .grid()
            .iter()
            .map(|p| [p.x, p.y])
            .collect();
        let cfg = TargetConfig { sites: all, ..TargetConfig::default() };
        for seed in 0..10 {
            let a = TargetSet::new(&cfg, stream(seed, Stream::Targets));
            let b = TargetSet::new(&TargetConfig::default(), stream(seed, Stream::Targets));
            assert_eq!(a.active(), b.active());
        }
        let off = TargetConfig { sites: vec![[1.0, 8.0]], ..TargetConfig::default() };
        assert!(off.check().unwrap_err().to_string().contains("sites[0]"));
        let few = TargetConfig { sites: vec![[8.0, 8.0]], ..TargetConfig::default() };
        assert!(few.check().unwrap_err().to_string().contains("active"));
    }
}
