//! [`World`]: the rapier2d scene of one episode (arena walls, obstacles, UAVs, the pursuer) with
//! its sensors (range rays, neighbour queries, clearance) and contact events.
//!
//! The only file that names rapier. Bodies are dynamic discs whose velocity the low layer sets
//! before each step; rapier integrates positions and resolves contacts, and the post-contact
//! velocities are read back as the next state.

use std::sync::Mutex;

use rapier2d_f64::prelude::*;

use crate::math::{Real, Vec2, vec2};
use crate::rng::{Stream, stream};

use super::config::WorldConfig;
use super::layout::{Obstacle, place_obstacles, spawn_pursuer, spawn_uavs};
use super::rays::{RayScene, wall_boxes};
use super::targets::TargetSet;

const G_UAV: Group = Group::GROUP_1;
const G_PURSUER: Group = Group::GROUP_2;
const G_OBSTACLE: Group = Group::GROUP_3;
const G_WALL: Group = Group::GROUP_4;

/// What a collider belongs to.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash)]
pub enum BodyKind {
    /// UAV `i`.
    Uav(usize),
    /// The pursuer.
    Pursuer,
    /// Obstacle `k`.
    Obstacle(usize),
    /// An arena wall.
    Wall,
}

impl BodyKind {
    fn encode(self) -> u128 {
        match self {
            BodyKind::Uav(i) => (1u128 << 64) | i as u128,
            BodyKind::Pursuer => 2u128 << 64,
            BodyKind::Obstacle(k) => (3u128 << 64) | k as u128,
            BodyKind::Wall => 4u128 << 64,
        }
    }

    fn decode(data: u128) -> Option<Self> {
        let idx = (data & u64::MAX as u128) as usize;
        match data >> 64 {
            1 => Some(BodyKind::Uav(idx)),
            2 => Some(BodyKind::Pursuer),
            3 => Some(BodyKind::Obstacle(idx)),
            4 => Some(BodyKind::Wall),
            _ => None,
        }
    }
}

/// A contact that started during the last step.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct Contact {
    /// One body (always a UAV or the pursuer; obstacles and walls never touch each other).
    pub a: BodyKind,
    /// The other body.
    pub b: BodyKind,
}

#[derive(Default)]
struct EventCollector {
    started: Mutex<Vec<(ColliderHandle, ColliderHandle)>>,
}

impl EventHandler for EventCollector {
    fn handle_collision_event(
        &self,
        _bodies: &RigidBodySet,
        _colliders: &ColliderSet,
        event: CollisionEvent,
        _pair: Option<&ContactPair>,
    ) {
        if let (CollisionEvent::Started(a, b, _), Ok(mut v)) = (event, self.started.lock()) {
            v.push((a, b));
        }
    }

    fn handle_contact_force_event(
        &self,
        _dt: Real,
        _bodies: &RigidBodySet,
        _colliders: &ColliderSet,
        _pair: &ContactPair,
        _total_force_magnitude: Real,
    ) {
    }

    fn handle_soft_body_tear_event(&self, _soft_bodies: &SoftBodySet, _event: &SoftBodyTearEvent) {}
}

#[inline]
fn to_r(v: Vec2) -> Vector {
    Vector::new(v.x, v.y)
}

#[inline]
fn from_r(v: Vector) -> Vec2 {
    vec2(v.x, v.y)
}

/// The physical scene of one episode.
pub struct World {
    cfg: WorldConfig,
    physics: PhysicsWorld,
    events: EventCollector,
    uav_bodies: Vec<RigidBodyHandle>,
    pursuer_body: RigidBodyHandle,
    obstacles: Vec<Obstacle>,
    targets: TargetSet,
    positions: Vec<Vec2>,
    velocities: Vec<Vec2>,
    pursuer_pos: Vec2,
    pursuer_vel: Vec2,
    contacts: Vec<Contact>,
    time_step: usize,
    rays: RayScene,
}

