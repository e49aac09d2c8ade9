//! PX4's multirotor mixer for the quad X: normalised roll, pitch, yaw torque and collective
//! thrust to four motor commands in [0, 1], with PX4's airmode desaturation, and the per-axis
//! saturation flags the rate controller uses to stop its integrators.
//!
//! The desaturation follows PX4's `MultirotorMixer` (`minimize_saturation` shifting the outputs
//! along one input's column at a time); the saturation flags follow the control allocator's
//! `unallocated_torque` (requested minus delivered torque, per axis), which is how current PX4
//! feeds `RateControl::setSaturationStatus`.

use serde::{Deserialize, Serialize};

use crate::math::Real;

/// PX4's `MC_AIRMODE`: how far the mixer may move the collective thrust to keep torque authority.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum Airmode {
    /// `MC_AIRMODE = 0` (PX4 default): thrust may only be reduced; roll and pitch are scaled back
    /// when that is not enough; yaw gets what is left.
    #[default]
    Disabled,
    /// `MC_AIRMODE = 1`: thrust may rise or fall to keep full roll and pitch.
    RollPitch,
    /// `MC_AIRMODE = 2`: as `roll-pitch`, and yaw too.
    RollPitchYaw,
}

/// Roll, pitch, yaw and thrust scales of PX4's `4x` geometry, by motor (FRD; motor 1 front
/// right, 2 rear left, 3 front left, 4 rear right).
const SCALES: [[Real; 4]; 4] = {
    let a = std::f64::consts::FRAC_1_SQRT_2;
    [[-a, a, 1.0, 1.0], [a, -a, 1.0, 1.0], [a, a, -1.0, 1.0], [-a, -a, -1.0, 1.0]]
};

/// Column `axis` (0 roll, 1 pitch, 2 yaw, 3 thrust) of the mixer matrix.
#[inline]
fn column(axis: usize) -> [Real; 4] {
    [SCALES[0][axis], SCALES[1][axis], SCALES[2][axis], SCALES[3][axis]]
}

/// One mix: the motor commands and which torque axes could not be delivered in full.
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct MixerOutput {
    /// Motor commands, each in [0, 1].
    pub motors: [Real; 4],
    /// Per axis (roll, pitch, yaw): more positive torque was asked for than delivered.
    pub saturated_positive: [bool; 3],
    /// Per axis: more negative torque was asked for than delivered.
    pub saturated_negative: [bool; 3],
}

/// PX4's quad-X mixer.
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct QuadXMixer {
    /// Desaturation strategy.
    pub airmode: Airmode,
}

/// PX4's `compute_desaturation_gain`: the shift along `dir` that best brings `out` into `[lo, hi]`.
fn desaturation_gain(dir: &[Real; 4], out: &[Real; 4], lo: Real, hi: Real) -> Real {
    let (mut k_min, mut k_max) = (0.0 as Real, 0.0 as Real);
    for (&d, &o) in dir.iter().zip(out) {
        if d.abs() < Real::EPSILON {
            continue;
        }
        let bound = if o < lo {
            lo
        } else if o > hi {
            hi
        } else {
            continue;
        };
        let k = (bound - o) / d;
        k_min = k_min.min(k);
        k_max = k_max.max(k);
    }
    k_min + k_max
}

/// PX4's `minimize_saturation`: shift `out` along `dir`, then half the residual to balance both ends.
fn minimize_saturation(dir: &[Real; 4], out: &mut [Real; 4], lo: Real, hi: Real, reduce_only: bool) {
    let k1 = desaturation_gain(dir, out, lo, hi);
    if k1 == 0.0 || (reduce_only && k1 > 0.0) {
        return; // nothing saturated along dir (then the second pass is zero too), or not allowed
    }
    for (o, d) in out.iter_mut().zip(dir) {
        *o += k1 * d;
    }
    let k2 = 0.5 * desaturation_gain(dir, out, lo, hi);
    for (o, d) in out.iter_mut().zip(dir) {
        *o += k2 * d;
    }
}

