//! The pursuer seam: [`PursuerPolicy`] turns a [`PursuerView`] into an acceleration, and
//! [`GreedyPursuer`] is the scripted adversary (the PPO pursuer implements the same trait).

use crate::math::{Real, Vec2, clamp_norm, unit_or_zero, vec2};
use crate::world::{Obstacle, PursuerConfig};

/// What the pursuer knows each step.
#[derive(Clone, Copy, Debug)]
pub struct PursuerView<'a> {
    /// Own position, in m.
    pub position: Vec2,
    /// Own velocity, in m/s.
    pub velocity: Vec2,
    /// All UAV positions, in m.
    pub uav_positions: &'a [Vec2],
    /// All UAV velocities, in m/s.
    pub uav_velocities: &'a [Vec2],
    /// Obstacle discs.
    pub obstacles: &'a [Obstacle],
    /// Arena half width, in m.
    pub half_width: Real,
    /// Pursuer parameters.
    pub config: &'a PursuerConfig,
}

/// A policy for the pursuer.
pub trait PursuerPolicy: Send {
    /// Called at the start of every episode.
    fn reset(&mut self, _seed: u64) {}
    /// The commanded acceleration, in m/s^2 (clamped by the dynamics).
    fn act(&mut self, view: &PursuerView<'_>) -> Vec2;
}

/// A pursuer that never moves (for tests and the `none` ablation).
#[derive(Clone, Copy, Debug, Default)]
pub struct IdlePursuer;

impl PursuerPolicy for IdlePursuer {
    fn act(&mut self, _view: &PursuerView<'_>) -> Vec2 {
        Vec2::zeros()
    }
}

/// Chases the centroid of the nearest cluster of at least `cluster_size` UAVs (single-linkage at
/// `cluster_link`), the nearest UAV when no cluster exists, and steers around obstacles and walls.
#[derive(Clone, Debug, Default)]
pub struct GreedyPursuer {
    label: Vec<usize>,
    stack: Vec<usize>,
}

impl GreedyPursuer {
    /// A new greedy pursuer.
    pub fn new() -> Self {
        Self::default()
    }

