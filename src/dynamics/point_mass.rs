//! MPE's point-mass model: `v <- v (1 - damping) + a dt`, speed clamped, `x <- x + v dt`.
//!
//! The position update itself is done by rapier (so contacts are resolved there); this type
//! produces the velocity the body moves with during the step.

use crate::check::config_section;
use serde::{Deserialize, Serialize};

use crate::math::{Real, Vec2, clamp_norm};

config_section! {
    /// Parameters of the point-mass model.
    #[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
    #[serde(default, deny_unknown_fields)]
    pub struct PointMassConfig {
        /// Velocity damping per step, in [0, 1); MPE uses 0.25.
        pub damping: Real = 0.25,
    }
}

/// MPE's semi-implicit point mass with per-body limits.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct PointMass {
    /// Velocity damping per step, in [0, 1).
    pub damping: Real,
    /// Speed limit, in m/s.
    pub max_speed: Real,
    /// Acceleration limit per axis (|a_x|, |a_y| <= max_accel, the safety filter's box), in m/s^2.
    pub max_accel: Real,
}

impl PointMass {
    /// A model with the given damping and limits.
    pub fn new(damping: Real, max_speed: Real, max_accel: Real) -> Self {
        Self { damping, max_speed, max_accel }
    }

    /// The velocity after one step of length `dt` under commanded acceleration `accel`.
    ///
    /// The command is clamped to `max_accel` per axis first (a non-finite command counts as
    /// zero), then MPE's update applies, then the speed limit.
    #[inline]
    pub fn next_velocity(&self, velocity: Vec2, accel: Vec2, dt: Real) -> Vec2 {
        let axis = |a: Real| if a.is_finite() { a.clamp(-self.max_accel, self.max_accel) } else { 0.0 };
        let a = Vec2::new(axis(accel.x), axis(accel.y));
        clamp_norm(velocity * (1.0 - self.damping) + a * dt, self.max_speed)
    }

    /// One full step without contacts: `(x + v' dt, v')`. The world does the same through rapier.
    #[inline]
    pub fn step(&self, position: Vec2, velocity: Vec2, accel: Vec2, dt: Real) -> (Vec2, Vec2) {
        let v = self.next_velocity(velocity, accel, dt);
        (position + v * dt, v)
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::math::vec2;

    #[test]
    fn one_step_matches_mpe_by_hand() {
        let pm = PointMass::new(0.25, 1.0, 3.0);
        // v = 0.4 * 0.75 + 2 * 0.1 = 0.5; x = 1 + 0.5 * 0.1 = 1.05.
        let (x, v) = pm.step(vec2(1.0, 0.0), vec2(0.4, 0.0), vec2(2.0, 0.0), 0.1);
        assert!((v.x - 0.5).abs() < 1e-12 && v.y == 0.0);
        assert!((x.x - 1.05).abs() < 1e-12);
    }

    #[test]
    fn limits_hold_and_terminal_speed_is_the_cap() {
        let pm = PointMass::new(0.25, 1.0, 3.0);
        // A huge command is clamped to 3 m/s^2: from rest v = 0.3.
        let v = pm.next_velocity(Vec2::zeros(), vec2(100.0, 0.0), 0.1);
        assert!((v.x - 0.3).abs() < 1e-12);
        // Without the cap the fixed point would be 0.3 / 0.25 = 1.2 m/s; the cap holds it at 1.
        let mut v = Vec2::zeros();
        for _ in 0..200 {
            v = pm.next_velocity(v, vec2(3.0, 0.0), 0.1);
            assert!(v.norm() <= 1.0 + 1e-12);
        }
        assert!((v.norm() - 1.0).abs() < 1e-9);
    }
}
