//! The one place rally's world frame meets MAVLink's `LOCAL_NED`.
//!
//! rally's world is planar ENU: x east, y north (z up, the altitude, is held by the autopilot).
//! MAVLink's `MAV_FRAME_LOCAL_NED` is x north, y east, z down. A horizontal vector (position,
//! velocity, acceleration) swaps its axes; an altitude is the negated z.

use crate::math::Vec2;

/// A horizontal world vector (x east, y north) as NED (north, east).
pub fn world_to_ned(v: Vec2) -> [f32; 2] {
    [v.y as f32, v.x as f32]
}

/// A NED horizontal vector (north, east) as a world vector (x east, y north).
pub fn ned_to_world(north: f32, east: f32) -> Vec2 {
    Vec2::new(f64::from(east), f64::from(north))
}

/// NED z (down, m) of an altitude (up, m).
pub fn altitude_to_down(altitude: f64) -> f32 {
    -(altitude as f32)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn east_is_world_x_and_north_is_world_y() {
        // A vehicle 3 m north and 4 m east of its origin is at world (4, 3).
        assert_eq!(ned_to_world(3.0, 4.0), Vec2::new(4.0, 3.0));
        // An acceleration towards world +x (east) is NED (0, +a); towards +y (north) is (+a, 0).
        assert_eq!(world_to_ned(Vec2::new(1.5, 0.0)), [0.0, 1.5]);
        assert_eq!(world_to_ned(Vec2::new(0.0, -2.0)), [-2.0, 0.0]);
        // Round trip.
        let v = Vec2::new(-0.25, 7.5);
        let [n, e] = world_to_ned(v);
        assert_eq!(ned_to_world(n, e), v);
    }

    #[test]
    fn altitude_is_minus_down() {
        // A 5 m take-off is z = -5 (MAVLink's LOCAL_NED: z down).
        assert_eq!(altitude_to_down(5.0), -5.0);
        assert_eq!(altitude_to_down(0.0), 0.0);
    }
}
