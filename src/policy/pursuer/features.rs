//! What the PPO pursuer sees and what it is paid: the observation vector built from a
//! [`PursuerView`] ([`Features`]), obstacle and wall rays cast analytically, and the training
//! reward ([`pursuer_reward`]).
//!
//! Observation (all f32, scaled to about [-1, 1]), in order:
//! - own position / half width (2), own velocity / max speed (2);
//! - the vector to the centroid of the nearest cluster of >= `cluster_size` UAVs (the nearest UAV
//!   when there is none; zeros without UAVs) / half width (2);
//! - the `neighbours` nearest UAVs, nearest first: relative position / half width (2), velocity
//!   relative to the pursuer's / max speed (2), and a mask 1 (0 for padding, with zeros) (5 each);
//! - `rays` range readings from +x counter-clockwise, distance to the first obstacle or wall
//!   surface / `ray_range`, 1 when nothing is within range.

use crate::check::config_section;
use serde::{Deserialize, Serialize};

use crate::env::{GreedyPursuer, PursuerView};
use crate::math::{Real, Vec2};

use super::net::PursuerNetConfig;

config_section! {
    /// The terms of the pursuer's training reward, per step (`[ppo.reward]`).
    #[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
    #[serde(default, deny_unknown_fields)]
    pub struct PursuerRewardConfig {
        /// Reward per metre of progress towards the centroid of the nearest cluster of >= 3 UAVs
        /// (the aim before the step). Default (at most ~0.15 per step at 0.75 m/s).
        pub progress: Real = 2.0,
        /// Bonus per UAV within `near_radius` of the pursuer, per step.
        pub near_bonus: Real = 0.05,
        /// Radius of that bonus, in m. Default (the swarm's enemy radius: time under threat).
        pub near_radius: Real = 2.0,
        /// Penalty per step while the pursuer's free distance to an obstacle or wall is below
        /// `contact_gap`.
        pub contact_penalty: Real = 0.5,
        /// Free distance that counts as a contact, in m.
        pub contact_gap: Real = 0.02,
    }
}

/// Builds observation vectors; holds the scratch of the cluster search.
#[derive(Clone, Debug, Default)]
pub struct Features {
    greedy: GreedyPursuer,
    order: Vec<(Real, usize)>,
}

impl Features {
    /// A new builder.
    pub fn new() -> Self {
        Self::default()
    }

    /// The point the pursuer is paid to approach: the centroid of the nearest cluster of
    /// >= `cluster_size` UAVs, else the nearest UAV; `None` without UAVs.
    pub fn aim(&mut self, view: &PursuerView<'_>) -> Option<Vec2> {
        self.greedy.aim(view)
    }

    /// Writes the observation of `view` into `out` (cleared first), `net.obs_dim()` values.
    pub fn observe(&mut self, view: &PursuerView<'_>, net: &PursuerNetConfig, out: &mut Vec<f32>) {
        let h = view.half_width;
        let vmax = view.config.max_speed;
        let p = view.position;
        out.clear();
        out.extend([
            (p.x / h) as f32,
            (p.y / h) as f32,
            (view.velocity.x / vmax) as f32,
            (view.velocity.y / vmax) as f32,
        ]);
        let to_aim = self.aim(view).map_or(Vec2::zeros(), |a| a - p);
        out.extend([(to_aim.x / h) as f32, (to_aim.y / h) as f32]);
        self.order.clear();
        self.order.extend(view.uav_positions.iter().enumerate().map(|(i, q)| ((q - p).norm(), i)));
        self.order.sort_by(|a, b| a.0.total_cmp(&b.0).then(a.1.cmp(&b.1)));
        for k in 0..net.neighbours {
            match self.order.get(k) {
                Some(&(_, i)) => {
                    let r = view.uav_positions[i] - p;
                    let v = view.uav_velocities.get(i).copied().unwrap_or(Vec2::zeros()) - view.velocity;
                    out.extend([
                        (r.x / h) as f32,
                        (r.y / h) as f32,
                        (v.x / vmax) as f32,
                        (v.y / vmax) as f32,
                        1.0,
                    ]);
                }
                None => out.extend([0.0; 5]),
            }
        }
        for k in 0..net.rays {
            let angle = std::f64::consts::TAU * k as Real / net.rays as Real;
            let d = ray_cast(view, Vec2::new(angle.cos(), angle.sin()), net.ray_range);
            out.push((d / net.ray_range) as f32);
        }
        debug_assert_eq!(out.len(), net.obs_dim());
    }
}

/// Distance from the pursuer's centre along unit `dir` to the first obstacle surface or wall,
/// capped at `range`.
pub fn ray_cast(view: &PursuerView<'_>, dir: Vec2, range: Real) -> Real {
    let p = view.position;
    let h = view.half_width;
    let mut best = range;
    // Walls: the arena's border lines x = +-h, y = +-h.
    for (pc, dc) in [(p.x, dir.x), (p.y, dir.y)] {
        if dc > 1e-12 {
            best = best.min((h - pc) / dc);
        } else if dc < -1e-12 {
            best = best.min((-h - pc) / dc);
        }
    }
    for o in view.obstacles {
        // |p + t d - c| = r, smallest t >= 0 (0 when already inside).
        let m = p - o.center;
        let b = m.dot(&dir);
        let c = m.norm_squared() - o.radius * o.radius;
        if c <= 0.0 {
            return 0.0;
        }
        let disc = b * b - c;
        if b < 0.0 && disc >= 0.0 {
            best = best.min(-b - disc.sqrt());
        }
    }
    best.max(0.0)
}

