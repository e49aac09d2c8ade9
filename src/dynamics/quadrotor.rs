//! A 3D rigid-body quadrotor: mass, inertia, four X-frame motors with first-order lag and a
//! linear thrust model, yaw reaction torque, linear drag; Newton-Euler at a fixed inner step.
//!
//! Frames follow PX4 so the cascade in `px4.rs` reads like PX4's code: the world is NED
//! (x north, y east, z down), the body FRD (x forward, y right, z down). The swarm's 2D plane
//! (x east, y north) maps to NED by swapping the two horizontal axes (`px4_swarm.rs`).
//!
//! Integration is semi-implicit Euler (motors, then velocity, then position with the new
//! acceleration held over the step; body rates, then attitude with the new rates). The
//! controller runs at the same inner rate with its command held over the step, so the
//! zero-order hold already sets the accuracy; RK4 would cost four force evaluations for
//! precision the 250 Hz controller cannot use, and the semi-implicit scheme is stable for the
//! loop's fastest mode (rate loop ~20 rad/s, motor pole 50 rad/s: omega * h <= 0.2).

use nalgebra::{UnitQuaternion, Vector3};
use serde::{Deserialize, Serialize};

use crate::check::{Check, config_section, require};
use crate::math::Real;

/// A 3D vector (NED positions in m, velocities in m/s, FRD rates in rad/s).
pub type Vec3 = Vector3<Real>;

/// Standard gravity, in m/s^2 (PX4's `CONSTANTS_ONE_G`).
pub const GRAVITY: Real = 9.80665;

/// Motor layout of PX4's quad X (`4x`), by motor index: (x sign, y sign, spin) in FRD.
/// Motor 1 front right and motor 2 rear left spin CCW (reaction torque +yaw), 3 front left and
/// 4 rear right CW.
pub(crate) const QUAD_X: [(Real, Real, Real); 4] =
    [(1.0, 1.0, 1.0), (-1.0, -1.0, 1.0), (1.0, -1.0, -1.0), (-1.0, 1.0, -1.0)];

config_section! {
    /// Parameters of the rigid-body quadrotor (the `[dynamics.quadrotor]` section). Defaults are
    /// the 3DR Iris of PX4's Gazebo SITL, with the motors sized so hover is half throttle.
    #[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
    #[serde(default, deny_unknown_fields)]
    pub struct QuadrotorConfig {
        /// Mass, in kg. Default (Iris; docs/architecture.md, "Configuration").
        pub mass: Real = 1.5,
        /// Principal moments of inertia (roll, pitch, yaw), in kg m^2. Default Iris
        /// `[0.029125, 0.029125, 0.055225]`.
        pub inertia: [Real; 3] = [0.029125, 0.029125, 0.055225],
        /// Distance from the centre to each motor, in m; the X frame puts the motors at 45 deg.
        pub arm_length: Real = 0.25,
        /// Thrust coefficient of the linear motor model: thrust of one motor at full command, in N
        /// (PX4 `THR_MDL_FAC = 0`, thrust proportional to command). Default = 2 m g / 4,
        /// so hover is at command 0.5 = `MPC_THR_HOVER`.
        pub max_motor_thrust: Real = 1.5 * GRAVITY * 2.0 / 4.0,
        /// Torque coefficient: yaw reaction torque per newton of rotor thrust, in m. Default
        /// (Iris `momentConstant`).
        pub torque_coefficient: Real = 0.06,
        /// First-order time constant of each motor's thrust response, in s. Default (Iris:
        /// 0.0125 spinning up, 0.025 down).
        pub motor_time_constant: Real = 0.02,
        /// Linear drag on the airframe, in N s/m (force = -drag * velocity). Default
        /// (0.13 1/s on 1.5 kg: rotor drag of a small quad at low speed).
        pub linear_drag: Real = 0.2,
        /// Inner rate of the physics and the cascade, in Hz; each environment step runs
        /// `round(dt * inner_rate_hz)` steps.
        pub inner_rate_hz: Real = 250.0,
    }
}

