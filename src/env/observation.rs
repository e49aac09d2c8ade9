//! What an agent observes (o_i), the global state s, and the episode statistics.

use serde::{Deserialize, Serialize};

use crate::control::SafetyStats;
use crate::dynamics::LowLevelMetrics;
use crate::math::{Real, Vec2};
use crate::world::{GoalId, Target};

/// The pursuer as an agent sees it (always, or within `sensors.enemy_range` when that is set).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct PursuerSighting {
    /// Position, in m.
    pub position: Vec2,
    /// Velocity, in m/s.
    pub velocity: Vec2,
}

/// The local observation o_i of one UAV.
#[derive(Clone, Debug, Default, PartialEq)]
pub struct Observation {
    /// Agent index.
    pub agent: usize,
    /// Own position, in m.
    pub position: Vec2,
    /// Own velocity, in m/s.
    pub velocity: Vec2,
    /// The pursuer, when in the observation (see [`PursuerSighting`]); `None` means unseen.
    pub pursuer: Option<PursuerSighting>,
    /// All active targets with their urgency (known to every agent, as in the paper).
    pub targets: Vec<Target>,
    /// Range readings for obstacles and walls, in m, counter-clockwise from +x.
    pub rays: Vec<Real>,
    /// The goal the agent currently flies to.
    pub goal: GoalId,
    /// Its direct neighbours (within the communication radius), by index.
    pub neighbours: Vec<usize>,
}

/// Per-episode statistics accumulated by the environment.
#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct EpisodeInfo {
    /// Steps taken.
    pub steps: usize,
    /// Targets whose urgency reached 0.
    pub targets_completed: usize,
    /// Target-steps during which at least one formation covered an active target.
    pub coverage_steps: usize,
    /// Contacts started between a UAV and an obstacle, a wall or another UAV (rapier events).
    pub collisions: usize,
    /// Contacts started between a UAV and the pursuer (captures).
    pub pursuer_contacts: usize,
    /// Smallest UAV-UAV centre distance seen, in m (capped at the communication radius).
    pub min_separation: Real,
    /// Smallest free distance from a UAV's surface to an obstacle's, in m (capped at the arena width).
    pub min_obstacle_gap: Real,
    /// Smallest free distance from a UAV's surface to a wall, in m (capped at the arena width).
    pub min_wall_gap: Real,
    /// The safety filter's counters (all zero when it is disabled).
    pub safety: SafetyStats,
    /// The low layer's figures (max tilt, altitude error, acceleration tracking; zero for the point mass).
    pub low_level: LowLevelMetrics,
    /// Agent-seconds spent within the pursuer's enemy radius (in danger), in s.
    pub threat_time: Real,
    /// CIHRL's E, in s, as `reward.danger_time` defines it (per UAV or the swarm's total);
    /// `None` in files written before it was kept (they meant threat_time / N).
    #[serde(default)]
    pub danger_time: Option<Real>,
    /// Agent-seconds spent in a stable formation (a group of >= `targets.min_members` whose
    /// Hausdorff error is below `targets.max_formation_error`), in s.
    #[serde(default)]
    pub formation_time: Real,
    /// UAVs that touched an obstacle, a wall or another UAV at least once.
    #[serde(default)]
    pub collided_uavs: usize,
}
