//! [`Px4Config`]: the `[dynamics.px4]` section, PX4's multicopter parameters by their PX4 names
//! with PX4's defaults and units, plus the altitude held and how the command is referenced.

use serde::{Deserialize, Serialize};

use super::mixer::Airmode;
use crate::check::{Check, config_section, require};
use crate::math::Real;

config_section! {
    /// PX4 parameters of the cascade. Field names are PX4's in lower case; `_deg` marks a PX4
    /// parameter given in degrees (PX4 stores these in deg too). Defaults are PX4's (v1.12-v1.14).
    #[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
    #[serde(default, deny_unknown_fields)]
    pub struct Px4Config {
        /// Altitude held during the episode, in m (the offboard z setpoint; not a PX4 parameter).
        pub altitude: Real = 2.0,
        /// Feed the cascade the acceleration the point-mass model would realise from the same
        /// command (MPE damping and speed limit included), so both low layers answer the mid
        /// layer alike; `false` sends the raw command (norm clamped to the UAV's acceleration
        /// limit). Not a PX4 parameter.
        pub mpe_reference: bool = true,
        /// `MPC_TILTMAX_AIR`: maximum tilt of the thrust setpoint, in deg.
        pub mpc_tiltmax_air_deg: Real = 45.0,
        /// `MPC_THR_HOVER`: collective thrust that hovers, normalised in (0, 1).
        pub mpc_thr_hover: Real = 0.5,
        /// `MPC_THR_MIN`: minimum collective thrust in flight, normalised.
        pub mpc_thr_min: Real = 0.12,
        /// `MPC_THR_MAX`: maximum collective thrust, normalised.
        pub mpc_thr_max: Real = 1.0,
        /// `MPC_THR_XY_MARG`: thrust kept for horizontal control when vertical thrust saturates,
        /// normalised.
        pub mpc_thr_xy_marg: Real = 0.3,
        /// `MPC_Z_P`: altitude P gain, (m/s) per m.
        pub mpc_z_p: Real = 1.0,
        /// `MPC_Z_VEL_P_ACC` (before PX4 v1.12 `MPC_Z_VEL_P`, then in thrust units): vertical velocity
        /// P gain, (m/s^2) per (m/s).
        pub mpc_z_vel_p_acc: Real = 4.0,
        /// `MPC_Z_VEL_I_ACC` (formerly `MPC_Z_VEL_I`): vertical velocity I gain, (m/s^2) per m.
        pub mpc_z_vel_i_acc: Real = 2.0,
        /// `MPC_Z_VEL_D_ACC` (formerly `MPC_Z_VEL_D`): vertical velocity D gain, (m/s^2) per (m/s^2).
        pub mpc_z_vel_d_acc: Real = 0.0,
        /// `MPC_Z_VEL_MAX_UP`: maximum climb rate, in m/s.
        pub mpc_z_vel_max_up: Real = 3.0,
        /// `MPC_Z_VEL_MAX_DN`: maximum descent rate, in m/s.
        pub mpc_z_vel_max_dn: Real = 1.0,
        /// `MC_ROLL_P`: roll attitude P gain, (rad/s) per rad. Default (PX4 v1.14 and before;
        /// v1.15 lowered it to 4).
        pub mc_roll_p: Real = 6.5,
        /// `MC_PITCH_P`: pitch attitude P gain, (rad/s) per rad.
        pub mc_pitch_p: Real = 6.5,
        /// `MC_YAW_P`: yaw attitude P gain, (rad/s) per rad.
        pub mc_yaw_p: Real = 2.8,
        /// `MC_YAW_WEIGHT`: yaw priority against roll and pitch in the attitude error, in [0, 1].
        pub mc_yaw_weight: Real = 0.4,
        /// `MC_ROLLRATE_MAX`: roll rate limit, in deg/s.
        pub mc_rollrate_max_deg: Real = 220.0,
        /// `MC_PITCHRATE_MAX`: pitch rate limit, in deg/s.
        pub mc_pitchrate_max_deg: Real = 220.0,
        /// `MC_YAWRATE_MAX`: yaw rate limit, in deg/s.
        pub mc_yawrate_max_deg: Real = 200.0,
        /// `MC_ROLLRATE_P`: roll rate P gain, normalised torque per (rad/s).
        pub mc_rollrate_p: Real = 0.15,
        /// `MC_ROLLRATE_I`: roll rate I gain, normalised torque per rad.
        pub mc_rollrate_i: Real = 0.2,
        /// `MC_ROLLRATE_D`: roll rate D gain, normalised torque per (rad/s^2).
        pub mc_rollrate_d: Real = 0.003,
        /// `MC_RR_INT_LIM`: roll rate integrator limit, normalised torque.
        pub mc_rr_int_lim: Real = 0.3,
        /// `MC_PITCHRATE_P`: pitch rate P gain, normalised torque per (rad/s).
        pub mc_pitchrate_p: Real = 0.15,
        /// `MC_PITCHRATE_I`: pitch rate I gain, normalised torque per rad.
        pub mc_pitchrate_i: Real = 0.2,
        /// `MC_PITCHRATE_D`: pitch rate D gain, normalised torque per (rad/s^2).
        pub mc_pitchrate_d: Real = 0.003,
        /// `MC_PR_INT_LIM`: pitch rate integrator limit, normalised torque.
        pub mc_pr_int_lim: Real = 0.3,
        /// `MC_YAWRATE_P`: yaw rate P gain, normalised torque per (rad/s).
        pub mc_yawrate_p: Real = 0.2,
        /// `MC_YAWRATE_I`: yaw rate I gain, normalised torque per rad.
        pub mc_yawrate_i: Real = 0.1,
        /// `MC_YAWRATE_D`: yaw rate D gain, normalised torque per (rad/s^2).
        pub mc_yawrate_d: Real = 0.0,
        /// `MC_YR_INT_LIM`: yaw rate integrator limit, normalised torque.
        pub mc_yr_int_lim: Real = 0.3,
        /// `MC_AIRMODE`: `disabled` (0, default), `roll-pitch` (1) or `roll-pitch-yaw` (2).
        pub mc_airmode: Airmode = Airmode::Disabled,
    }
}

