//! The DS-CEFC world: rapier2d arena with walls, obstacle discs, UAV and pursuer bodies, the
//! target grid with urgency, range rays (in closed form, `rays.rs`) and neighbour queries.
//!
//! Rank 1: uses `math`, `rng` and rapier2d (only in `world.rs`).

mod config;
mod layout;
mod rays;
mod targets;
#[allow(clippy::module_inception)]
mod world;

pub use config::{
    ArenaConfig, CommConfig, CoverRule, DecayPer, MAX_AGENTS, ObstacleConfig, PursuerConfig, PursuerKind,
    SensorConfig, TargetConfig, UavConfig, WorldConfig,
};
pub use layout::{Obstacle, obstacle_count, place_obstacles, spawn_capacity, spawn_pursuer, spawn_uavs};
pub use targets::{GoalId, Target, TargetSet};
pub use world::{BodyKind, Contact, World};
