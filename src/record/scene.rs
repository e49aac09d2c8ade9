//! `/scene`: the arena as a `foxglove.SceneUpdate`, so Foxglove's 3D panel shows a run with no
//! custom code. Every entity is in frame `world` (x, y in m, z up) and replaces the entity of
//! the same id from the previous update, so seeking to any update shows the whole scene.
//!
//! The entities that never move (walls, goal grid, obstacles) are encoded once per episode and
//! their bytes put in front of every update: protobuf merges repeated fields of concatenated
//! messages, so the result is one `SceneUpdate` with all entities, at a fraction of the cost.
//! They carry the episode's start time as their timestamp.
//!
//! UAVs are spheres coloured by role with a label (id, role, goal), and one line list draws
//! every UAV's line to its goal;
//! the pursuer is a dark sphere over a translucent disc of the enemy radius; obstacles are
//! cylinders; active targets are discs whose diameter and colour follow their urgency; the goal
//! grid and the arena walls are drawn thin and grey.

use foxglove::messages::{
    Color, CylinderPrimitive, LinePrimitive, Point3, Pose, Quaternion, SceneEntity, SceneUpdate,
    SpherePrimitive, TextPrimitive, Timestamp, Vector3, line_primitive,
};

use crate::decision::Role;
use crate::env::SwarmEnv;
use crate::math::{Real, Vec2};
use crate::world::{GoalId, PursuerKind};

/// The frame every entity is in.
pub const FRAME: &str = "world";

/// The colour of a role (unassigned before the first decision), as RGB bytes; shared with the
/// rendered frames so both views agree.
pub fn role_rgb(role: Option<Role>) -> [u8; 3] {
    match role {
        Some(Role::Commander) => [214, 69, 50],
        Some(Role::Coordinator) => [235, 160, 30],
        Some(Role::Executor) => [45, 120, 220],
        Some(Role::Decoy) => [150, 80, 200],
        None => [140, 140, 140],
    }
}

/// Colour of a target of urgency `kappa` in [0, 1]: red when urgent, through amber, to green.
pub fn urgency_rgb(kappa: Real) -> [u8; 3] {
    let k = kappa.clamp(0.0, 1.0);
    let lerp = |a: f64, b: f64, t: f64| (a + (b - a) * t).round() as u8;
    if k >= 0.5 {
        let t = (k - 0.5) * 2.0;
        [lerp(240.0, 220.0, t), lerp(180.0, 40.0, t), lerp(40.0, 40.0, t)]
    } else {
        let t = k * 2.0;
        [lerp(60.0, 240.0, t), lerp(170.0, 180.0, t), lerp(80.0, 40.0, t)]
    }
}

/// The label of a role, as the prompts write it, or `unassigned`.
pub fn role_name(role: Option<Role>) -> &'static str {
    role.map_or("unassigned", Role::name)
}

fn color(rgb: [u8; 3], a: f64) -> Option<Color> {
    Some(Color { r: rgb[0] as f64 / 255.0, g: rgb[1] as f64 / 255.0, b: rgb[2] as f64 / 255.0, a })
}

fn pose(x: f64, y: f64, z: f64) -> Option<Pose> {
    Some(Pose {
        position: Some(Vector3 { x, y, z }),
        orientation: Some(Quaternion { x: 0.0, y: 0.0, z: 0.0, w: 1.0 }),
    })
}

fn size(x: f64, y: f64, z: f64) -> Option<Vector3> {
    Some(Vector3 { x, y, z })
}

fn point(p: Vec2, z: f64) -> Point3 {
    Point3 { x: p.x, y: p.y, z }
}

fn text(p: Vec2, z: f64, rgb: [u8; 3], s: String) -> TextPrimitive {
    TextPrimitive {
        pose: pose(p.x, p.y, z),
        billboard: true,
        font_size: 13.0,
        scale_invariant: true,
        color: color(rgb, 1.0),
        text: s,
    }
}

fn cylinder(p: Vec2, diameter: f64, height: f64, rgb: [u8; 3], a: f64) -> CylinderPrimitive {
    CylinderPrimitive {
        pose: pose(p.x, p.y, height / 2.0),
        size: size(diameter, diameter, height),
        bottom_scale: 1.0,
        top_scale: 1.0,
        color: color(rgb, a),
    }
}

fn sphere(p: Vec2, diameter: f64, z: f64, rgb: [u8; 3]) -> SpherePrimitive {
    SpherePrimitive {
        pose: pose(p.x, p.y, z),
        size: size(diameter, diameter, diameter),
        color: color(rgb, 1.0),
    }
}

/// Converts a log time in ns to Foxglove's timestamp.
pub fn timestamp(nanos: u64) -> Timestamp {
    let sec = u32::try_from(nanos / 1_000_000_000).unwrap_or(u32::MAX);
    Timestamp::new(sec, (nanos % 1_000_000_000) as u32)
}

fn entity(id: String, nanos: u64) -> SceneEntity {
    SceneEntity {
        timestamp: Some(timestamp(nanos)),
        frame_id: FRAME.to_string(),
        id,
        lifetime: None,
        frame_locked: false,
        ..SceneEntity::default()
    }
}