impl World {
    /// Builds the scene of episode `seed`: obstacles, spawns and first targets, each from its own
    /// named stream. `dt` is the step length in s.
    pub fn new(cfg: &WorldConfig, dt: Real, seed: u64) -> Self {
        let targets = TargetSet::new(&cfg.targets, stream(seed, Stream::Targets));
        let obstacles = place_obstacles(cfg, targets.grid(), &mut stream(seed, Stream::Obstacles));
        let positions = spawn_uavs(cfg, &mut stream(seed, Stream::Spawn));
        let pursuer_pos = spawn_pursuer(cfg, &positions, &obstacles, &mut stream(seed, Stream::Pursuer));

        let mut physics = PhysicsWorld {
            gravity: Vector::ZERO,
            integration_parameters: IntegrationParameters { dt, ..IntegrationParameters::default() },
            ..PhysicsWorld::default()
        };

        let h = cfg.arena.half_width;
        let t = cfg.arena.wall_thickness;
        let [(hx, hy, x, y), rest @ ..] = wall_boxes(h, t);
        let (walls, _) = physics.insert(RigidBodyBuilder::fixed(), wall(hx, hy, x, y));
        for (hx, hy, x, y) in rest {
            physics.insert_collider(wall(hx, hy, x, y), Some(walls));
        }
        for (k, o) in obstacles.iter().enumerate() {
            let collider = ColliderBuilder::ball(o.radius)
                .translation(to_r(o.center))
                .friction(0.0)
                .restitution(0.0)
                .collision_groups(InteractionGroups::new(G_OBSTACLE, Group::ALL, InteractionTestMode::And))
                .user_data(BodyKind::Obstacle(k).encode());
            physics.insert_collider(collider, None);
        }
        let uav_bodies = positions
            .iter()
            .enumerate()
            .map(|(i, &p)| {
                let (body, _) = physics.insert(disc_body(p), disc(cfg.uav.radius, G_UAV, BodyKind::Uav(i)));
                body
            })
            .collect();
        let (pursuer_body, _) =
            physics.insert(disc_body(pursuer_pos), disc(cfg.pursuer.radius, G_PURSUER, BodyKind::Pursuer));
        // Brings the broad phase up to date so sensors work before the first step.
        physics.detect_collisions(&(), &());

        let n = positions.len();
        let rays = RayScene::new(h, t, cfg.sensors.rays);
        Self {
            cfg: cfg.clone(),
            physics,
            events: EventCollector::default(),
            uav_bodies,
            pursuer_body,
            obstacles,
            targets,
            positions,
            velocities: vec![Vec2::zeros(); n],
            pursuer_pos,
            pursuer_vel: Vec2::zeros(),
            contacts: Vec::new(),
            time_step: 0,
            rays,
        }
    }

    /// The configuration this world was built from.
    pub fn config(&self) -> &WorldConfig {
        &self.cfg
    }

    /// Number of UAVs.
    pub fn num_uavs(&self) -> usize {
        self.positions.len()
    }

    /// Steps taken since construction.
    pub fn time_step(&self) -> usize {
        self.time_step
    }

    /// UAV positions, in m.
    pub fn positions(&self) -> &[Vec2] {
        &self.positions
    }

    /// UAV velocities, in m/s.
    pub fn velocities(&self) -> &[Vec2] {
        &self.velocities
    }

    /// Pursuer position, in m.
    pub fn pursuer_position(&self) -> Vec2 {
        self.pursuer_pos
    }

    /// Pursuer velocity, in m/s.
    pub fn pursuer_velocity(&self) -> Vec2 {
        self.pursuer_vel
    }

    /// The obstacle discs.
    pub fn obstacles(&self) -> &[Obstacle] {
        &self.obstacles
    }

    /// The goal grid and active targets.
    pub fn targets(&self) -> &TargetSet {
        &self.targets
    }

    /// Mutable access to the targets (coverage is applied by the environment).
    pub fn targets_mut(&mut self) -> &mut TargetSet {
        &mut self.targets
    }