    /// The point it chases: the centroid of the nearest cluster of >= `cluster_size` UAVs.
    pub fn aim(&mut self, view: &PursuerView<'_>) -> Option<Vec2> {
        let ps = view.uav_positions;
        let n = ps.len();
        self.label.clear();
        self.label.resize(n, usize::MAX);
        let link2 = view.config.cluster_link * view.config.cluster_link;
        let mut best: Option<(Real, Vec2)> = None;
        let mut nearest: Option<(Real, Vec2)> = None;
        for s in 0..n {
            let d = (ps[s] - view.position).norm();
            if nearest.is_none_or(|(bd, _)| d < bd) {
                nearest = Some((d, ps[s]));
            }
            if self.label[s] != usize::MAX {
                continue;
            }
            self.label[s] = s;
            self.stack.clear();
            self.stack.push(s);
            let (mut sum, mut count) = (Vec2::zeros(), 0usize);
            while let Some(i) = self.stack.pop() {
                sum += ps[i];
                count += 1;
                for j in 0..n {
                    if self.label[j] == usize::MAX && (ps[i] - ps[j]).norm_squared() <= link2 {
                        self.label[j] = s;
                        self.stack.push(j);
                    }
                }
            }
            if count >= view.config.cluster_size {
                let c = sum / count as Real;
                let d = (c - view.position).norm();
                if best.is_none_or(|(bd, _)| d < bd) {
                    best = Some((d, c));
                }
            }
        }
        best.or(nearest).map(|(_, p)| p)
    }
}

impl PursuerPolicy for GreedyPursuer {
    fn act(&mut self, view: &PursuerView<'_>) -> Vec2 {
        let cfg = view.config;
        let p = view.position;
        let Some(aim) = self.aim(view) else { return -view.velocity };
        let to_aim = aim - p;
        let heading = unit_or_zero(to_aim);
        // The chase is capped before the avoidance terms join, so a far aim cannot drown them.
        let mut u = clamp_norm(to_aim * cfg.chase_gain - view.velocity, cfg.max_accel);
        for o in view.obstacles {
            let away = p - o.center;
            let free = away.norm() - o.radius - cfg.radius;
            if free < cfg.avoid_range {
                let push = cfg.avoid_gain * (cfg.avoid_range - free.max(0.0)) / cfg.avoid_range;
                let n = unit_or_zero(away);
                u += n * push;
                // An obstacle ahead: also slide around it, on the side the aim already lies.
                if heading.dot(&-n) > 0.0 {
                    let t = vec2(-n.y, n.x);
                    let side = if t.dot(&heading) >= 0.0 { 1.0 } else { -1.0 };
                    u += t * (side * push);
                }
            }
        }
        let h = view.half_width;
        for (free, dir) in [
            (h - p.x - cfg.radius, vec2(-1.0, 0.0)),
            (h + p.x - cfg.radius, vec2(1.0, 0.0)),
            (h - p.y - cfg.radius, vec2(0.0, -1.0)),
            (h + p.y - cfg.radius, vec2(0.0, 1.0)),
        ] {
            if free < cfg.avoid_range {
                u += dir * (cfg.avoid_gain * (cfg.avoid_range - free.max(0.0)) / cfg.avoid_range);
            }
        }
        clamp_norm(u, cfg.max_accel)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn view<'a>(pos: Vec2, uavs: &'a [Vec2], cfg: &'a PursuerConfig) -> PursuerView<'a> {
        PursuerView {
            position: pos,
            velocity: Vec2::zeros(),
            uav_positions: uavs,
            uav_velocities: &[],
            obstacles: &[],
            half_width: 10.0,
            config: cfg,
        }
    }

    #[test]
    fn chases_the_nearest_cluster_of_three_not_the_nearest_pair() {
        let cfg = PursuerConfig::default();
        // A pair close to the pursuer, a trio farther away.
        let uavs = [vec2(1.0, 0.0), vec2(1.5, 0.0), vec2(-6.0, 0.0), vec2(-6.0, 1.0), vec2(-7.0, 0.0)];
        let mut g = GreedyPursuer::new();
        let aim = g.aim(&view(vec2(3.0, 0.0), &uavs, &cfg)).unwrap();
        assert!((aim - vec2(-19.0 / 3.0, 1.0 / 3.0)).norm() < 1e-12);
        let u = g.act(&view(vec2(3.0, 0.0), &uavs, &cfg));
        assert!(u.x < 0.0 && u.norm() <= cfg.max_accel + 1e-12);
    }

    #[test]
    fn steers_around_an_obstacle_in_its_way() {
        use crate::dynamics::PointMass;
        let cfg = PursuerConfig::default();
        let uavs = [vec2(3.0, 0.0), vec2(3.0, 0.4), vec2(3.4, 0.0)];
        let obstacles = [Obstacle { center: vec2(0.0, 0.05), radius: 0.4 }];
        let model = PointMass::new(0.25, cfg.max_speed, cfg.max_accel);
        let mut g = GreedyPursuer::new();
        let (mut p, mut v) = (vec2(-3.0, 0.0), Vec2::zeros());
        let mut closest = Real::INFINITY;
        for _ in 0..200 {
            let view =
                PursuerView { position: p, velocity: v, obstacles: &obstacles, ..view(p, &uavs, &cfg) };
            let a = g.act(&view);
            (p, v) = model.step(p, v, a, 0.1);
            closest = closest.min((p - obstacles[0].center).norm() - 0.4 - cfg.radius);
        }
        assert!(closest > 0.0, "touched the obstacle (free distance {closest})");
        let c = vec2(3.4 / 3.0 + 2.0, 0.4 / 3.0);
        assert!((p - c).norm() < 1.0, "ended at {p:?}, cluster centroid {c:?}");
    }

    #[test]
    fn with_no_cluster_it_chases_the_nearest_uav() {
        let cfg = PursuerConfig::default();
        let uavs = [vec2(1.0, 0.0), vec2(-9.0, 0.0)];
        let aim = GreedyPursuer::new().aim(&view(vec2(3.0, 0.0), &uavs, &cfg)).unwrap();
        assert_eq!(aim, vec2(1.0, 0.0));
    }
}