impl QuadrotorConfig {
    /// The first parameter outside its allowed range.
    pub fn check(&self) -> Check {
        let pos = |v: Real| v.is_finite() && v > 0.0;
        let nonneg = |v: Real| v.is_finite() && v >= 0.0;
        require(pos(self.mass), "mass", self.mass, "finite and > 0")?;
        for (k, v) in ["inertia[0]", "inertia[1]", "inertia[2]"].into_iter().zip(self.inertia) {
            require(pos(v), k, v, "finite and > 0")?;
        }
        require(pos(self.arm_length), "arm_length", self.arm_length, "finite and > 0")?;
        require(pos(self.max_motor_thrust), "max_motor_thrust", self.max_motor_thrust, "finite and > 0")?;
        let (tc, tau) = (self.torque_coefficient, self.motor_time_constant);
        require(nonneg(tc), "torque_coefficient", tc, "finite and >= 0")?;
        require(nonneg(tau), "motor_time_constant", tau, "finite and >= 0")?;
        require(nonneg(self.linear_drag), "linear_drag", self.linear_drag, "finite and >= 0")?;
        let r = self.inner_rate_hz;
        require(r.is_finite() && (10.0..=10_000.0).contains(&r), "inner_rate_hz", r, "in [10, 10000]")
    }

    /// The motor command that holds a level hover, in [0, 1] when the motors can lift the mass.
    pub fn hover_command(&self) -> Real {
        self.mass * GRAVITY / (4.0 * self.max_motor_thrust)
    }
}

/// The full state of one quadrotor.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct QuadrotorState {
    /// Position in NED, in m (z down: altitude is `-position.z`).
    pub position: Vec3,
    /// Velocity in NED, in m/s.
    pub velocity: Vec3,
    /// Attitude: the rotation from body FRD to world NED.
    pub attitude: UnitQuaternion<Real>,
    /// Body rates (roll, pitch, yaw) in FRD, in rad/s.
    pub rates: Vec3,
    /// Each motor's thrust as a fraction of `max_motor_thrust`, in [0, 1] (the lagged state).
    pub motors: [Real; 4],
}

impl QuadrotorState {
    /// Angle between the body z axis and the vertical, in rad.
    pub fn tilt(&self) -> Real {
        (self.attitude * Vec3::z()).z.clamp(-1.0, 1.0).acos()
    }
}

/// A rigid-body quadrotor with its derived constants.
#[derive(Clone, Debug, PartialEq)]
pub struct Quadrotor {
    /// The current state.
    pub state: QuadrotorState,
    mass: Real,
    inertia: Vec3,
    /// Lever arm of each motor along body x and y (arm length * cos 45 deg), in m.
    lever: Real,
    max_thrust: Real,
    torque_coefficient: Real,
    time_constant: Real,
    drag: Real,
    hover: Real,
    /// The motor filter gain `1 - exp(-h / tau)` for the last step length `h`.
    motor_gain: (Real, Real),
}

impl Quadrotor {
    /// A quadrotor hovering level at `position` (NED) with motors at the hover command.
    pub fn new(cfg: &QuadrotorConfig, position: Vec3) -> Self {
        let hover = cfg.hover_command().clamp(0.0, 1.0);
        let [ixx, iyy, izz] = cfg.inertia;
        let mut quad = Self {
            state: QuadrotorState {
                position,
                velocity: Vec3::zeros(),
                attitude: UnitQuaternion::identity(),
                rates: Vec3::zeros(),
                motors: [hover; 4],
            },
            mass: cfg.mass.max(1e-6),
            inertia: Vec3::new(ixx, iyy, izz).map(|i| i.max(1e-9)),
            lever: cfg.arm_length * std::f64::consts::FRAC_1_SQRT_2,
            max_thrust: cfg.max_motor_thrust,
            torque_coefficient: cfg.torque_coefficient,
            time_constant: cfg.motor_time_constant.max(0.0),
            drag: cfg.linear_drag,
            hover,
            motor_gain: (0.0, 1.0),
        };
        quad.reset(position, Vec3::zeros());
        quad
    }

    /// Puts the quadrotor level at `position` with `velocity` (NED), no rotation, motors at hover.
    pub fn reset(&mut self, position: Vec3, velocity: Vec3) {
        self.state = QuadrotorState {
            position,
            velocity,
            attitude: UnitQuaternion::identity(),
            rates: Vec3::zeros(),
            motors: [self.hover; 4],
        };
    }

    /// Mass, in kg.
    pub fn mass(&self) -> Real {
        self.mass
    }

    /// Collective thrust of the current motor states, in N.
    pub fn thrust(&self) -> Real {
        self.state.motors.iter().sum::<Real>() * self.max_thrust
    }

