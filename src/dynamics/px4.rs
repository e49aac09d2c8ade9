//! [`Px4Cascade`]: PX4's multicopter control cascade, acceleration setpoint to motor commands
//! (parameters in `px4_config.rs`).
//!
//! One [`Px4Cascade::update`] runs, at the inner rate, what PX4 spreads over three modules:
//! `mc_pos_control` (`PositionControl`: z position P and z velocity PID around a fixed
//! altitude, `_accelerationControl` turning the acceleration into a thrust vector with hover
//! scaling and the tilt limit, vertical-priority thrust saturation, then
//! `ControlMath::thrustToAttitude`), `mc_att_control` (`AttitudeControl::update`: quaternion
//! P with the reduced-attitude yaw weighting, rate limits) and `mc_rate_control` (`RateControl`:
//! rate PID with saturation-aware integrator) followed by the quad-X mixer (`mixer.rs`).
//! Horizontal axes are pure acceleration feed-forward, as in PX4's offboard acceleration mode
//! (position and velocity setpoints NaN); there is no horizontal velocity loop to wind up.
//!
//! Everything runs in NED / FRD (see `quadrotor.rs`); the setpoint is sanitised on entry, so a
//! NaN or infinite acceleration never reaches the motors (it is counted and treated as zero).

use nalgebra::{Matrix3, Quaternion, Rotation3, UnitQuaternion, Vector2};

use super::mixer::{MixerOutput, QuadXMixer};
use super::px4_config::Px4Config;
use super::quadrotor::{GRAVITY, QuadrotorState, Vec3};
use crate::math::Real;

/// PX4's `ControlMath::limitTilt`: rotate unit `body_z` towards +z until within `max_angle` rad
/// (`cos_max` is its cosine).
#[inline]
fn limit_tilt(body_z: &mut Vec3, max_angle: Real, cos_max: Real) {
    let dot = body_z.z.clamp(-1.0, 1.0);
    if dot >= cos_max {
        return; // within the limit: PX4's rotation by the unchanged angle is the identity
    }
    let angle = dot.acos().min(max_angle);
    let mut rejection = Vec3::new(body_z.x, body_z.y, 0.0);
    if rejection.norm_squared() < Real::EPSILON {
        rejection.x = 1.0;
    }
    *body_z = Vec3::z() * angle.cos() + rejection.normalize() * angle.sin();
}

/// PX4's `ControlMath::bodyzToAttitude`: the attitude whose body z is `body_z` with heading `yaw`.
#[inline]
fn bodyz_to_attitude(mut body_z: Vec3, yaw: Real) -> UnitQuaternion<Real> {
    if body_z.norm_squared() < Real::EPSILON {
        body_z.z = 1.0;
    }
    body_z.normalize_mut();
    let y_c = Vec3::new(-yaw.sin(), yaw.cos(), 0.0);
    let mut body_x = y_c.cross(&body_z);
    if body_z.z < 0.0 {
        body_x = -body_x;
    }
    if body_z.z.abs() < 1e-6 {
        body_x = Vec3::z();
    }
    body_x.normalize_mut();
    let body_y = body_z.cross(&body_x);
    let m = Matrix3::from_columns(&[body_x, body_y, body_z]);
    UnitQuaternion::from_rotation_matrix(&Rotation3::from_matrix_unchecked(m))
}

/// PX4's `Quatf(src, dst)`: the shortest rotation taking unit `src` to unit `dst`, from the
/// half-way vector (no trigonometry); a half turn about a perpendicular axis when opposite.
#[inline]
fn shortest_rotation(src: &Vec3, dst: &Vec3) -> UnitQuaternion<Real> {
    let cr = src.cross(dst);
    let dt = src.dot(dst);
    let q = if cr.norm() < 1e-5 && dt < 0.0 {
        // Any axis perpendicular to src, preferring the one built from its smallest component.
        let axis = if src.x.abs() < src.y.abs() && src.x.abs() < src.z.abs() {
            Vec3::new(0.0, src.z, -src.y)
        } else if src.y.abs() < src.z.abs() {
            Vec3::new(-src.z, 0.0, src.x)
        } else {
            Vec3::new(src.y, -src.x, 0.0)
        };
        Quaternion::new(0.0, axis.x, axis.y, axis.z)
    } else {
        Quaternion::new(dt + (src.norm_squared() * dst.norm_squared()).sqrt(), cr.x, cr.y, cr.z)
    };
    UnitQuaternion::new_normalize(q)
}

