//! Seeded placement of obstacles, UAV spawns and the pursuer spawn (pure geometry, no rapier).
//!
//! Each placement draws only from its own stream, so the obstacle field depends on the seed and
//! the obstacle/target/arena settings alone, never on the number of UAVs or on the policy.

use rand::RngExt;

use crate::math::{Real, Vec2, vec2};
use crate::rng::Rng;

use super::config::WorldConfig;

/// A static disc obstacle.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Obstacle {
    /// Centre, in m.
    pub center: Vec2,
    /// Radius, in m.
    pub radius: Real,
}

/// Rejection attempts per body before a placement gives up (obstacles) or widens (spawn box).
const MAX_TRIES: usize = 2_000;

/// Number of random obstacles the density asks for on this arena (hand-placed ones not counted).
pub fn obstacle_count(cfg: &WorldConfig) -> usize {
    let side = 2.0 * cfg.arena.half_width;
    (cfg.obstacles.density * side * side).round().max(0.0) as usize
}

/// Places obstacle discs uniformly, rejecting any that would sit within `target_clearance` of a
/// grid point, within `spawn_clearance` of the spawn box, or within `min_gap` of another obstacle
/// or a wall. Hand-placed `extra` obstacles come first and are kept as given. Returns fewer than
/// asked only when the rules leave no room (the caller reports it).
pub fn place_obstacles(cfg: &WorldConfig, grid: &[Vec2], rng: &mut Rng) -> Vec<Obstacle> {
    let o = &cfg.obstacles;
    let want = obstacle_count(cfg);
    let lim = cfg.arena.half_width - o.radius - o.min_gap;
    let mut out: Vec<Obstacle> = Vec::with_capacity(want + o.extra.len());
    out.extend(o.extra.iter().map(|&[x, y, r]| Obstacle { center: vec2(x, y), radius: r }));
    if lim <= 0.0 {
        return out;
    }
    let s = cfg.uav.spawn_half_width;
    for _ in 0..want {
        for _ in 0..MAX_TRIES {
            let c = vec2(rng.random_range(-lim..=lim), rng.random_range(-lim..=lim));
            let near_target = grid.iter().any(|g| (c - g).norm() - o.radius < o.target_clearance);
            // Distance from the centre to the spawn box [-s, s]^2.
            let dx = (c.x.abs() - s).max(0.0);
            let dy = (c.y.abs() - s).max(0.0);
            let near_spawn = (dx * dx + dy * dy).sqrt() - o.radius < o.spawn_clearance;
            let overlaps = out.iter().any(|b| (c - b.center).norm() < o.radius + b.radius + o.min_gap);
            if !near_target && !near_spawn && !overlaps {
                out.push(Obstacle { center: c, radius: o.radius });
                break;
            }
        }
    }
    out
}

/// The most UAVs the arena holds at the spawn spacing: the points of the square lattice of pitch
/// `2 uav.radius + uav.spawn_gap` inside `[-(half_width - radius), half_width - radius]^2`, the
/// fallback of [`spawn_uavs`] (the config check refuses a larger swarm, so spawning never fails).
pub fn spawn_capacity(cfg: &WorldConfig) -> usize {
    let (per_side, _) = lattice(cfg);
    per_side.saturating_mul(per_side)
}

/// Points per side of the spawn lattice and its pitch, in m.
fn lattice(cfg: &WorldConfig) -> (usize, Real) {
    let u = &cfg.uav;
    let pitch = 2.0 * u.radius + u.spawn_gap;
    let side = 2.0 * (cfg.arena.half_width - u.radius);
    if !(side >= 0.0 && pitch > 0.0) {
        return (0, pitch);
    }
    // Bounded above by the arena's bound (the check), so the cast cannot saturate in practice.
    let n = (side / pitch).floor().min(1e6) as usize + 1;
    (n, pitch)
}

/// Spawns `cfg.uav.count` UAVs uniformly in the spawn box without overlap (surface gap at least
/// `spawn_gap`). A box too small for the swarm grows by 10% whenever a body finds no room; when
/// even the whole arena leaves a body no room after [`MAX_TRIES`], the swarm is placed on the
/// spawn lattice instead (the lattice points nearest the centre, in an order the seed shuffles),
/// which holds [`spawn_capacity`] UAVs: the number of tries is bounded either way.
pub fn spawn_uavs(cfg: &WorldConfig, rng: &mut Rng) -> Vec<Vec2> {
    let u = &cfg.uav;
    let min_d = 2.0 * u.radius + u.spawn_gap;
    let max_half = cfg.arena.half_width - u.radius;
    let mut half = u.spawn_half_width.min(max_half);
    let mut out: Vec<Vec2> = Vec::with_capacity(u.count.min(spawn_capacity(cfg)));
    while out.len() < u.count {
        let mut placed = false;
        for _ in 0..MAX_TRIES {
            let p = vec2(rng.random_range(-half..=half), rng.random_range(-half..=half));
            if out.iter().all(|q| (p - q).norm() >= min_d) {
                out.push(p);
                placed = true;
                break;
            }
        }
        if !placed {
            if half >= max_half {
                return lattice_spawn(cfg, rng);
            }
            half = (half * 1.1).min(max_half);
        }
    }
    out
}