    /// Advances by `h` seconds with motor `commands` (each clamped to [0, 1]) held constant.
    #[inline]
    pub fn step(&mut self, commands: &[Real; 4], h: Real) {
        debug_assert!(h > 0.0 && h.is_finite());
        // Motors: exact first-order response to a command held over h.
        if self.motor_gain.0 != h {
            let gain = if self.time_constant > 0.0 { 1.0 - (-h / self.time_constant).exp() } else { 1.0 };
            self.motor_gain = (h, gain);
        }
        let alpha = self.motor_gain.1;
        let s = &mut self.state;
        let mut torque = Vec3::zeros();
        let mut total = 0.0;
        for (m, (&u, &(sx, sy, spin))) in s.motors.iter_mut().zip(commands.iter().zip(QUAD_X.iter())) {
            let u = if u.is_finite() { u.clamp(0.0, 1.0) } else { *m };
            *m += (u - *m) * alpha;
            let t = *m * self.max_thrust;
            total += t;
            // r x F with r = (sx l, sy l, 0) and F = (0, 0, -t).
            torque.x -= sy * self.lever * t;
            torque.y += sx * self.lever * t;
            torque.z += spin * self.torque_coefficient * t;
        }
        // Translation: thrust along -body z, gravity along +z, linear drag.
        let thrust_world = s.attitude * Vec3::new(0.0, 0.0, -total);
        let accel =
            thrust_world / self.mass + Vec3::new(0.0, 0.0, GRAVITY) - s.velocity * (self.drag / self.mass);
        s.position += s.velocity * h + accel * (0.5 * h * h);
        s.velocity += accel * h;
        // Rotation: Euler's equations, then the attitude with the new rates.
        let iw = s.rates.component_mul(&self.inertia);
        let ang_accel = (torque - s.rates.cross(&iw)).component_div(&self.inertia);
        s.rates += ang_accel * h;
        s.attitude *= UnitQuaternion::from_scaled_axis(s.rates * h);
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn hover_command_balances_gravity_and_stays_put() {
        let cfg = QuadrotorConfig::default();
        assert!((cfg.hover_command() - 0.5).abs() < 1e-12);
        let mut q = Quadrotor::new(&cfg, Vec3::new(0.0, 0.0, -2.0));
        for _ in 0..2500 {
            q.step(&[0.5; 4], 0.004);
        }
        assert!((q.state.position - Vec3::new(0.0, 0.0, -2.0)).norm() < 1e-9);
        assert!(q.state.rates.norm() < 1e-12 && q.state.tilt() < 1e-12);
    }

    #[test]
    fn free_fall_without_thrust_matches_g_t2_over_2() {
        let cfg =
            QuadrotorConfig { linear_drag: 0.0, motor_time_constant: 0.0, ..QuadrotorConfig::default() };
        let mut q = Quadrotor::new(&cfg, Vec3::zeros());
        for _ in 0..250 {
            q.step(&[0.0; 4], 0.004);
        }
        // Constant acceleration over each step is integrated exactly.
        assert!((q.state.position.z - 0.5 * GRAVITY).abs() < 1e-9, "{}", q.state.position.z);
    }

    #[test]
    fn motor_lag_reaches_63_percent_after_one_time_constant() {
        let cfg = QuadrotorConfig::default();
        let mut q = Quadrotor::new(&cfg, Vec3::zeros());
        for _ in 0..5 {
            q.step(&[1.0; 4], 0.004); // 5 * 4 ms = 20 ms = tau
        }
        let m = q.state.motors[0];
        assert!((m - (0.5 + 0.5 * (1.0 - (-1.0f64).exp()))).abs() < 1e-12, "{m}");
    }

    #[test]
    fn differential_thrust_rolls_pitches_and_yaws_the_px4_way() {
        let cfg = QuadrotorConfig::default();
        let h = 0.004;
        // Left motors (2 rear left, 3 front left) up: positive roll (right wing down) in FRD.
        let mut q = Quadrotor::new(&cfg, Vec3::zeros());
        q.step(&[0.4, 0.6, 0.6, 0.4], h);
        assert!(q.state.rates.x > 0.0 && q.state.rates.y.abs() < 1e-12);
        // Front motors (1, 3) up: nose up, positive pitch.
        let mut q = Quadrotor::new(&cfg, Vec3::zeros());
        q.step(&[0.6, 0.4, 0.6, 0.4], h);
        assert!(q.state.rates.y > 0.0 && q.state.rates.x.abs() < 1e-12);
        // CCW motors (1, 2) up: reaction torque turns the nose right, positive yaw.
        let mut q = Quadrotor::new(&cfg, Vec3::zeros());
        q.step(&[0.6, 0.6, 0.4, 0.4], h);
        assert!(q.state.rates.z > 0.0 && q.state.rates.x.abs() < 1e-12);
    }

    #[test]
    fn default_config_is_valid_and_bad_values_are_named() {
        assert_eq!(QuadrotorConfig::default().check(), Ok(()));
        let bad = QuadrotorConfig { inertia: [0.03, 0.0, 0.05], ..QuadrotorConfig::default() };
        assert_eq!(bad.check().unwrap_err().key, "inertia[1]");
    }
}