/// What the cascade asked for on its last update (for logs and tests).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct CascadeOutput {
    /// Attitude setpoint (FRD to NED).
    pub attitude_setpoint: UnitQuaternion<Real>,
    /// Collective thrust setpoint, normalised in [0, 1].
    pub thrust: Real,
    /// Body-rate setpoint, in rad/s.
    pub rate_setpoint: Vec3,
    /// Normalised torque from the rate controller, before the mixer.
    pub torque: Vec3,
    /// The mixer's motor commands and saturation flags.
    pub mix: MixerOutput,
}

/// PX4's multicopter cascade for one vehicle: its parameters, integrators and last outputs.
#[derive(Clone, Debug, PartialEq)]
pub struct Px4Cascade {
    cfg: Px4Config,
    mixer: QuadXMixer,
    /// `MPC_TILTMAX_AIR` in rad, and its cosine.
    tilt_max: (Real, Real),
    /// Yaw held, in rad (from north).
    yaw_setpoint: Real,
    vel_int_z: Real,
    rate_int: Vec3,
    prev_vz: Option<Real>,
    prev_rates: Option<Vec3>,
    last: CascadeOutput,
    rejected: usize,
}

impl Px4Cascade {
    /// A cascade with parameters `cfg`, integrators at zero, holding yaw 0.
    pub fn new(cfg: &Px4Config) -> Self {
        let hover = cfg.mpc_thr_hover;
        let idle = MixerOutput { motors: [hover; 4], ..MixerOutput::default() };
        Self {
            mixer: QuadXMixer { airmode: cfg.mc_airmode },
            tilt_max: {
                let t = cfg.mpc_tiltmax_air_deg.to_radians().clamp(0.0, std::f64::consts::FRAC_PI_2);
                (t, t.cos())
            },
            cfg: cfg.clone(),
            yaw_setpoint: 0.0,
            vel_int_z: 0.0,
            rate_int: Vec3::zeros(),
            prev_vz: None,
            prev_rates: None,
            last: CascadeOutput {
                attitude_setpoint: UnitQuaternion::identity(),
                thrust: hover,
                rate_setpoint: Vec3::zeros(),
                torque: Vec3::zeros(),
                mix: idle,
            },
            rejected: 0,
        }
    }

    /// Clears integrators, derivative memory and the rejected-setpoint count; holds `yaw` (rad).
    pub fn reset(&mut self, yaw: Real) {
        *self = Self { yaw_setpoint: if yaw.is_finite() { yaw } else { 0.0 }, ..Self::new(&self.cfg) };
    }

    /// The parameters.
    pub fn config(&self) -> &Px4Config {
        &self.cfg
    }

    /// The last update's setpoints and motor commands.
    pub fn last(&self) -> &CascadeOutput {
        &self.last
    }

    /// Non-finite acceleration setpoints received since the last reset (each treated as zero).
    pub fn rejected_setpoints(&self) -> usize {
        self.rejected
    }

    /// Integrator states: the z-velocity integrator (m/s^2) and the rate integrators (normalised).
    pub fn integrators(&self) -> (Real, Vec3) {
        (self.vel_int_z, self.rate_int)
    }

