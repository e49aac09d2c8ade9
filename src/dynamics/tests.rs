//! Closed-loop tests of the quadrotor under PX4's cascade (hover, step response, limits,
//! anti-windup, NaN setpoints) and of the [`LowLevel`] seam against the point mass.
//!
//! The measured numbers are printed (`cargo test --release --lib dynamics:: -- --nocapture`).

use nalgebra::Vector2;

use super::*;
use crate::math::{Real, Vec2, vec2};

/// The default inner step, 1 / 250 Hz.
const H: Real = 0.004;

/// One vehicle and its cascade flown directly in NED.
struct Flight {
    quad: Quadrotor,
    cascade: Px4Cascade,
    altitude: Real,
}

impl Flight {
    fn new(quad: &QuadrotorConfig, px4: &Px4Config) -> Self {
        Self {
            quad: Quadrotor::new(quad, Vec3::new(0.0, 0.0, -px4.altitude)),
            cascade: Px4Cascade::new(px4),
            altitude: px4.altitude,
        }
    }

    fn default() -> Self {
        Self::new(&QuadrotorConfig::default(), &Px4Config::default())
    }

    /// One inner step with horizontal acceleration setpoint (north, east); the motor commands.
    fn step(&mut self, north: Real, east: Real) -> [Real; 4] {
        let m = self.cascade.update(&self.quad.state, Vector2::new(north, east), H);
        self.quad.step(&m, H);
        m
    }

    fn altitude_error(&self) -> Real {
        (-self.quad.state.position.z - self.altitude).abs()
    }

    fn tilt_deg(&self) -> Real {
        self.quad.state.tilt().to_degrees()
    }
}

fn steps(seconds: Real) -> usize {
    (seconds / H).round() as usize
}

#[test]
fn hover_holds_altitude_within_5cm_for_60s() {
    let mut f = Flight::default();
    let mut worst: Real = 0.0;
    for _ in 0..steps(60.0) {
        f.step(0.0, 0.0);
        worst = worst.max(f.altitude_error());
    }
    // A 10 % heavier vehicle than MPC_THR_HOVER assumes: the z-velocity integrator takes up the
    // difference after a short sag.
    let heavy = QuadrotorConfig { mass: 1.65, ..QuadrotorConfig::default() };
    let mut g = Flight::new(&heavy, &Px4Config::default());
    let mut sag: Real = 0.0;
    for _ in 0..steps(60.0) {
        g.step(0.0, 0.0);
        sag = sag.max(g.altitude_error());
    }
    println!(
        "hover 60 s: max altitude error {worst:.2e} m nominal, {sag:.4} m with +10 % mass (final {:.1e} m)",
        g.altitude_error()
    );
    assert!(worst < 0.05 && g.altitude_error() < 0.005 && sag < 0.25, "{worst} {sag}");
    assert!(f.quad.state.position.xy().norm() < 1e-6 && f.tilt_deg() < 1e-6);
}

#[test]
fn altitude_holds_within_5cm_while_manoeuvring_at_2_mps2() {
    // Tilting reduces the vertical thrust until the collective catches up (1 / cos tilt).
    let mut f = Flight::default();
    let mut worst: Real = 0.0;
    for k in 0..steps(60.0) {
        let t = k as Real * H;
        let a = if ((t / 2.0) as usize).is_multiple_of(2) { 2.0 } else { -2.0 };
        f.step(a, 0.5 * a);
        worst = worst.max(f.altitude_error());
    }
    println!("square-wave +-2 m/s^2 for 60 s: max altitude error {worst:.4} m");
    assert!(worst < 0.05, "{worst}");
}

