//! The closed-form range rays (`World::ray_scan`) against rapier's query pipeline
//! (`World::ray_scan_rapier`, parry's casts over its BVH) on thousands of random scenes: obstacle
//! densities from none to the largest the config allows, several ray counts and ranges, origins
//! anywhere in and around the arena (inside obstacles and walls too). The readings must be equal
//! to the bit; the allowed 1e-9 m is not needed.

use rally::math::vec2;
use rally::rng::{Stream, substream};
use rally::world::{World, WorldConfig};
use rand::RngExt;

#[test]
fn closed_form_rays_equal_rapiers_casts_on_random_scenes() {
    let mut rng = substream(7, Stream::Spawn, 0x5241_5953);
    let (mut rays_checked, mut hits, mut inside) = (0usize, 0usize, 0usize);
    for scene in 0..400u64 {
        let mut cfg = WorldConfig::default();
        cfg.obstacles.density = [0.0, 0.01, 0.03, 0.08, 0.2][scene as usize % 5];
        cfg.obstacles.radius = rng.random_range(0.1..1.0);
        cfg.obstacles.target_clearance = 0.2;
        cfg.obstacles.spawn_clearance = 0.2;
        cfg.obstacles.min_gap = 0.1;
        cfg.sensors.rays = [8, 1, 3, 16, 360][scene as usize % 5];
        let world = World::new(&cfg, 0.1, scene);
        let h = cfg.arena.half_width + cfg.arena.wall_thickness + 0.5;
        let range = rng.random_range(0.5..25.0);
        for k in 0..10 {
            // Most origins in the arena; some on an obstacle's centre; some in or beyond a wall.
            let origin = match (k, world.obstacles().first()) {
                (0, Some(o)) => o.center + vec2(0.01, -0.02),
                (1, _) => vec2(rng.random_range(-h..h), cfg.arena.half_width + 0.2),
                _ => vec2(rng.random_range(-h..h), rng.random_range(-h..h)),
            };
            // The configured ray count (its directions precomputed) and another one.
            for n in [cfg.sensors.rays, 7] {
                let (mut fast, mut reference) = (vec![0.0; n], vec![0.0; n]);
                world.ray_scan(origin, range, &mut fast);
                world.ray_scan_rapier(origin, range, &mut reference);
                for (j, (a, b)) in fast.iter().zip(&reference).enumerate() {
                    assert_eq!(
                        a.to_bits(),
                        b.to_bits(),
                        "scene {scene}, origin {origin:?}, range {range}, ray {j} of {n}: closed form {a}, rapier {b}"
                    );
                    hits += usize::from(*b < range);
                    inside += usize::from(*b == 0.0);
                }
                rays_checked += n;
            }
        }
    }
    // The scenes exercised all three outcomes: hits, misses at full range, origins inside bodies.
    assert!(
        rays_checked > 100_000 && hits > rays_checked / 4 && hits < rays_checked,
        "{hits} of {rays_checked}"
    );
    assert!(inside > 100, "{inside} readings from inside a body");
}