impl QuadXMixer {
    /// Mixes normalised torque (roll, pitch, yaw, each clamped to [-1, 1]) and collective
    /// `thrust` (clamped to [0, 1]) into motor commands in [0, 1]. Non-finite inputs count as 0.
    pub fn mix(&self, torque: [Real; 3], thrust: Real) -> MixerOutput {
        let finite = |v: Real, lo: Real, hi: Real| if v.is_finite() { v.clamp(lo, hi) } else { 0.0 };
        let [roll, pitch, yaw] = torque.map(|t| finite(t, -1.0, 1.0));
        let thrust = finite(thrust, 0.0, 1.0);
        let (thrust_dir, yaw_dir) = (column(3), column(2));
        let mut out = [0.0; 4];
        let with_yaw = self.airmode == Airmode::RollPitchYaw;
        for (o, s) in out.iter_mut().zip(&SCALES) {
            *o = roll * s[0] + pitch * s[1] + thrust * s[3] + if with_yaw { yaw * s[2] } else { 0.0 };
        }
        match self.airmode {
            Airmode::Disabled => {
                minimize_saturation(&thrust_dir, &mut out, 0.0, 1.0, true);
                minimize_saturation(&column(0), &mut out, 0.0, 1.0, false);
                minimize_saturation(&column(1), &mut out, 0.0, 1.0, false);
                Self::mix_yaw(yaw, &mut out);
            }
            Airmode::RollPitch => {
                minimize_saturation(&thrust_dir, &mut out, 0.0, 1.0, false);
                Self::mix_yaw(yaw, &mut out);
            }
            Airmode::RollPitchYaw => {
                minimize_saturation(&thrust_dir, &mut out, 0.0, 1.0, false);
                minimize_saturation(&yaw_dir, &mut out, 0.0, 1.0, false);
            }
        }
        let motors = out.map(|o| if o.is_finite() { o.clamp(0.0, 1.0) } else { 0.0 });
        // Delivered torque of the clipped outputs (the columns are orthogonal, so this is the
        // pseudo-inverse), against what was asked.
        let delivered = |axis: usize| {
            let c = column(axis);
            let n2: Real = c.iter().map(|x| x * x).sum();
            c.iter().zip(&motors).map(|(c, m)| c * m).sum::<Real>() / n2
        };
        let asked = [roll, pitch, yaw];
        let mut mix = MixerOutput { motors, ..MixerOutput::default() };
        for (axis, asked) in asked.iter().enumerate() {
            let unallocated = asked - delivered(axis);
            mix.saturated_positive[axis] = unallocated > 1e-4;
            mix.saturated_negative[axis] = unallocated < -1e-4;
        }
        mix
    }

    /// PX4's `mix_yaw`: add yaw, desaturate along yaw (allowing 15 % headroom), then reduce thrust.
    fn mix_yaw(yaw: Real, out: &mut [Real; 4]) {
        let yaw_dir = column(2);
        for (o, d) in out.iter_mut().zip(&yaw_dir) {
            *o += yaw * d;
        }
        minimize_saturation(&yaw_dir, out, 0.0, 1.15, false);
        minimize_saturation(&column(3), out, 0.0, 1.0, true);
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn roll_of(m: &[Real; 4]) -> Real {
        column(0).iter().zip(m).map(|(c, m)| c * m).sum::<Real>() / 2.0
    }

    #[test]
    fn unsaturated_mix_is_linear_and_reports_no_saturation() {
        let mixer = QuadXMixer::default();
        let out = mixer.mix([0.1, -0.05, 0.02], 0.5);
        let a = std::f64::consts::FRAC_1_SQRT_2;
        assert!((out.motors[0] - (0.5 - 0.1 * a - 0.05 * a + 0.02)).abs() < 1e-12);
        assert!((roll_of(&out.motors) - 0.1).abs() < 1e-12);
        assert_eq!(out.saturated_positive, [false; 3]);
        assert_eq!(out.saturated_negative, [false; 3]);
    }

    #[test]
    fn full_thrust_with_roll_keeps_roll_by_reducing_thrust() {
        // Airmode disabled: at thrust 1 there is no headroom, so thrust drops to make room.
        let out = QuadXMixer::default().mix([0.2, 0.0, 0.0], 1.0);
        assert!(out.motors.iter().all(|m| (0.0..=1.0).contains(m)));
        assert!((roll_of(&out.motors) - 0.2).abs() < 1e-9, "{:?}", out.motors);
        assert_eq!(out.saturated_positive, [false; 3]);
    }

    #[test]
    fn zero_thrust_cannot_roll_without_airmode_but_can_with_it() {
        let off = QuadXMixer::default().mix([0.3, 0.0, 0.0], 0.0);
        assert!(off.saturated_positive[0], "{off:?}");
        let on = QuadXMixer { airmode: Airmode::RollPitch }.mix([0.3, 0.0, 0.0], 0.0);
        assert!((roll_of(&on.motors) - 0.3).abs() < 1e-9 && !on.saturated_positive[0], "{on:?}");
    }

    #[test]
    fn outputs_stay_in_unit_range_for_any_input() {
        for airmode in [Airmode::Disabled, Airmode::RollPitch, Airmode::RollPitchYaw] {
            let mixer = QuadXMixer { airmode };
            for &(r, p, y, t) in &[
                (1.0, 1.0, 1.0, 1.0),
                (-1.0, 1.0, -1.0, 0.0),
                (5.0, -7.0, 3.0, 2.0),
                (Real::NAN, 0.0, Real::INFINITY, Real::NAN),
                (0.0, 0.0, 1.0, 0.5),
            ] {
                let out = mixer.mix([r, p, y], t);
                assert!(out.motors.iter().all(|m| (0.0..=1.0).contains(m)), "{airmode:?} {out:?}");
            }
        }
    }

    #[test]
    fn yaw_yields_to_roll_and_pitch_when_saturated() {
        let out = QuadXMixer::default().mix([0.5, 0.0, 1.0], 0.5);
        assert!((roll_of(&out.motors) - 0.5).abs() < 1e-9, "{out:?}");
        assert!(out.saturated_positive[2] && !out.saturated_positive[0]);
    }
}