#[test]
fn acceleration_step_is_tracked_with_px4_like_rise_time_and_overshoot() {
    // Drag off, so the realised acceleration is the thrust's horizontal share alone.
    let quad = QuadrotorConfig { linear_drag: 0.0, ..QuadrotorConfig::default() };
    let mut f = Flight::new(&quad, &Px4Config::default());
    let target = 2.0;
    let mut trace = Vec::new();
    let mut v_prev = 0.0;
    for _ in 0..steps(3.0) {
        f.step(target, 0.0);
        let v = f.quad.state.velocity.x;
        trace.push((v - v_prev) / H);
        v_prev = v;
    }
    let t_at = |frac: Real| trace.iter().position(|&a| a >= frac * target).map(|k| (k + 1) as Real * H);
    let rise = t_at(0.9).unwrap() - t_at(0.1).unwrap();
    let peak = trace.iter().copied().fold(0.0, Real::max);
    let overshoot = (peak / target - 1.0).max(0.0);
    let settled = *trace.last().unwrap();
    println!(
        "0 -> 2 m/s^2 step: 10-90 % rise {rise:.3} s, overshoot {:.1} %, t(50 %) {:.3} s, final {settled:.4} m/s^2",
        overshoot * 100.0,
        t_at(0.5).unwrap()
    );
    // The horizontal acceleration follows the tilt. With the rate loop closed (MC_ROLLRATE_P
    // 0.15 on 2 l T_max / I_xx = 126 rad/s^2 per unit torque: K = 19 1/s, or 14 with the D term
    // acting as added inertia) and MC_ROLL_P = 6.5, the tilt obeys s^2 + K s + 6.5 K: omega_n
    // ~ 9.5 rad/s, zeta ~ 0.73, so a 10-90 % rise of ~ 0.24 s and ~ 4 % overshoot; motor lag
    // and the rate integrator shift both a little. That is the range PX4 logs show for
    // attitude steps on stock gains (rise 0.1-0.3 s, overshoot under 10 %).
    assert!((0.12..=0.35).contains(&rise), "rise {rise}");
    assert!(overshoot < 0.10, "overshoot {overshoot}");
    assert!((settled - target).abs() < 0.01 * target, "{settled}");
}

#[test]
fn tilt_never_exceeds_mpc_tiltmax_air_even_for_huge_setpoints() {
    let mut f = Flight::default();
    let mut worst: Real = 0.0;
    let mut worst_sp: Real = 0.0;
    for k in 0..steps(20.0) {
        let t = k as Real * H;
        // Full reversals of a 1000 m/s^2 command every 1.5 s, rotating its direction.
        let sign = if ((t / 1.5) as usize).is_multiple_of(2) { 1.0 } else { -1.0 };
        let dir = 0.3 * t;
        f.step(sign * 1000.0 * dir.cos(), sign * 1000.0 * dir.sin());
        worst = worst.max(f.tilt_deg());
        let sp = f.cascade.last().attitude_setpoint * Vec3::z();
        worst_sp = worst_sp.max(sp.z.clamp(-1.0, 1.0).acos().to_degrees());
    }
    let mut g = Flight::default();
    let mut step_peak: Real = 0.0;
    for _ in 0..steps(3.0) {
        g.step(1000.0, 0.0);
        step_peak = step_peak.max(g.tilt_deg());
    }
    println!("1000 m/s^2 step from level: max tilt {step_peak:.3} deg");
    assert!(step_peak <= 47.0, "{step_peak}");
    println!(
        "1000 m/s^2 reversals: max tilt {worst:.3} deg, max tilt setpoint {worst_sp:.6} deg, max altitude error {:.3} m",
        f.altitude_error()
    );
    // MPC_TILTMAX_AIR bounds the setpoint exactly; the airframe follows it through the
    // attitude loop, whose ~4 % overshoot shows on a 90 deg reversal at the 220 deg/s rate limit.
    assert!(worst_sp <= 45.0 + 1e-9, "{worst_sp}");
    assert!(worst <= 48.0, "{worst}");
}

#[test]
fn motor_commands_stay_in_unit_range_for_wild_setpoints() {
    for airmode in [Airmode::Disabled, Airmode::RollPitch, Airmode::RollPitchYaw] {
        let px4 = Px4Config { mc_airmode: airmode, ..Px4Config::default() };
        let mut f = Flight::new(&QuadrotorConfig::default(), &px4);
        let mut x: u64 = 0x9e37_79b9_7f4a_7c15;
        for _ in 0..steps(30.0) {
            // xorshift: seeded, so every run sees the same commands.
            x ^= x << 13;
            x ^= x >> 7;
            x ^= x << 17;
            let a = ((x % 2001) as Real - 1000.0) * if x.is_multiple_of(7) { 1.0 } else { 0.005 };
            let m = f.step(a, -0.5 * a);
            assert!(m.iter().all(|m| (0.0..=1.0).contains(m)), "{airmode:?} {m:?}");
            assert!(f.quad.state.motors.iter().all(|m| (0.0..=1.0).contains(m)));
        }
        assert!(f.altitude_error() < 1.0, "{airmode:?} {}", f.altitude_error());
    }
}

