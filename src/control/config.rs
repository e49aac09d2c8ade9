//! Parameters of the formation controller (grouping, slots, PD gains, repulsions).

use serde::{Deserialize, Serialize};

use crate::check::{Check, config_section};
use crate::math::Real;

config_section! {
    /// The `[control]` section.
    #[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
    #[serde(default, deny_unknown_fields)]
    pub struct ControlConfig {
        /// Radius of the regular polygon the first ring of a formation sits on, in m.
        pub formation_radius: Real = 0.8 => positive,
        /// Smallest centre distance between neighbouring slots, in m: a ring grows beyond
        /// `formation_radius` when its polygon would be tighter (6-8 members at 0.8 m). The default:
        /// an 0.8 m free gap between 0.1 m discs, clear of the 0.5 m where the collision penalty K
        /// starts and of the safety filter's margin, with 0.3 m left for tracking error.
        pub min_slot_spacing: Real = 1.0 => non_negative,
        /// Extra radius of each further ring when a group larger than `max_group` splits, in m.
        pub ring_spacing: Real = 0.8 => positive,
        /// Largest formation (the paper's C_max); larger groups split into rings. (C_min,
        /// the smallest group that counts as a formation, is `targets.min_members`.)
        pub max_group: usize = 8 => int_in(1, crate::world::MAX_AGENTS),
        /// PD position gain towards the slot, in 1/s^2.
        pub kp: Real = 2.0 => non_negative,
        /// PD velocity gain, in 1/s (on top of the model's own damping).
        pub kd: Real = 0.5 => non_negative,
        /// The pursuer repels agents closer than this, in m.
        pub pursuer_radius: Real = 2.0 => non_negative,
        /// Flee acceleration from the pursuer, in m/s^2. Inside `pursuer_radius` the command blends
        /// from slot tracking (weight 1 - w) to fleeing (weight w), w rising linearly from 0 at the
        /// radius to 1 at contact.
        pub pursuer_gain: Real = 3.0 => non_negative,
        /// Obstacles and walls repel agents whose free distance is below this, in m (0 disables).
        pub obstacle_range: Real = 1.0 => non_negative,
        /// Obstacle repulsion at contact, falling linearly to 0 at `obstacle_range`, in m/s^2; an
        /// obstacle ahead adds the same amount sideways so agents slide around it.
        pub obstacle_gain: Real = 4.0 => non_negative,
        /// Neighbours repel each other when their free gap is below this, in m (0 disables).
        pub separation_range: Real = 0.6 => non_negative,
        /// Separation push at contact, falling linearly to 0 at `separation_range`, in m/s^2.
        pub separation_gain: Real = 3.0 => non_negative,
    }
}

impl ControlConfig {
    /// The first value outside its range (keys inside `[control]`).
    pub fn check(&self) -> Check {
        self.check_fields()
    }
}