/// The smallest free distance from the pursuer's surface to an obstacle or wall, in m.
pub fn pursuer_clearance(view: &PursuerView<'_>) -> Real {
    let (p, h, r) = (view.position, view.half_width, view.config.radius);
    let walls = (h - p.x.abs()).min(h - p.y.abs()) - r;
    view.obstacles.iter().map(|o| (p - o.center).norm() - o.radius - r).fold(walls, Real::min)
}

/// The reward of one step: progress from `before` towards `aim` (the aim chosen before the step),
/// the bonus for UAVs near the pursuer after the step, and the contact penalty after the step.
pub fn pursuer_reward(
    cfg: &PursuerRewardConfig,
    before: Vec2,
    aim: Option<Vec2>,
    after: &PursuerView<'_>,
) -> Real {
    let progress = aim.map_or(0.0, |a| (a - before).norm() - (a - after.position).norm());
    let near = after.uav_positions.iter().filter(|q| (*q - after.position).norm() < cfg.near_radius).count();
    let contact = if pursuer_clearance(after) < cfg.contact_gap { cfg.contact_penalty } else { 0.0 };
    cfg.progress * progress + cfg.near_bonus * near as Real - contact
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::math::vec2;
    use crate::world::{Obstacle, PursuerConfig};

    fn view<'a>(
        p: Vec2,
        uavs: &'a [Vec2],
        obstacles: &'a [Obstacle],
        cfg: &'a PursuerConfig,
    ) -> PursuerView<'a> {
        PursuerView {
            position: p,
            velocity: Vec2::zeros(),
            uav_positions: uavs,
            uav_velocities: &[],
            obstacles,
            half_width: 10.0,
            config: cfg,
        }
    }

    #[test]
    fn rays_hit_the_obstacle_ahead_and_the_walls() {
        let cfg = PursuerConfig::default();
        let obs = [Obstacle { center: vec2(2.0, 0.0), radius: 0.5 }];
        let v = view(vec2(0.0, 0.0), &[], &obs, &cfg);
        assert!((ray_cast(&v, vec2(1.0, 0.0), 3.0) - 1.5).abs() < 1e-12);
        assert_eq!(ray_cast(&v, vec2(-1.0, 0.0), 3.0), 3.0);
        let near_wall = view(vec2(9.0, 0.0), &[], &[], &cfg);
        assert!((ray_cast(&near_wall, vec2(1.0, 0.0), 3.0) - 1.0).abs() < 1e-12);
        // Diagonal towards the corner (10, 10) from (9, 9): the walls are 1 / cos 45 deg away.
        let corner = view(vec2(9.0, 9.0), &[], &[], &cfg);
        let d = ray_cast(&corner, vec2(1.0, 1.0) / 2f64.sqrt(), 3.0);
        assert!((d - 2f64.sqrt()).abs() < 1e-12);
    }

    #[test]
    fn observation_has_the_documented_layout_with_padding() {
        let cfg = PursuerConfig::default();
        let net = PursuerNetConfig::default();
        let uavs = [vec2(1.0, 0.0), vec2(1.0, 1.0), vec2(2.0, 0.0)];
        let mut out = Vec::new();
        Features::new().observe(&view(vec2(-1.0, 0.0), &uavs, &[], &cfg), &net, &mut out);
        assert_eq!(out.len(), net.obs_dim());
        // Own position -0.1, 0; velocity 0; aim = centroid (4/3, 1/3) minus (-1, 0), / 10.
        assert_eq!(&out[..4], &[-0.1, 0.0, 0.0, 0.0]);
        assert!((out[4] - 0.233_333_33).abs() < 1e-6 && (out[5] - 0.033_333_33).abs() < 1e-6);
        // Nearest first: (1, 0) is 2 m away.
        assert_eq!(&out[6..11], &[0.2, 0.0, 0.0, 0.0, 1.0]);
        // Neighbours 4 and 5 are padding.
        let pad = 6 + 3 * 5;
        assert!(out[pad..pad + 10].iter().all(|&x| x == 0.0));
        // Rays: nothing within 3 m in an open arena at (-1, 0).
        assert!(out[6 + 5 * net.neighbours..].iter().all(|&x| x == 1.0));
    }

    #[test]
    fn reward_pays_progress_and_nearby_uavs_and_charges_contacts() {
        let cfg = PursuerConfig::default();
        let rc = PursuerRewardConfig::default();
        let uavs = [vec2(0.0, 0.0), vec2(0.0, 1.0), vec2(5.0, 5.0)];
        // 0.1 m closer to the aim at the origin; two UAVs within 2 m after the step.
        let after = view(vec2(1.4, 0.0), &uavs, &[], &cfg);
        let r = pursuer_reward(&rc, vec2(1.5, 0.0), Some(vec2(0.0, 0.0)), &after);
        assert!((r - (2.0 * 0.1 + 0.05 * 2.0)).abs() < 1e-12, "{r}");
        // Touching the wall: 10 - 9.86 - 0.15 < 0.02.
        let wall = view(vec2(9.86, -9.0), &uavs, &[], &cfg);
        let r = pursuer_reward(&rc, vec2(9.86, -9.0), None, &wall);
        assert!((r + 0.5).abs() < 1e-12, "{r}");
    }
}