impl Px4Config {
    /// The first parameter outside its allowed range.
    pub fn check(&self) -> Check {
        let fin = |v: Real| v.is_finite();
        let nonneg = |v: Real| v.is_finite() && v >= 0.0;
        let a = self.altitude;
        require(fin(a) && a > 0.0 && a <= 1000.0, "altitude", a, "in (0, 1000]")?;
        let t = self.mpc_tiltmax_air_deg;
        require(fin(t) && t > 0.0 && t < 90.0, "mpc_tiltmax_air_deg", t, "in (0, 90)")?;
        let h = self.mpc_thr_hover;
        require(fin(h) && h > 0.0 && h < 1.0, "mpc_thr_hover", h, "in (0, 1)")?;
        let lo = self.mpc_thr_min;
        require(nonneg(lo) && lo < h, "mpc_thr_min", lo, "in [0, mpc_thr_hover)")?;
        let hi = self.mpc_thr_max;
        require(fin(hi) && hi > h && hi <= 1.0, "mpc_thr_max", hi, "in (mpc_thr_hover, 1]")?;
        let m = self.mpc_thr_xy_marg;
        require(nonneg(m) && m <= hi, "mpc_thr_xy_marg", m, "in [0, mpc_thr_max]")?;
        require(
            fin(self.mc_yaw_weight) && (0.0..=1.0).contains(&self.mc_yaw_weight),
            "mc_yaw_weight",
            self.mc_yaw_weight,
            "in [0, 1]",
        )?;
        let gains = [
            ("mpc_z_p", self.mpc_z_p),
            ("mpc_z_vel_p_acc", self.mpc_z_vel_p_acc),
            ("mpc_z_vel_i_acc", self.mpc_z_vel_i_acc),
            ("mpc_z_vel_d_acc", self.mpc_z_vel_d_acc),
            ("mpc_z_vel_max_up", self.mpc_z_vel_max_up),
            ("mpc_z_vel_max_dn", self.mpc_z_vel_max_dn),
            ("mc_roll_p", self.mc_roll_p),
            ("mc_pitch_p", self.mc_pitch_p),
            ("mc_yaw_p", self.mc_yaw_p),
            ("mc_rollrate_max_deg", self.mc_rollrate_max_deg),
            ("mc_pitchrate_max_deg", self.mc_pitchrate_max_deg),
            ("mc_yawrate_max_deg", self.mc_yawrate_max_deg),
            ("mc_rollrate_p", self.mc_rollrate_p),
            ("mc_rollrate_i", self.mc_rollrate_i),
            ("mc_rollrate_d", self.mc_rollrate_d),
            ("mc_rr_int_lim", self.mc_rr_int_lim),
            ("mc_pitchrate_p", self.mc_pitchrate_p),
            ("mc_pitchrate_i", self.mc_pitchrate_i),
            ("mc_pitchrate_d", self.mc_pitchrate_d),
            ("mc_pr_int_lim", self.mc_pr_int_lim),
            ("mc_yawrate_p", self.mc_yawrate_p),
            ("mc_yawrate_i", self.mc_yawrate_i),
            ("mc_yawrate_d", self.mc_yawrate_d),
            ("mc_yr_int_lim", self.mc_yr_int_lim),
        ];
        gains.into_iter().try_for_each(|(k, v)| require(nonneg(v), k, v, "finite and >= 0"))
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn defaults_are_px4_and_valid() {
        let c = Px4Config::default();
        assert_eq!(c.check(), Ok(()));
        assert_eq!((c.mpc_tiltmax_air_deg, c.mpc_thr_hover, c.mpc_thr_min), (45.0, 0.5, 0.12));
        assert_eq!((c.mc_roll_p, c.mc_rollrate_p, c.mc_rollrate_i, c.mc_rollrate_d), (6.5, 0.15, 0.2, 0.003));
        assert_eq!((c.mpc_z_vel_p_acc, c.mpc_z_vel_i_acc, c.mpc_z_vel_d_acc), (4.0, 2.0, 0.0));
        let bad = Px4Config { mpc_thr_min: 0.6, ..Px4Config::default() };
        assert_eq!(bad.check().unwrap_err().key, "mpc_thr_min");
    }

    #[test]
    fn the_section_round_trips_through_toml_with_airmode_as_a_word() {
        let c = Px4Config { mc_airmode: Airmode::RollPitch, ..Px4Config::default() };
        let text = toml::to_string(&c).unwrap();
        assert!(text.contains("mc_airmode = \"roll-pitch\""), "{text}");
        assert_eq!(toml::from_str::<Px4Config>(&text).unwrap(), c);
    }
}