#[test]
fn saturated_command_then_zero_settles_level_without_windup() {
    // Guards the saturation-aware integrators (mixer flags into RateControl, the z anti-windup):
    // a wound-up integrator would swing the vehicle past level when the command is released.
    let mut f = Flight::default();
    for _ in 0..steps(10.0) {
        f.step(1000.0, 0.0);
    }
    let (z_int, rate_int) = f.cascade.integrators();
    let held_tilt = f.tilt_deg();
    let mut swing: Real = 0.0;
    let mut settle = None;
    for k in 0..steps(5.0) {
        f.step(0.0, 0.0);
        // Tilting back past level means the body x axis points down-north (pitch > 0 in FRD).
        let (_, pitch, _) = f.quad.state.attitude.euler_angles();
        swing = swing.max(pitch.to_degrees());
        if settle.is_none() && f.tilt_deg() < 1.0 && f.quad.state.rates.norm() < 0.02 {
            settle = Some(k as Real * H);
        }
    }
    let (_, rate_int_after) = f.cascade.integrators();
    println!(
        "10 s saturated (tilt {held_tilt:.2} deg, z int {z_int:.3} m/s^2, rate int {:.4}) then zero: swing past level {swing:.2} deg, level within 1 deg after {:.3} s, final tilt {:.2e} deg",
        rate_int.norm(),
        settle.unwrap_or(Real::NAN),
        f.tilt_deg()
    );
    assert!((44.0..=45.0).contains(&held_tilt), "{held_tilt}");
    assert!(rate_int.norm() < 0.05 && rate_int_after.norm() < 0.05, "{rate_int} {rate_int_after}");
    assert!(swing < 3.0, "swing {swing}");
    assert!(settle.is_some_and(|t| t < 1.0), "{settle:?}");
    assert!(f.tilt_deg() < 0.05 && f.altitude_error() < 0.05, "{} {}", f.tilt_deg(), f.altitude_error());
}

#[test]
fn nan_setpoint_never_reaches_the_motors() {
    let mut f = Flight::default();
    let mut g = Flight::default();
    let bad = [Real::NAN, Real::INFINITY, Real::NEG_INFINITY];
    for k in 0..steps(5.0) {
        let m = f.step(bad[k % 3], if k % 2 == 0 { 1.0 } else { Real::NAN });
        let zero = g.step(0.0, 0.0);
        assert!(m.iter().all(|m| m.is_finite() && (0.0..=1.0).contains(m)), "{m:?}");
        // A rejected setpoint is a zero setpoint: the same motors as a clean zero command.
        assert_eq!(m, zero);
    }
    assert_eq!(f.cascade.rejected_setpoints(), steps(5.0));
    assert!(f.quad.state.position.iter().all(|p| p.is_finite()) && f.altitude_error() < 1e-9);
}

fn swarm(kind: DynamicsKind) -> Box<dyn LowLevel> {
    make_low_level(&DynamicsConfig { kind, ..DynamicsConfig::default() }, 1.0, 3.0)
}

/// Env-like loop without contacts: advance, move the body at the returned velocity, sync.
fn env_step(low: &mut dyn LowLevel, p: &mut [Vec2], v: &mut [Vec2], a: &[Vec2], dt: Real) {
    for i in 0..p.len() {
        let body = low.advance(i, v[i], a[i], dt);
        p[i] += body * dt;
        v[i] = low.sync(i, p[i], body);
    }
}

#[test]
fn px4_swarm_with_zero_command_holds_position_within_a_mm() {
    let mut low = swarm(DynamicsKind::Px4);
    let start: Vec<Vec2> = (0..11).map(|i| vec2(i as Real * 0.3 - 1.5, 0.2 * i as Real)).collect();
    low.reset(&start);
    let (mut p, mut v) = (start.clone(), vec![Vec2::zeros(); 11]);
    for _ in 0..100 {
        env_step(low.as_mut(), &mut p, &mut v, &[Vec2::zeros(); 11], 0.1);
    }
    let drift = p.iter().zip(&start).map(|(a, b)| (a - b).norm()).fold(0.0, Real::max);
    let m = low.metrics();
    assert!(drift < 1e-3, "{drift}");
    assert!(m.max_tilt_deg < 1e-6 && m.max_altitude_error < 1e-3 && m.rms_accel_error < 1e-6, "{m:?}");
    let t = low.telemetry(3).unwrap();
    assert!(t.motors.iter().all(|m| (m - 0.5).abs() < 1e-6) && (t.altitude - 2.0).abs() < 1e-3, "{t:?}");
}