/// The entities that never move: the arena walls with the goal grid (`arena`) and the obstacles
/// (`obstacles`), stamped `nanos`.
pub fn static_entities(env: &SwarmEnv, nanos: u64) -> Vec<SceneEntity> {
    let cfg = env.config();
    let grey = [150, 150, 150];
    let h = cfg.world.arena.half_width;
    let mut arena = entity("arena".into(), nanos);
    arena.lines.push(LinePrimitive {
        r#type: line_primitive::Type::LineLoop as i32,
        pose: pose(0.0, 0.0, 0.0),
        thickness: 2.0,
        scale_invariant: true,
        points: [(-h, -h), (h, -h), (h, h), (-h, h)].iter().map(|&(x, y)| Point3 { x, y, z: 0.0 }).collect(),
        color: color([90, 90, 90], 1.0),
        ..LinePrimitive::default()
    });
    for (g, &p) in env.goal_points().iter().enumerate() {
        arena.cylinders.push(cylinder(p, 0.3, 0.01, grey, 0.8));
        arena.texts.push(text(p, 0.05, grey, format!("g{g}")));
    }
    let mut obstacles = entity("obstacles".into(), nanos);
    obstacles.cylinders.extend(
        env.world().obstacles().iter().map(|o| cylinder(o.center, 2.0 * o.radius, 1.0, [95, 95, 95], 1.0)),
    );
    vec![arena, obstacles]
}

/// The entities that move, stamped `nanos`: active targets (`target/K`, by slot), UAVs
/// (`uav/I`) with their current `roles` and `goals` (the goals of a decision round not yet
/// applied to `env`), their lines to their goals (`goal_lines`), and the pursuer (`pursuer`,
/// when there is one).
pub fn dynamic_entities(
    env: &SwarmEnv,
    roles: &[Option<Role>],
    goals: &[GoalId],
    nanos: u64,
) -> Vec<SceneEntity> {
    let cfg = env.config();
    let world = env.world();
    let mut entities = Vec::with_capacity(world.num_uavs() + 4);
    // Targets: a slot keeps its id when the target moves to another grid point.
    let cover = cfg.world.targets.cover_radius;
    for (k, t) in world.targets().active().iter().enumerate() {
        let rgb = urgency_rgb(t.urgency);
        let mut e = entity(format!("target/{k}"), nanos);
        let d = 2.0 * cover * t.urgency.clamp(0.05, 1.0);
        e.cylinders.push(cylinder(t.position, d, 0.02, rgb, 0.45));
        e.texts.push(text(t.position, 0.3, rgb, format!("target g{} urgency {:.2}", t.goal, t.urgency)));
        entities.push(e);
    }
    let r = cfg.world.uav.radius;
    let grid = env.goal_points();
    // One line list for every UAV's line to its goal: a line per UAV entity would repeat a
    // pose and a colour eight times over for a faint hint.
    let mut lines = entity("goal_lines".into(), nanos);
    let mut goal_lines = LinePrimitive {
        r#type: line_primitive::Type::LineList as i32,
        pose: pose(0.0, 0.0, 0.0),
        thickness: 1.0,
        scale_invariant: true,
        color: color([120, 120, 120], 0.5),
        ..LinePrimitive::default()
    };
    for (i, (&p, &g)) in world.positions().iter().zip(goals).enumerate() {
        let role = roles.get(i).copied().flatten();
        let rgb = role_rgb(role);
        let mut e = entity(format!("uav/{i}"), nanos);
        e.spheres.push(sphere(p, 2.0 * r, 0.3, rgb));
        if let Some(&goal) = grid.get(g) {
            goal_lines.points.extend([point(p, 0.3), point(goal, 0.02)]);
        }
        e.texts.push(text(p, 0.6, rgb, format!("{i} {} g{g}", role_name(role))));
        entities.push(e);
    }
    lines.lines.push(goal_lines);
    entities.push(lines);
    if cfg.world.pursuer.kind != PursuerKind::None {
        let p = world.pursuer_position();
        let mut e = entity("pursuer".into(), nanos);
        e.spheres.push(sphere(p, 2.0 * cfg.world.pursuer.radius, 0.3, [30, 30, 30]));
        e.cylinders.push(cylinder(p, 2.0 * cfg.reward.enemy_radius, 0.01, [200, 40, 40], 0.12));
        e.texts.push(text(p, 0.7, [200, 40, 40], "pursuer".into()));
        entities.push(e);
    }
    entities
}

/// The whole scene of `env` at simulated time `nanos`: [`static_entities`] then
/// [`dynamic_entities`].
pub fn scene_update(env: &SwarmEnv, roles: &[Option<Role>], goals: &[GoalId], nanos: u64) -> SceneUpdate {
    let mut entities = static_entities(env, nanos);
    entities.extend(dynamic_entities(env, roles, goals, nanos));
    SceneUpdate { deletions: Vec::new(), entities }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn urgency_colour_runs_from_red_to_green() {
        let hot = urgency_rgb(1.0);
        let cold = urgency_rgb(0.0);
        assert!(hot[0] > hot[1], "urgent is red: {hot:?}");
        assert!(cold[1] > cold[0], "done is green: {cold:?}");
        assert_eq!(urgency_rgb(7.0), hot, "clamped");
    }

    #[test]
    fn timestamps_split_seconds_and_nanoseconds() {
        let t = timestamp(12_300_000_001);
        assert_eq!((t.sec(), t.nsec()), (12, 300_000_001));
    }
}
