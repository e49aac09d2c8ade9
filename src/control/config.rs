//! Parameters of the formation controller (grouping, slots, PD gains, repulsions).

use serde::{Deserialize, Serialize};

use crate::math::Real;

/// The `[control]` section.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct ControlConfig {
    /// Radius of the regular polygon the first ring of a formation sits on, in m. Default 0.8.
    pub formation_radius: Real,
    /// Extra radius of each further ring when a group larger than `max_group` splits, in m. Default 0.8.
    pub ring_spacing: Real,
    /// Smallest group that is a formation (the paper's C_min). Default 3.
    pub min_group: usize,
    /// Largest formation (the paper's C_max); larger groups split into rings. Default 8.
    pub max_group: usize,
    /// PD position gain towards the slot, in 1/s^2. Default 2.0.
    pub kp: Real,
    /// PD velocity gain, in 1/s (on top of the model's own damping). Default 0.5.
    pub kd: Real,
    /// The pursuer repels agents closer than this, in m. Default 2.0.
    pub pursuer_radius: Real,
    /// Pursuer repulsion at contact, falling linearly to 0 at `pursuer_radius`, in m/s^2. Default 6.0.
    pub pursuer_gain: Real,
    /// Obstacles and walls repel agents whose free distance is below this, in m (0 disables). Default 0.6.
    pub obstacle_range: Real,
    /// Obstacle repulsion at contact, falling linearly to 0 at `obstacle_range`, in m/s^2. Default 3.0.
    pub obstacle_gain: Real,
    /// Neighbours repel each other when their free gap is below this, in m (0 disables). Default 0.3.
    pub separation_range: Real,
    /// Separation push at contact, falling linearly to 0 at `separation_range`, in m/s^2. Default 3.0.
    pub separation_gain: Real,
}

impl Default for ControlConfig {
    fn default() -> Self {
        Self {
            formation_radius: 0.8,
            ring_spacing: 0.8,
            min_group: 3,
            max_group: 8,
            kp: 2.0,
            kd: 0.5,
            pursuer_radius: 2.0,
            pursuer_gain: 6.0,
            obstacle_range: 0.6,
            obstacle_gain: 3.0,
            separation_range: 0.3,
            separation_gain: 3.0,
        }
    }
}