    /// Contacts that started during the last step.
    pub fn contacts(&self) -> &[Contact] {
        &self.contacts
    }

    /// Sets the velocity UAV `i` moves with during the next step.
    pub fn set_uav_velocity(&mut self, i: usize, v: Vec2) {
        if let Some(&h) = self.uav_bodies.get(i) {
            self.physics.bodies[h].set_linvel(to_r(v), true);
        }
    }

    /// Sets UAV `i`'s body velocity after a step and what `velocities()` reports (the low
    /// layer's end-of-step velocity).
    pub fn sync_uav_velocity(&mut self, i: usize, v: Vec2) {
        if let Some(&h) = self.uav_bodies.get(i) {
            self.physics.bodies[h].set_linvel(to_r(v), true);
            self.velocities[i] = v;
        }
    }

    /// Sets the velocity the pursuer moves with during the next step.
    pub fn set_pursuer_velocity(&mut self, v: Vec2) {
        self.physics.bodies[self.pursuer_body].set_linvel(to_r(v), true);
    }

    /// Advances the physics by one step and reads back positions, velocities and new contacts.
    pub fn step(&mut self) {
        self.physics.step_with_events(&(), &self.events);
        for (i, &h) in self.uav_bodies.iter().enumerate() {
            let b = &self.physics.bodies[h];
            self.positions[i] = from_r(b.translation());
            self.velocities[i] = from_r(b.linvel());
        }
        let b = &self.physics.bodies[self.pursuer_body];
        self.pursuer_pos = from_r(b.translation());
        self.pursuer_vel = from_r(b.linvel());
        self.contacts.clear();
        if let Ok(mut started) = self.events.started.lock() {
            for (a, b) in started.drain(..) {
                let colliders = &self.physics.colliders;
                let kind = |h: ColliderHandle| colliders.get(h).and_then(|c| BodyKind::decode(c.user_data));
                if let (Some(a), Some(b)) = (kind(a), kind(b)) {
                    self.contacts.push(Contact { a, b });
                }
            }
        }
        self.time_step += 1;
    }

    /// Range readings of `out.len()` rays from `origin`, evenly spaced counter-clockwise from +x,
    /// against obstacles and walls only; a ray that hits nothing reads `max_range`, one that
    /// starts inside a body 0. Computed in closed form (`rays.rs`), equal to
    /// [`World::ray_scan_rapier`]'s readings.
    pub fn ray_scan(&self, origin: Vec2, max_range: Real, out: &mut [Real]) {
        self.rays.scan(&self.obstacles, origin, max_range, out);
    }

    /// The same readings through rapier's query pipeline (parry's ray casts over its BVH): the
    /// reference the closed form is checked and benchmarked against.
    pub fn ray_scan_rapier(&self, origin: Vec2, max_range: Real, out: &mut [Real]) {
        let groups = InteractionGroups::new(Group::ALL, G_OBSTACLE | G_WALL, InteractionTestMode::And);
        let qp = self.physics.query_pipeline_with_filter(QueryFilter::default().groups(groups));
        let n = out.len().max(1);
        for (k, r) in out.iter_mut().enumerate() {
            let a = std::f64::consts::TAU * k as Real / n as Real;
            let ray = Ray::new(to_r(origin), Vector::new(a.cos(), a.sin()));
            *r = qp.cast_ray(&ray, max_range, true).map_or(max_range, |(_, toi)| toi);
        }
    }

    /// Indices of the UAVs (other than `i`) whose centres are closer than `radius` to UAV `i`'s,
    /// in increasing index order, through rapier's broad phase.
    pub fn neighbours(&self, i: usize, radius: Real, out: &mut Vec<usize>) {
        out.clear();
        let Some(&p) = self.positions.get(i) else { return };
        let r_uav = self.cfg.uav.radius;
        let groups = InteractionGroups::new(Group::ALL, G_UAV, InteractionTestMode::And);
        let shape = Ball::new((radius - r_uav).max(1e-6));
        for (_, c) in self.physics.intersect_shape(
            Pose::from_translation(to_r(p)),
            &shape,
            QueryFilter::default().groups(groups),
        ) {
            if let Some(BodyKind::Uav(j)) = BodyKind::decode(c.user_data)
                && j != i
                && (self.positions[j] - p).norm() < radius
            {
                out.push(j);
            }
        }
        out.sort_unstable();
    }