/// Speed and position after 2 s of a 1 m/s^2 command from rest, through the seam.
fn two_seconds_of_1_mps2(cfg: &DynamicsConfig) -> (Vec2, Vec2) {
    let mut low = make_low_level(cfg, 1.0, 3.0);
    low.reset(&[Vec2::zeros()]);
    let (mut p, mut v) = ([Vec2::zeros()], [Vec2::zeros()]);
    for _ in 0..20 {
        env_step(low.as_mut(), &mut p, &mut v, &[vec2(1.0, 0.0)], 0.1);
    }
    (p[0], v[0])
}

#[test]
fn px4_tracks_a_1_mps2_command_close_to_the_point_mass_after_2s() {
    let mut cfg = DynamicsConfig::default();
    let (p_pm, v_pm) = two_seconds_of_1_mps2(&cfg);
    cfg.kind = DynamicsKind::Px4;
    let (p_px4, v_px4) = two_seconds_of_1_mps2(&cfg);
    cfg.quadrotor.linear_drag = 0.0;
    let (p_nodrag, v_nodrag) = two_seconds_of_1_mps2(&cfg);
    let rel = (v_px4.x - v_pm.x).abs() / v_pm.x;
    // Without drag the only difference is the response lag: the position gap over the speed.
    let lag = (p_pm.x - p_nodrag.x) / v_pm.x;
    println!(
        "1 m/s^2 for 2 s: point mass {:.4} m/s, px4 {:.4} m/s ({:.1} % apart; {:.4} m/s without drag), \
         position gap {:.3} m ({:.3} m without drag), equivalent lag {lag:.3} s",
        v_pm.x,
        v_px4.x,
        rel * 100.0,
        v_nodrag.x,
        p_pm.x - p_px4.x,
        p_pm.x - p_nodrag.x
    );
    assert!(rel < 0.2, "{rel}");
    assert!((v_nodrag.x - v_pm.x).abs() / v_pm.x < 0.02, "{v_nodrag}");
    assert!((0.05..=0.3).contains(&lag), "{lag}");
}

#[test]
fn point_mass_and_px4_reach_the_same_goals_with_a_bounded_path_difference() {
    // The mid layer's shape: PD to a goal, clamped to the acceleration limit; four goals in turn.
    let goals = [vec2(3.0, 2.0), vec2(-2.0, 4.0), vec2(-3.0, -3.0), vec2(2.0, -1.0)];
    let (mut pm, mut px4) = (swarm(DynamicsKind::PointMass), swarm(DynamicsKind::Px4));
    let start = [vec2(0.0, 0.0), vec2(0.5, -0.5), vec2(-0.5, 0.3)];
    pm.reset(&start);
    px4.reset(&start);
    let (mut p1, mut v1, mut p2, mut v2) = (start, [Vec2::zeros(); 3], start, [Vec2::zeros(); 3]);
    let pd = |p: &[Vec2; 3], v: &[Vec2; 3], g: Vec2| {
        let mut a = [Vec2::zeros(); 3];
        for i in 0..3 {
            a[i] = crate::math::clamp_norm((g + start[i] - p[i]) * 1.5 - v[i] * 0.5, 3.0);
        }
        a
    };
    let mut gap: Real = 0.0;
    for (n, &g) in goals.iter().enumerate() {
        for _ in 0..150 {
            let (a1, a2) = (pd(&p1, &v1, g), pd(&p2, &v2, g));
            env_step(pm.as_mut(), &mut p1, &mut v1, &a1, 0.1);
            env_step(px4.as_mut(), &mut p2, &mut v2, &a2, 0.1);
            gap = gap.max((0..3).map(|i| (p1[i] - p2[i]).norm()).fold(0.0, Real::max));
        }
        for i in 0..3 {
            assert!((p1[i] - g - start[i]).norm() < 0.05, "point mass missed goal {n}");
            assert!((p2[i] - g - start[i]).norm() < 0.05, "px4 missed goal {n}");
        }
    }
    let m = px4.metrics();
    println!("PD over 4 goals: max path difference {gap:.3} m; px4 {m:?}");
    assert!(gap < 0.5, "{gap}");
    assert!(m.max_tilt_deg < 45.0 && m.max_altitude_error < 0.05, "{m:?}");
}

