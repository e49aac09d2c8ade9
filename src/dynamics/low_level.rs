//! [`LowLevel`]: the seam between the environment and the low layer pi_L, implemented by
//! [`super::PointMass`] and by [`super::Px4Swarm`]; [`super::make_low_level`] builds the configured one.
//!
//! Per environment step the env asks each agent's model for the constant velocity its rapier
//! body moves with ([`LowLevel::advance`]), lets rapier integrate and resolve contacts, then
//! hands the body's post-step state back ([`LowLevel::sync`]) and writes the returned velocity
//! on the body. Collisions and sensors therefore stay in the one rapier world whatever the model.

use crate::math::{Real, Vec2};

use super::point_mass::PointMass;

/// Per-episode statistics of the low layer (zeros for models that have no attitude).
#[derive(Clone, Copy, Debug, Default, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct LowLevelMetrics {
    /// Largest tilt of any vehicle, in deg.
    pub max_tilt_deg: Real,
    /// Largest |altitude - altitude setpoint| of any vehicle, in m.
    pub max_altitude_error: Real,
    /// RMS over agents and steps of |acceleration setpoint - realised mean acceleration of the
    /// step|, in m/s^2.
    pub rms_accel_error: Real,
    /// Non-finite acceleration commands received (each was treated as zero).
    pub rejected_setpoints: usize,
}

/// One vehicle's attitude and actuator state, for logs.
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct Telemetry {
    /// Roll, in rad (PX4 convention: FRD body, right wing down positive).
    pub roll: Real,
    /// Pitch, in rad (nose up positive).
    pub pitch: Real,
    /// Yaw, in rad (from north, clockwise seen from above).
    pub yaw: Real,
    /// Altitude, in m.
    pub altitude: Real,
    /// Collective thrust setpoint, normalised in [0, 1].
    pub thrust_setpoint: Real,
    /// Motor commands from the mixer, each in [0, 1] (PX4 order: front right, rear left, front
    /// left, rear right).
    pub motors: [Real; 4],
}

/// The low layer of all agents of one environment.
pub trait LowLevel: Send {
    /// Start of an episode: one vehicle per agent at these horizontal positions, at rest.
    fn reset(&mut self, positions: &[Vec2]);

    /// Puts agent `i` at `position` with horizontal `velocity`, level and trimmed (hand-built scenes).
    fn place(&mut self, i: usize, position: Vec2, velocity: Vec2);

    /// The constant velocity the rapier body of agent `i` should move with during the next step
    /// of length `dt`, given its current body `velocity` and the commanded horizontal
    /// acceleration `accel` (m/s^2). The quadrotor runs its inner loop for `dt` and returns the
    /// mean velocity over the step (displacement / dt), so rapier's position equals the model's.
    fn advance(&mut self, i: usize, velocity: Vec2, accel: Vec2, dt: Real) -> Vec2;

    /// After the physics step: the body's actual `position` and `velocity`. When they differ
    /// from the model's prediction (a contact, or the scene was edited) the model adopts the
    /// position and the velocity change. Returns the velocity the body should carry into
    /// observations: for the point mass `velocity` itself, for the quadrotor its velocity at
    /// the end of the step (not the step's mean).
    fn sync(&mut self, i: usize, position: Vec2, velocity: Vec2) -> Vec2;

    /// Episode metrics so far.
    fn metrics(&self) -> LowLevelMetrics;

    /// Attitude and motor commands of agent `i`, for models that have them.
    fn telemetry(&self, i: usize) -> Option<Telemetry>;
}

impl LowLevel for PointMass {
    fn reset(&mut self, _positions: &[Vec2]) {}

    fn place(&mut self, _i: usize, _position: Vec2, _velocity: Vec2) {}

    /// Exactly [`PointMass::next_velocity`]; a non-finite command counts as zero so rapier
    /// never sees a NaN velocity.
    #[inline]
    fn advance(&mut self, _i: usize, velocity: Vec2, accel: Vec2, dt: Real) -> Vec2 {
        let accel = if accel.iter().all(|a| a.is_finite()) { accel } else { Vec2::zeros() };
        self.next_velocity(velocity, accel, dt)
    }

    #[inline]
    fn sync(&mut self, _i: usize, _position: Vec2, velocity: Vec2) -> Vec2 {
        velocity
    }

    fn metrics(&self) -> LowLevelMetrics {
        LowLevelMetrics::default()
    }

    fn telemetry(&self, _i: usize) -> Option<Telemetry> {
        None
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::dynamics::{DynamicsConfig, make_low_level};
    use crate::math::vec2;

    #[test]
    fn point_mass_seam_reproduces_next_velocity_exactly() {
        let pm = PointMass::new(0.25, 1.0, 3.0);
        let mut low = make_low_level(&DynamicsConfig::default(), 1.0, 3.0);
        low.reset(&[vec2(0.0, 0.0)]);
        let mut v = vec2(0.1, -0.2);
        for k in 0..200 {
            let a = vec2((k as Real * 0.37).sin() * 4.0, (k as Real * 0.11).cos() * 2.0);
            let expect = pm.next_velocity(v, a, 0.1);
            let got = low.advance(0, v, a, 0.1);
            assert_eq!(got, expect, "step {k}");
            v = low.sync(0, Vec2::zeros(), got);
            assert_eq!(v, got);
        }
        assert_eq!(low.metrics(), LowLevelMetrics::default());
        assert!(low.telemetry(0).is_none());
    }

    #[test]
    fn point_mass_seam_turns_a_nan_command_into_zero() {
        let mut pm = PointMass::new(0.25, 1.0, 3.0);
        let v = pm.advance(0, vec2(0.4, 0.0), vec2(Real::NAN, 1.0), 0.1);
        assert_eq!(v, pm.next_velocity(vec2(0.4, 0.0), Vec2::zeros(), 0.1));
    }
}
