//! [`RayScene`]: the range rays of o_i in closed form. Obstacles are discs and the arena walls are
//! four boxes, so a ray's first hit is a ray-circle root or a slab clip, computed over the discs
//! whose surface lies within range of the origin and the four walls; the ray directions are fixed
//! (evenly spaced counter-clockwise from +x), so they are computed once, not per step.
//!
//! The arithmetic is parry's own (its `Ball` and `Aabb` ray casts, solid: an origin inside a body
//! reads 0, in units of the direction's length), so the readings equal the rapier query
//! pipeline's to the last bit; `World::ray_scan_rapier` keeps that reference, and the tests compare
//! both on thousands of random scenes.

use crate::math::{Real, Vec2, vec2};

use super::layout::Obstacle;

/// A box: centre and half extents, in m.
#[derive(Clone, Copy, Debug, PartialEq)]
struct Slab {
    center: Vec2,
    half: Vec2,
}

/// The walls the rays see and the configured ray directions (the obstacle discs are the
/// world's own, passed to each scan).
#[derive(Clone, Debug, PartialEq)]
pub(super) struct RayScene {
    walls: [Slab; 4],
    /// Directions of the configured ray count.
    dirs: Vec<Vec2>,
}

/// The four arena walls around `[-h, h]^2`, `t` thick, as (half width, half height, centre x,
/// centre y): top, bottom, right, left. The world builds its wall colliders from the same boxes.
pub(super) fn wall_boxes(h: Real, t: Real) -> [(Real, Real, Real, Real); 4] {
    [
        (h + t, t / 2.0, 0.0, h + t / 2.0),
        (h + t, t / 2.0, 0.0, -h - t / 2.0),
        (t / 2.0, h, h + t / 2.0, 0.0),
        (t / 2.0, h, -h - t / 2.0, 0.0),
    ]
}

/// Direction `k` of `n` rays evenly spaced counter-clockwise from +x.
fn direction(k: usize, n: usize) -> Vec2 {
    let a = std::f64::consts::TAU * k as Real / n as Real;
    vec2(a.cos(), a.sin())
}

/// The first hit of the ray `o + t d` on the disc, solid (parry's `ray_toi_with_ball`).
fn disc_toi(o: Vec2, d: Vec2, a: Real, disc: &Obstacle) -> Option<Real> {
    let (dx, dy) = (o.x - disc.center.x, o.y - disc.center.y);
    let b = dx * d.x + dy * d.y;
    let c = (dx * dx + dy * dy) - disc.radius * disc.radius;
    if a == 0.0 {
        return (c <= 0.0).then_some(0.0);
    }
    if c > 0.0 && b > 0.0 {
        return None;
    }
    let delta = b * b - a * c;
    if delta < 0.0 {
        return None;
    }
    let t = (-b - delta.sqrt()) / a;
    Some(if t <= 0.0 { 0.0 } else { t })
}

/// The first hit of the ray on the box within `max`, solid (parry's `Aabb::cast_local_ray`).
fn slab_toi(o: Vec2, d: Vec2, max: Real, s: &Slab) -> Option<Real> {
    let local = [o.x - s.center.x, o.y - s.center.y];
    let (dir, half) = ([d.x, d.y], [s.half.x, s.half.y]);
    let (mut tmin, mut tmax): (Real, Real) = (0.0, max);
    for i in 0..2 {
        if dir[i] == 0.0 {
            if local[i] < -half[i] || local[i] > half[i] {
                return None;
            }
        } else {
            let denom = 1.0 / dir[i];
            let mut near = (-half[i] - local[i]) * denom;
            let mut far = (half[i] - local[i]) * denom;
            if near > far {
                std::mem::swap(&mut near, &mut far);
            }
            tmin = tmin.max(near);
            tmax = tmax.min(far);
            if tmin > tmax {
                return None;
            }
        }
    }
    Some(tmin)
}

impl RayScene {
    /// Walls of thickness `thickness` around `[-h, h]^2`, with `rays` directions precomputed.
    pub(super) fn new(h: Real, thickness: Real, rays: usize) -> Self {
        let walls =
            wall_boxes(h, thickness).map(|(hx, hy, x, y)| Slab { center: vec2(x, y), half: vec2(hx, hy) });
        let n = rays.max(1);
        Self { walls, dirs: (0..n).map(|k| direction(k, n)).collect() }
    }

    /// Range readings of `out.len()` rays from `origin` against `discs` and the walls (see
    /// `World::ray_scan`).
    pub(super) fn scan(&self, discs: &[Obstacle], origin: Vec2, max_range: Real, out: &mut [Real]) {
        let n = out.len().max(1);
        // Only a disc whose surface is within range can be hit within range (a margin keeps the
        // test conservative against rounding).
        let reach = max_range + 1e-9;
        let mut near = [0usize; 64];
        let mut count = 0;
        let mut overflow = false;
        for (k, disc) in discs.iter().enumerate() {
            let (dx, dy) = (disc.center.x - origin.x, disc.center.y - origin.y);
            let r = disc.radius + reach;
            if dx * dx + dy * dy <= r * r {
                if count < near.len() {
                    near[count] = k;
                    count += 1;
                } else {
                    overflow = true;
                }
            }
        }
        for (k, reading) in out.iter_mut().enumerate() {
            let d = if self.dirs.len() == n { self.dirs[k] } else { direction(k, n) };
            let a = d.x * d.x + d.y * d.y;
            let mut best = Real::INFINITY;
            let mut see = |toi: Option<Real>| {
                if let Some(t) = toi.filter(|&t| t <= max_range) {
                    best = best.min(t);
                }
            };
            if overflow {
                discs.iter().for_each(|disc| see(disc_toi(origin, d, a, disc)));
            } else {
                near[..count].iter().for_each(|&j| see(disc_toi(origin, d, a, &discs[j])));
            }
            self.walls.iter().for_each(|w| see(slab_toi(origin, d, max_range, w)));
            *reading = if best.is_finite() { best } else { max_range };
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn hand_computed_hits_on_a_disc_and_the_walls() {
        let disc = [Obstacle { center: vec2(2.0, 0.0), radius: 0.5 }];
        let scene = RayScene::new(5.0, 0.5, 4);
        let mut out = [0.0; 4];
        scene.scan(&disc, vec2(0.0, 0.0), 10.0, &mut out);
        // +x: the disc's near side at 1.5 m; +y, -x, -y: the walls' inner faces at 5 m.
        assert_eq!(out[0], 1.5);
        assert!((out[1] - 5.0).abs() < 1e-12 && (out[2] - 5.0).abs() < 1e-12 && (out[3] - 5.0).abs() < 1e-12);
        // Out of range: the range itself; inside the disc (solid): 0.
        scene.scan(&disc, vec2(0.0, 0.0), 1.0, &mut out);
        assert_eq!(out, [1.0; 4]);
        scene.scan(&disc, vec2(2.1, 0.0), 10.0, &mut out);
        assert_eq!(out, [0.0; 4]);
        // Inside a wall: 0 on every ray.
        scene.scan(&disc, vec2(5.2, 0.0), 10.0, &mut out);
        assert_eq!(out, [0.0; 4]);
        // A grazing ray: the disc of radius 0.5 at (2, 0.5) touched at its bottom by the +x ray.
        let graze = [Obstacle { center: vec2(2.0, 0.5), radius: 0.5 }];
        let mut one = [0.0];
        RayScene::new(5.0, 0.5, 1).scan(&graze, vec2(0.0, 0.0), 10.0, &mut one);
        assert_eq!(one[0], 2.0);
    }
}