/// The fallback of [`spawn_uavs`]: the `uav.count` lattice points nearest the centre (ties by
/// position), shuffled by `rng`; fewer only when the config check was bypassed.
fn lattice_spawn(cfg: &WorldConfig, rng: &mut Rng) -> Vec<Vec2> {
    let (n, pitch) = lattice(cfg);
    let start = -0.5 * (n.saturating_sub(1)) as Real * pitch;
    let count = cfg.uav.count.min(n.saturating_mul(n));
    // Rings around the centre: a square of k points per side holds the k^2 nearest enough.
    let k = ((count as Real).sqrt().ceil() as usize + 2).min(n);
    let first = (n - k) / 2;
    let mut points: Vec<Vec2> = (first..first + k)
        .flat_map(|iy| (first..first + k).map(move |ix| (ix, iy)))
        .map(|(ix, iy)| vec2(start + ix as Real * pitch, start + iy as Real * pitch))
        .collect();
    points.sort_by(|a, b| a.norm().total_cmp(&b.norm()).then(a.x.total_cmp(&b.x)).then(a.y.total_cmp(&b.y)));
    points.truncate(count);
    for i in (1..points.len()).rev() {
        points.swap(i, rng.random_range(0..=i));
    }
    points
}

/// Spawns the pursuer uniformly in the arena, at least `spawn_min_distance` from every UAV and
/// clear of obstacles; when no such point is found it takes the candidate farthest from the swarm.
pub fn spawn_pursuer(cfg: &WorldConfig, uavs: &[Vec2], obstacles: &[Obstacle], rng: &mut Rng) -> Vec2 {
    let p = &cfg.pursuer;
    let lim = cfg.arena.half_width - p.radius - 0.05;
    let mut best = vec2(lim, lim);
    let mut best_d = Real::NEG_INFINITY;
    for _ in 0..MAX_TRIES {
        let c = vec2(rng.random_range(-lim..=lim), rng.random_range(-lim..=lim));
        if obstacles.iter().any(|o| (c - o.center).norm() < o.radius + p.radius + 0.1) {
            continue;
        }
        let d = uavs.iter().map(|q| (c - q).norm()).fold(Real::INFINITY, Real::min);
        if d >= p.spawn_min_distance {
            return c;
        }
        if d > best_d {
            best_d = d;
            best = c;
        }
    }
    best
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::rng::{Stream, stream};

    fn grid() -> Vec<Vec2> {
        let v = [-8.0, 0.0, 8.0];
        v.iter().flat_map(|&y| v.iter().map(move |&x| vec2(x, y))).collect()
    }

    #[test]
    fn default_density_gives_twelve_obstacles_that_respect_every_rule() {
        let cfg = WorldConfig::default();
        assert_eq!(obstacle_count(&cfg), 12);
        for seed in 0..50 {
            let obs = place_obstacles(&cfg, &grid(), &mut stream(seed, Stream::Obstacles));
            assert_eq!(obs.len(), 12, "seed {seed}");
            for (i, a) in obs.iter().enumerate() {
                for g in grid() {
                    assert!((a.center - g).norm() - a.radius >= 1.0);
                }
                // Distance to the spawn box via its closest point (clamping), an independent reading.
                let q = vec2(a.center.x.clamp(-2.0, 2.0), a.center.y.clamp(-2.0, 2.0));
                assert!((a.center - q).norm() - a.radius >= 1.0 - 1e-9);
                assert!(a.center.x.abs() + a.radius <= 10.0 - 0.5 + 1e-9);
                for b in &obs[i + 1..] {
                    assert!((a.center - b.center).norm() >= 0.8 + 0.5);
                }
            }
        }
    }

    #[test]
    fn spawns_do_not_overlap_and_pursuer_keeps_its_distance() {
        let mut cfg = WorldConfig::default();
        cfg.uav.count = 11;
        for seed in 0..50 {
            let uavs = spawn_uavs(&cfg, &mut stream(seed, Stream::Spawn));
            assert_eq!(uavs.len(), 11);
            for (i, a) in uavs.iter().enumerate() {
                assert!(a.x.abs() <= 2.0 && a.y.abs() <= 2.0);
                for b in &uavs[i + 1..] {
                    assert!((a - b).norm() >= 0.3 - 1e-12);
                }
            }
            let obs = place_obstacles(&cfg, &grid(), &mut stream(seed, Stream::Obstacles));
            let e = spawn_pursuer(&cfg, &uavs, &obs, &mut stream(seed, Stream::Pursuer));
            assert!(uavs.iter().all(|u| (u - e).norm() >= 6.0));
        }
    }

    #[test]
    fn a_crowded_spawn_box_grows_instead_of_looping_forever() {
        let mut cfg = WorldConfig::default();
        cfg.uav.count = 256;
        let uavs = spawn_uavs(&cfg, &mut stream(1, Stream::Spawn));
        assert_eq!(uavs.len(), 256);
    }

    #[test]
    fn a_swarm_the_arena_barely_holds_lands_on_the_lattice_with_its_spacing() {
        let mut cfg = WorldConfig::default();
        // Pitch 2 x 0.1 + 3.0 = 3.2 m over the 19.8 m the bodies may use: 7 x 7 = 49 points.
        cfg.uav.spawn_gap = 3.0;
        assert_eq!(spawn_capacity(&cfg), 49);
        for count in [8, 30, 49] {
            cfg.uav.count = count;
            let a = spawn_uavs(&cfg, &mut stream(4, Stream::Spawn));
            assert_eq!(a, spawn_uavs(&cfg, &mut stream(4, Stream::Spawn)), "not reproducible");
            assert_eq!(a.len(), count);
            let limit = cfg.arena.half_width - cfg.uav.radius;
            for (i, p) in a.iter().enumerate() {
                assert!(p.x.abs() <= limit + 1e-9 && p.y.abs() <= limit + 1e-9, "{p:?} outside the walls");
                for q in &a[i + 1..] {
                    assert!((p - q).norm() >= 3.2 - 1e-9, "{p:?} and {q:?} closer than the spacing");
                }
            }
        }
        // One more than the lattice holds: the config check refuses it (this is what it guards).
        cfg.uav.count = 50;
        assert_eq!(spawn_uavs(&cfg, &mut stream(4, Stream::Spawn)).len(), 49);
    }
}