    /// One cascade update of `h` seconds: horizontal acceleration setpoint `accel` (NED x, y, in
    /// m/s^2) and the vehicle `state` to motor commands in [0, 1].
    pub fn update(&mut self, state: &QuadrotorState, accel: Vector2<Real>, h: Real) -> [Real; 4] {
        let c = &self.cfg;
        let accel = if accel.iter().all(|a| a.is_finite()) {
            accel
        } else {
            self.rejected += 1;
            Vector2::zeros()
        };
        let (hover, thr_min, thr_max) = (c.mpc_thr_hover, c.mpc_thr_min, c.mpc_thr_max);

        // PositionControl::_positionControl and _velocityControl, z axis.
        let vz = state.velocity.z;
        let vz_sp =
            (c.mpc_z_p * (-c.altitude - state.position.z)).clamp(-c.mpc_z_vel_max_up, c.mpc_z_vel_max_dn);
        let vz_dot = self.prev_vz.map_or(0.0, |p| (vz - p) / h);
        self.prev_vz = Some(vz);
        let mut err_z = vz_sp - vz;
        let acc_z = c.mpc_z_vel_p_acc * err_z + self.vel_int_z - c.mpc_z_vel_d_acc * vz_dot;

        // _accelerationControl: thrust direction from the acceleration, tilt-limited, hover-scaled.
        let mut body_z = Vec3::new(-accel.x, -accel.y, GRAVITY).normalize();
        limit_tilt(&mut body_z, self.tilt_max.0, self.tilt_max.1);
        let collective = ((acc_z * (hover / GRAVITY) - hover) / body_z.z).min(-thr_min);
        let mut thr = body_z * collective;

        // Vertical anti-windup, then vertical priority with a horizontal margin.
        if (thr.z >= -thr_min && err_z >= 0.0) || (thr.z <= -thr_max && err_z <= 0.0) {
            err_z = 0.0;
        }
        let xy_norm = thr.xy().norm();
        let allocated_xy = xy_norm.min(c.mpc_thr_xy_marg);
        thr.z = thr.z.max(-(thr_max * thr_max - allocated_xy * allocated_xy).max(0.0).sqrt());
        let xy_max = (thr_max * thr_max - thr.z * thr.z).max(0.0).sqrt();
        if xy_norm > xy_max {
            let s = xy_max / xy_norm;
            thr.x *= s;
            thr.y *= s;
        }
        if err_z.is_finite() {
            self.vel_int_z = (self.vel_int_z + err_z * c.mpc_z_vel_i_acc * h).clamp(-GRAVITY, GRAVITY);
        }

        // ControlMath::thrustToAttitude.
        let q_sp = bodyz_to_attitude(-thr, self.yaw_setpoint);
        let thrust = thr.norm();

        let rate_sp = self.attitude_control(&state.attitude, &q_sp);
        let torque = self.rate_control(&state.rates, &rate_sp, h);
        let mix = self.mixer.mix([torque.x, torque.y, torque.z], thrust);
        debug_assert!(mix.motors.iter().all(|m| (0.0..=1.0).contains(m)));
        self.last = CascadeOutput { attitude_setpoint: q_sp, thrust, rate_setpoint: rate_sp, torque, mix };
        mix.motors
    }

    /// PX4's `AttitudeControl::update` (no reference model, `MC_REF_FF = 0`).
    fn attitude_control(&self, q: &UnitQuaternion<Real>, qd: &UnitQuaternion<Real>) -> Vec3 {
        let c = &self.cfg;
        let yaw_w = c.mc_yaw_weight.clamp(0.0, 1.0);
        let yaw_p = if yaw_w > 1e-4 { c.mc_yaw_p / yaw_w } else { c.mc_yaw_p };
        // Reduced attitude: the shortest rotation taking the current thrust axis to the desired one.
        let e_z = q * Vec3::z();
        let e_z_d = qd * Vec3::z();
        let r = shortest_rotation(&e_z, &e_z_d);
        let qd_red = if r.i.abs() > 1.0 - 1e-5 || r.j.abs() > 1.0 - 1e-5 { *qd } else { r * q };
        // Keep a fraction yaw_w of the remaining yaw rotation.
        let mut dyaw = (qd_red.inverse() * qd).into_inner();
        if dyaw.w < 0.0 {
            dyaw = -dyaw;
        }
        let (w, k) = (dyaw.w.clamp(-1.0, 1.0), dyaw.k.clamp(-1.0, 1.0));
        let scaled = Quaternion::new((yaw_w * w.acos()).cos(), 0.0, 0.0, (yaw_w * k.asin()).sin());
        let qd_mixed = qd_red.into_inner() * scaled;
        let mut qe = q.into_inner().conjugate() * qd_mixed;
        if qe.w < 0.0 {
            qe = -qe;
        }
        let eq = qe.imag() * 2.0;
        let limits = Vec3::new(c.mc_rollrate_max_deg, c.mc_pitchrate_max_deg, c.mc_yawrate_max_deg)
            .map(Real::to_radians);
        let gains = Vec3::new(c.mc_roll_p, c.mc_pitch_p, yaw_p);
        Vec3::from_fn(|i, _| (eq[i] * gains[i]).clamp(-limits[i], limits[i]))
    }

