//! The nominal mid-layer command: PD tracking of the formation slot, plus linear repulsions from
//! the pursuer (inside `pursuer_radius`), from obstacles and walls, and between close neighbours.
//!
//! The result is clamped to the UAV's acceleration limit. It is "nominal": the safety filter may
//! still change it; without the filter, rapier resolves whatever contacts remain.

use crate::math::{Real, Vec2, clamp_norm, unit_or_zero, vec2};
use crate::world::World;

use super::config::ControlConfig;

/// Linear ramp: `gain` at distance 0, falling to 0 at `range`.
#[inline]
fn ramp(gain: Real, range: Real, d: Real) -> Real {
    if range <= 0.0 || d >= range { 0.0 } else { gain * (range - d.max(0.0)) / range }
}

/// The nominal acceleration of UAV `i` towards `slot`, in m/s^2.
///
/// `neighbours` are the agents it can see; the pursuer term applies only when `pursuer_visible`
/// (the agent cannot react to what it does not observe).
pub fn nominal_command(
    cfg: &ControlConfig,
    world: &World,
    i: usize,
    slot: Vec2,
    neighbours: &[usize],
    pursuer_visible: bool,
) -> Vec2 {
    let p = world.positions()[i];
    let v = world.velocities()[i];
    let wc = world.config();
    let r = wc.uav.radius;
    // Tracking is capped before the repulsions join, so a far slot cannot drown them.
    let a_max = wc.uav.max_accel;
    let mut u = clamp_norm((slot - p) * cfg.kp - v * cfg.kd, a_max);

    if pursuer_visible {
        // Inside the pursuer radius, fleeing takes over from slot tracking in proportion to how
        // close it is (a sum alone lets the slot pull the agent back into reach).
        let away = p - world.pursuer_position();
        let w = ramp(1.0, cfg.pursuer_radius, away.norm());
        u = u * (1.0 - w) + unit_or_zero(away) * (w * cfg.pursuer_gain);
    }

    if cfg.obstacle_range > 0.0 {
        let heading = unit_or_zero(v);
        for o in world.obstacles() {
            let away = p - o.center;
            let free = away.norm() - o.radius - r;
            let push = ramp(cfg.obstacle_gain, cfg.obstacle_range, free);
            if push > 0.0 {
                let n = unit_or_zero(away);
                u += n * push;
                // Heading into it: slide along it, on the side the motion already favours.
                if heading.dot(&n) < 0.0 {
                    let t = vec2(-n.y, n.x);
                    u += t * (push * t.dot(&heading).signum());
                }
            }
        }
        let h = wc.arena.half_width;
        for (free, dir) in [
            (h - p.x - r, vec2(-1.0, 0.0)),
            (h + p.x - r, vec2(1.0, 0.0)),
            (h - p.y - r, vec2(0.0, -1.0)),
            (h + p.y - r, vec2(0.0, 1.0)),
        ] {
            u += dir * ramp(cfg.obstacle_gain, cfg.obstacle_range, free);
        }
    }

    if cfg.separation_range > 0.0 {
        for &j in neighbours {
            let away = p - world.positions()[j];
            let free = away.norm() - 2.0 * r;
            u += unit_or_zero(away) * ramp(cfg.separation_gain, cfg.separation_range, free);
        }
    }

    clamp_norm(u, a_max)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn ramp_is_linear_and_vanishes_at_range() {
        assert_eq!(ramp(6.0, 2.0, 0.0), 6.0);
        assert!((ramp(6.0, 2.0, 0.5) - 4.5).abs() < 1e-12);
        assert_eq!(ramp(6.0, 2.0, 2.0), 0.0);
        assert_eq!(ramp(6.0, 0.0, 0.0), 0.0);
    }
}