    /// Teleports UAV `i` (hand-built scenes, tests). Sensors see the new state at once.
    pub fn set_uav_state(&mut self, i: usize, position: Vec2, velocity: Vec2) {
        let Some(&h) = self.uav_bodies.get(i) else { return };
        let b = &mut self.physics.bodies[h];
        b.set_translation(to_r(position), true);
        b.set_linvel(to_r(velocity), true);
        self.positions[i] = position;
        self.velocities[i] = velocity;
        self.physics.detect_collisions(&(), &());
    }

    /// Teleports the pursuer (hand-built scenes, tests).
    pub fn set_pursuer_state(&mut self, position: Vec2, velocity: Vec2) {
        let b = &mut self.physics.bodies[self.pursuer_body];
        b.set_translation(to_r(position), true);
        b.set_linvel(to_r(velocity), true);
        self.pursuer_pos = position;
        self.pursuer_vel = velocity;
        self.physics.detect_collisions(&(), &());
    }

    /// Moves the pursuer far outside the arena, where it touches and threatens nothing (used
    /// when `pursuer.kind = "none"`).
    pub fn park_pursuer(&mut self) {
        let far = 10.0 * (self.cfg.arena.half_width + self.cfg.arena.wall_thickness);
        let p = vec2(far, far);
        let b = &mut self.physics.bodies[self.pursuer_body];
        b.set_translation(to_r(p), false);
        b.set_linvel(Vector::ZERO, false);
        self.pursuer_pos = p;
        self.pursuer_vel = Vec2::zeros();
    }

    /// Free distance from UAV `i`'s surface to the nearest obstacle's, in m (0 if touching,
    /// infinite without obstacles).
    pub fn obstacle_gap(&self, i: usize) -> Real {
        let Some(&p) = self.positions.get(i) else { return Real::INFINITY };
        let d =
            self.obstacles.iter().map(|o| (p - o.center).norm() - o.radius).fold(Real::INFINITY, Real::min);
        (d - self.cfg.uav.radius).max(0.0)
    }

    /// Free distance from UAV `i`'s surface to the nearest wall, in m (0 if touching).
    pub fn wall_gap(&self, i: usize) -> Real {
        let Some(&p) = self.positions.get(i) else { return Real::INFINITY };
        let h = self.cfg.arena.half_width;
        ((h - p.x.abs()).min(h - p.y.abs()) - self.cfg.uav.radius).max(0.0)
    }

    /// Free distance from UAV `i`'s surface to the nearest obstacle or wall, in m (0 if touching).
    pub fn static_clearance(&self, i: usize) -> Real {
        self.obstacle_gap(i).min(self.wall_gap(i))
    }
}

fn wall(hx: Real, hy: Real, x: Real, y: Real) -> ColliderBuilder {
    ColliderBuilder::cuboid(hx, hy)
        .translation(Vector::new(x, y))
        .friction(0.0)
        .restitution(0.0)
        .collision_groups(InteractionGroups::new(G_WALL, Group::ALL, InteractionTestMode::And))
        .user_data(BodyKind::Wall.encode())
}

fn disc_body(p: Vec2) -> RigidBodyBuilder {
    RigidBodyBuilder::dynamic().translation(to_r(p)).lock_rotations().linear_damping(0.0).can_sleep(false)
}

fn disc(radius: Real, group: Group, kind: BodyKind) -> ColliderBuilder {
    ColliderBuilder::ball(radius)
        .friction(0.0)
        .restitution(0.0)
        .active_events(ActiveEvents::COLLISION_EVENTS)
        .collision_groups(InteractionGroups::new(group, Group::ALL, InteractionTestMode::And))
        .user_data(kind.encode())
}