#[test]
fn sync_adopts_a_contact_and_reports_the_end_of_step_velocity() {
    let mut low = swarm(DynamicsKind::Px4);
    low.reset(&[Vec2::zeros()]);
    let mut p = [Vec2::zeros()];
    let mut v = [Vec2::zeros()];
    for _ in 0..2 {
        env_step(low.as_mut(), &mut p, &mut v, &[vec2(2.0, 0.0)], 0.1);
    }
    // Accelerating: the end-of-step velocity leads the step's mean.
    let mean = low.advance(0, v[0], vec2(2.0, 0.0), 0.1);
    let end = low.sync(0, p[0] + mean * 0.1, mean);
    assert!(end.x > 0.0 && (end - mean).norm() > 1e-4 && (end - mean).norm() < 0.1, "{end} {mean}");
    // A wall east stopped the body: rapier reports it back 5 cm short with zero x velocity.
    let mean = low.advance(0, end, vec2(2.0, 0.0), 0.1);
    let wall = p[0] + mean * 0.1 - vec2(0.05, 0.0);
    let after = low.sync(0, wall, vec2(0.0, mean.y));
    assert!(after.x.abs() < 1e-9, "{after}");
    let again = low.sync(0, wall, vec2(0.0, mean.y));
    assert_eq!(after, again, "a second sync must not apply the contact twice");
    let next = low.advance(0, after, Vec2::zeros(), 0.1);
    assert!((next.x - after.x).abs() < 0.1, "{next} {after}");
}

#[test]
fn nan_command_through_the_seam_is_counted_and_flies_as_zero() {
    let mut low = swarm(DynamicsKind::Px4);
    low.reset(&[Vec2::zeros()]);
    let v = low.advance(0, Vec2::zeros(), vec2(Real::NAN, 0.0), 0.1);
    assert_eq!(v, Vec2::zeros());
    assert_eq!(low.metrics().rejected_setpoints, 1);
    assert!(low.telemetry(0).unwrap().motors.iter().all(|m| m.is_finite()));
}

#[test]
fn an_underpowered_vehicle_keeps_altitude_by_giving_up_tilt_without_windup() {
    // 2.4 kg on the default motors hovers at command 0.8 while MPC_THR_HOVER says 0.5: at 45 deg
    // the collective would need 0.8 / cos 45 = 1.13 > MPC_THR_MAX. PX4 gives vertical thrust
    // priority (horizontal cut to sqrt(max^2 - z^2)), so the tilt drops instead of the altitude,
    // and the z integrator must not charge while the collective sits at the limit.
    let heavy = QuadrotorConfig { mass: 2.4, ..QuadrotorConfig::default() };
    let mut f = Flight::new(&heavy, &Px4Config::default());
    for _ in 0..steps(20.0) {
        f.step(0.0, 0.0); // the integrator first learns the 0.8 hover
    }
    let (z_int_hover, _) = f.cascade.integrators();
    let (mut worst, mut tilt, mut tilt_sp, mut saturated): (Real, Real, Real, usize) = (0.0, 0.0, 0.0, 0);
    for _ in 0..steps(5.0) {
        f.step(1000.0, 0.0);
        worst = worst.max(f.altitude_error());
        tilt = tilt.max(f.tilt_deg());
        let z = f.cascade.last().attitude_setpoint * Vec3::z();
        tilt_sp = tilt_sp.max(z.z.clamp(-1.0, 1.0).acos().to_degrees());
        saturated += usize::from(f.cascade.last().thrust >= 0.999);
    }
    let (z_int_sat, _) = f.cascade.integrators();
    let held = f.tilt_deg();
    let mut after: Real = 0.0;
    for _ in 0..steps(10.0) {
        f.step(0.0, 0.0);
        after = after.max(f.altitude_error());
    }
    println!(
        "underpowered, 1000 m/s^2 for 5 s: collective at MPC_THR_MAX {:.0} % of the time, tilt {held:.1} deg held, {tilt:.1} peak (setpoint peak {tilt_sp:.1}), \
         altitude error {worst:.3} m (then {after:.3} m), z integrator {z_int_hover:.2} -> {z_int_sat:.2} m/s^2",
        100.0 * saturated as Real / steps(5.0) as Real,
    );
    assert!(saturated > steps(4.0), "{saturated}");
    // Vertical 0.8 of a unit collective leaves sqrt(1 - 0.8^2) = 0.6 horizontal: 36.9 deg held.
    assert!((held - 36.87).abs() < 0.5 && tilt_sp < 41.0 && tilt < 42.0, "{held} {tilt_sp} {tilt}");
    assert!(worst < 0.05 && after < 0.1 && f.altitude_error() < 0.005, "{worst} {after}");
    assert!((z_int_sat - z_int_hover).abs() < 0.5, "{z_int_hover} {z_int_sat}");
}