    /// PX4's `RateControl::update` and `updateIntegral` (parallel form, `MC_*RATE_K = 1`, no
    /// feed-forward), with the mixer's saturation flags from the previous update.
    fn rate_control(&mut self, rates: &Vec3, rate_sp: &Vec3, h: Real) -> Vec3 {
        let c = &self.cfg;
        let p = Vec3::new(c.mc_rollrate_p, c.mc_pitchrate_p, c.mc_yawrate_p);
        let i_gain = Vec3::new(c.mc_rollrate_i, c.mc_pitchrate_i, c.mc_yawrate_i);
        let d = Vec3::new(c.mc_rollrate_d, c.mc_pitchrate_d, c.mc_yawrate_d);
        let lim = Vec3::new(c.mc_rr_int_lim, c.mc_pr_int_lim, c.mc_yr_int_lim);
        let ang_accel = self.prev_rates.map_or(Vec3::zeros(), |prev| (rates - prev) / h);
        self.prev_rates = Some(*rates);
        let err = rate_sp - rates;
        let torque = p.component_mul(&err) + self.rate_int - d.component_mul(&ang_accel);
        let sat = &self.last.mix;
        for axis in 0..3 {
            let mut e = err[axis];
            if sat.saturated_positive[axis] {
                e = e.min(0.0);
            }
            if sat.saturated_negative[axis] {
                e = e.max(0.0);
            }
            // PX4 fades the I gain out for large rate errors (bounce-back after flips).
            let f = e / 400.0_f64.to_radians();
            let i_factor = (1.0 - f * f).max(0.0);
            let next = self.rate_int[axis] + i_factor * i_gain[axis] * e * h;
            if next.is_finite() {
                self.rate_int[axis] = next.clamp(-lim[axis], lim[axis]);
            }
        }
        torque
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn limit_tilt_caps_the_angle_and_keeps_the_direction() {
        let max = 45.0_f64.to_radians();
        let mut z = Vec3::new(-3.0, 4.0, 1.0).normalize();
        limit_tilt(&mut z, max, max.cos());
        assert!((z.z.acos() - max).abs() < 1e-12 && (z.norm() - 1.0).abs() < 1e-12);
        assert!((z.y / z.x + 4.0 / 3.0).abs() < 1e-12);
        let mut level = Vec3::new(0.1, 0.0, 1.0).normalize();
        let before = level;
        limit_tilt(&mut level, max, max.cos());
        assert_eq!(level, before);
    }

    #[test]
    fn bodyz_to_attitude_points_body_z_and_keeps_heading() {
        let q = bodyz_to_attitude(Vec3::z(), 0.0);
        assert!(q.angle() < 1e-12);
        let dir = Vec3::new(0.3, -0.2, 1.0).normalize();
        let q = bodyz_to_attitude(dir, 0.5);
        assert!((q * Vec3::z() - dir).norm() < 1e-12);
        assert!((q.euler_angles().2 - 0.5).abs() < 1e-12);
    }

    #[test]
    fn a_saturated_axis_stops_integrating_towards_the_saturation() {
        let mut c = Px4Cascade::new(&Px4Config::default());
        c.last.mix.saturated_positive = [true, false, false];
        let sp = Vec3::new(1.0, 1.0, 0.0);
        for _ in 0..250 {
            c.rate_control(&Vec3::zeros(), &sp, 0.004);
        }
        // Roll is frozen against its saturation, pitch integrates (0.2 * 1 rad/s * 1 s, i_factor ~1).
        assert_eq!(c.rate_int.x, 0.0);
        assert!((c.rate_int.y - 0.2).abs() < 0.01, "{}", c.rate_int.y);
        // Away from the saturation roll integrates again; the limit MC_RR_INT_LIM holds.
        for _ in 0..5000 {
            c.rate_control(&Vec3::zeros(), &-sp, 0.004);
        }
        assert_eq!(c.rate_int.x, -0.3);
    }

    #[test]
    fn shortest_rotation_maps_src_to_dst_even_when_opposite() {
        let a = Vec3::new(0.2, 0.1, 1.0).normalize();
        for b in [Vec3::new(-0.5, 0.3, 0.8).normalize(), a, -a] {
            let q = shortest_rotation(&a, &b);
            assert!((q * a - b).norm() < 1e-9, "{b}");
        }
    }
}
