//! [`Swarm`]: every vehicle's link through PX4's offboard handshake, then one step at a time.
//!
//! The handshake follows PX4's offboard rules (docs `flight_modes/offboard.md`): wait for each
//! vehicle's heartbeat (from a PX4 autopilot) and position; stream position setpoints at
//! `sitl.stream_hz` for `sitl.warmup` s; MAV_CMD_DO_SET_MODE with PX4's OFFBOARD custom mode;
//! MAV_CMD_COMPONENT_ARM_DISARM; climb to `sitl.altitude` on a position setpoint. Every command's
//! COMMAND_ACK is checked: TEMPORARILY_REJECTED (or none within `sitl.ack_timeout`) is sent
//! again while the stream goes on, up to `sitl.command_attempts`; any other refusal is an error
//! naming the vehicle, the command and the result. All vehicles go through it together.
//!
//! A step sends each flying vehicle the mid layer's horizontal acceleration with its altitude
//! held (type_mask 0xD3B in `MAV_FRAME_LOCAL_NED`) and reads its latest state. A vehicle whose
//! heartbeat or position is older than its timeout, or that left OFFBOARD, is commanded to Hold
//! (AUTO.LOITER) and dropped: it gets no more setpoints, and the runner takes it out of the
//! high layer's swarm.

use std::time::{Duration, Instant};

use mavlink::dialects::common::{MavCmd, MavResult};

use crate::math::Vec2;

use super::SitlError;
use super::config::{OriginMode, SitlConfig};
use super::frame::{altitude_to_down, ned_to_world, world_to_ned};
use super::link::{HOLD, OFFBOARD, VehicleLink, accel_mask, custom_mode, position_mask, set_mode_params};

/// One vehicle's link figures, as the log's `/sitl/link` holds them.
#[derive(Clone, Debug, Default, PartialEq, serde::Serialize)]
pub struct VehicleStats {
    /// UAV index.
    pub vehicle: usize,
    /// Its MAVLink system id.
    pub system_id: u8,
    /// Setpoints sent.
    pub setpoints: u64,
    /// Commands sent (every attempt).
    pub commands: u64,
    /// States (LOCAL_POSITION_NED / ODOMETRY) received.
    pub states: u64,
    /// Frames that did not decode.
    pub bad_frames: u64,
    /// Age of the state a step read, ms: the latency of what the controller sees.
    pub state_age_ms: f64,
    /// Mean time from a command to its COMMAND_ACK, ms (0 before the first).
    pub ack_ms: f64,
    /// The last horizontal acceleration setpoint sent, NED (north, east), m/s^2, as sent (f32).
    pub setpoint: [f32; 2],
    /// Why it was dropped ("" while it flies).
    pub lost: String,
}

/// One vehicle of the swarm.
struct Vehicle {
    link: VehicleLink,
    /// NED position where it started.
    start: [f32; 3],
    /// World offset added to its reported horizontal position.
    offset: Vec2,
    lost: Option<String>,
    ack_total: Duration,
    acks: u32,
    /// The last acceleration setpoint sent (north, east).
    last: [f32; 2],
}

impl Vehicle {
    fn flight_down(&self, cfg: &SitlConfig) -> f32 {
        self.start[2] + altitude_to_down(cfg.altitude)
    }

    fn hold_setpoint(&mut self, down: f32) -> Result<(), SitlError> {
        let p = [self.start[0], self.start[1], down];
        self.link.setpoint(position_mask(), p, [0.0; 3])
    }
}

/// A vehicle's state as the world takes it.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct BodyState {
    /// World position, m.
    pub position: Vec2,
    /// World velocity, m/s.
    pub velocity: Vec2,
}

/// The swarm's links.
pub struct Swarm {
    cfg: SitlConfig,
    vehicles: Vec<Vehicle>,
}

fn secs(s: f64) -> Duration {
    Duration::from_secs_f64(s)
}

impl Swarm {
    /// Opens one link per UAV (`spawn.len()` of them) and flies the handshake up to the take-off
    /// altitude. `spawn` is each UAV's world spawn point (the origin of a `spawn`-mode frame).
    pub fn start(cfg: &SitlConfig, spawn: &[Vec2]) -> Result<Self, SitlError> {
        let mut vehicles = Vec::with_capacity(spawn.len());
        for i in 0..spawn.len() {
            let endpoint = cfg.endpoint(i).ok_or_else(|| {
                SitlError::Endpoint(
                    format!("vehicle {i}"),
                    "no endpoint (sitl.endpoints lists fewer, or the port passes 65535)".into(),
                )
            })?;
            let link = VehicleLink::open(&endpoint)?;
            vehicles.push(Vehicle {
                link,
                start: [0.0; 3],
                offset: Vec2::zeros(),
                lost: None,
                ack_total: Duration::ZERO,
                last: [0.0; 2],
                acks: 0,
            });
        }
        let mut swarm = Self { cfg: cfg.clone(), vehicles };
        swarm.wait_alive()?;
        if let Err(e) = swarm.fly_up(spawn) {
            // Whatever was armed comes down again.
            swarm.land();
            return Err(e);
        }
        Ok(swarm)
    }

    /// The handshake after every vehicle has spoken: frames, warm-up, OFFBOARD, arm, take-off.
    fn fly_up(&mut self, spawn: &[Vec2]) -> Result<(), SitlError> {
        for (v, &p) in self.vehicles.iter_mut().zip(spawn) {
            let t = v.link.telemetry();
            v.start = t.position;
            v.offset = match self.cfg.origin {
                OriginMode::Spawn => p - ned_to_world(t.position[0], t.position[1]),
                OriginMode::Shared => Vec2::zeros(),
            };
        }
        let period = secs(1.0 / self.cfg.stream_hz);
        let warm = Instant::now();
        while warm.elapsed() < secs(self.cfg.warmup) {
            self.stream_hold(false)?;
            std::thread::sleep(period);
        }
        self.command_all(MavCmd::MAV_CMD_DO_SET_MODE, set_mode_params(OFFBOARD), "OFFBOARD")?;
        let arm = [1.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0];
        self.command_all(MavCmd::MAV_CMD_COMPONENT_ARM_DISARM, arm, "arm")?;
        self.take_off()
    }

    fn wait_alive(&mut self) -> Result<(), SitlError> {
        let t0 = Instant::now();
        loop {
            let mut missing = None;
            for (i, v) in self.vehicles.iter().enumerate() {
                let t = v.link.telemetry();
                if t.heartbeat_at.is_none() {
                    missing = Some((i, "no HEARTBEAT"));
                } else if !t.px4 {
                    let endpoint = v.link.endpoint().to_string();
                    return Err(SitlError::NotPx4 { vehicle: i, endpoint });
                } else if t.position_at.is_none() {
                    missing = Some((i, "no LOCAL_POSITION_NED"));
                }
                if missing.is_some() {
                    break;
                }
            }
            let Some((vehicle, what)) = missing else { return Ok(()) };
            if t0.elapsed() > secs(self.cfg.connect_timeout) {
                let endpoint = self.vehicles[vehicle].link.endpoint().to_string();
                return Err(SitlError::Silent { vehicle, endpoint, what, seconds: self.cfg.connect_timeout });
            }
            std::thread::sleep(Duration::from_millis(20));
        }
    }

    /// A position setpoint to every vehicle: its start, at the ground or (`up`) at altitude.
    fn stream_hold(&mut self, up: bool) -> Result<(), SitlError> {
        let cfg = &self.cfg;
        for v in &mut self.vehicles {
            let down = if up { v.flight_down(cfg) } else { v.start[2] };
            v.hold_setpoint(down)?;
        }
        Ok(())
    }

    /// Sends `command` to every vehicle and waits for each ACCEPTED, streaming the ground hold
    /// setpoint.
    fn command_all(&mut self, command: MavCmd, params: [f32; 7], what: &str) -> Result<(), SitlError> {
        let n = self.vehicles.len();
        let mut done = vec![false; n];
        let mut attempts = vec![0u32; n];
        let mut sent_at = vec![None::<Instant>; n];
        let period = secs(1.0 / self.cfg.stream_hz);
        let label = format!("{command:?} ({what})");
        while done.iter().any(|d| !d) {
            for i in 0..n {
                if done[i] {
                    continue;
                }
                let v = &mut self.vehicles[i];
                if let Some(sent) = sent_at[i] {
                    match v.link.take_ack(command) {
                        Some((MavResult::MAV_RESULT_ACCEPTED, at)) => {
                            v.ack_total += at.saturating_duration_since(sent);
                            v.acks += 1;
                            done[i] = true;
                            continue;
                        }
                        Some((
                            MavResult::MAV_RESULT_TEMPORARILY_REJECTED | MavResult::MAV_RESULT_IN_PROGRESS,
                            _,
                        )) => {
                            sent_at[i] = None;
                        }
                        Some((result, _)) => {
                            let endpoint = v.link.endpoint().to_string();
                            return Err(SitlError::Rejected {
                                vehicle: i,
                                endpoint,
                                command: label,
                                result: format!("{result:?}"),
                            });
                        }
                        None if sent.elapsed() > secs(self.cfg.ack_timeout) => sent_at[i] = None,
                        None => {}
                    }
                }
                if sent_at[i].is_none() {
                    if attempts[i] >= self.cfg.command_attempts {
                        let endpoint = v.link.endpoint().to_string();
                        let result =
                            format!("not accepted after {} attempts (sitl.command_attempts)", attempts[i]);
                        return Err(SitlError::Rejected { vehicle: i, endpoint, command: label, result });
                    }
                    // A resend raises `confirmation`, as MAVLink's command protocol asks.
                    v.link.command(command, params, attempts[i].min(255) as u8)?;
                    attempts[i] += 1;
                    sent_at[i] = Some(Instant::now());
                }
            }
            self.stream_hold(false)?;
            std::thread::sleep(period);
        }
        Ok(())
    }

    /// Climbs to the altitude; done when every vehicle is there and its heartbeat confirms
    /// OFFBOARD and armed (heartbeats come at 1 Hz, so the ACKs alone may be ahead of them).
    fn take_off(&mut self) -> Result<(), SitlError> {
        let t0 = Instant::now();
        let period = secs(1.0 / self.cfg.stream_hz);
        loop {
            self.stream_hold(true)?;
            let low: Vec<usize> = (0..self.vehicles.len())
                .filter(|&i| {
                    let v = &self.vehicles[i];
                    let t = v.link.telemetry();
                    let off = (t.position[2] - v.flight_down(&self.cfg)).abs() as f64;
                    off > self.cfg.altitude_tolerance || t.custom_mode != custom_mode(OFFBOARD) || !t.armed
                })
                .collect();
            if low.is_empty() {
                return Ok(());
            }
            if t0.elapsed() > secs(self.cfg.takeoff_timeout) {
                let (altitude, seconds) = (self.cfg.altitude, self.cfg.takeoff_timeout);
                return Err(SitlError::Takeoff { vehicles: low, altitude, seconds });
            }
            std::thread::sleep(period);
        }
    }

    /// Number of vehicles.
    pub fn len(&self) -> usize {
        self.vehicles.len()
    }

    /// Whether vehicle `i` still flies in the swarm.
    pub fn flying(&self, i: usize) -> bool {
        self.vehicles.get(i).is_some_and(|v| v.lost.is_none())
    }

    /// Every vehicle's latest state in the world frame; first drops (Hold, no more setpoints)
    /// any flying vehicle that went silent or left OFFBOARD, and returns the newly dropped
    /// with the reason.
    pub fn read(&mut self, ages: &mut Vec<f64>) -> (Vec<BodyState>, Vec<(usize, String)>) {
        let now = Instant::now();
        let cfg = &self.cfg;
        let mut dropped = Vec::new();
        let mut states = Vec::with_capacity(self.vehicles.len());
        ages.clear();
        for (i, v) in self.vehicles.iter_mut().enumerate() {
            let t = v.link.telemetry();
            let age = |at: Option<Instant>| {
                at.map_or(f64::INFINITY, |a| now.saturating_duration_since(a).as_secs_f64())
            };
            let (hb, pos) = (age(t.heartbeat_at), age(t.position_at));
            ages.push(pos * 1e3);
            if v.lost.is_none() {
                let reason = if hb > cfg.heartbeat_timeout {
                    Some(format!(
                        "no heartbeat for {hb:.2} s (sitl.heartbeat_timeout = {} s)",
                        cfg.heartbeat_timeout
                    ))
                } else if pos > cfg.position_timeout {
                    Some(format!(
                        "no position for {pos:.2} s (sitl.position_timeout = {} s)",
                        cfg.position_timeout
                    ))
                } else if t.custom_mode != custom_mode(OFFBOARD) {
                    Some(format!("left OFFBOARD (custom mode {:#010x})", t.custom_mode))
                } else {
                    None
                };
                if let Some(r) = reason {
                    // Hold where it is; a vehicle that no longer listens is past help, so a send
                    // error changes nothing here.
                    let _ = v.link.command(MavCmd::MAV_CMD_DO_SET_MODE, set_mode_params(HOLD), 0);
                    v.lost = Some(r.clone());
                    dropped.push((i, r));
                }
            }
            states.push(BodyState {
                position: v.offset + ned_to_world(t.position[0], t.position[1]),
                velocity: ned_to_world(t.velocity[0], t.velocity[1]),
            });
        }
        (states, dropped)
    }

    /// Sends every flying vehicle its world-frame horizontal acceleration (m/s^2) with its
    /// altitude held.
    pub fn command(&mut self, accelerations: &[Vec2]) -> Result<(), SitlError> {
        let cfg = &self.cfg;
        for (v, &a) in self.vehicles.iter_mut().zip(accelerations) {
            if v.lost.is_some() {
                continue;
            }
            let [n, e] = world_to_ned(a);
            let down = v.flight_down(cfg);
            v.link.setpoint(accel_mask(), [0.0, 0.0, down], [n, e, 0.0])?;
            v.last = [n, e];
        }
        Ok(())
    }

    /// Lands every vehicle (MAV_CMD_NAV_LAND), lost ones too, and returns the vehicles that did
    /// not acknowledge it with what they answered.
    pub fn land(&mut self) -> Vec<(usize, String)> {
        let mut failed = Vec::new();
        let land = [0.0, 0.0, 0.0, f32::NAN, f32::NAN, f32::NAN, f32::NAN];
        for v in &mut self.vehicles {
            let _ = v.link.take_ack(MavCmd::MAV_CMD_NAV_LAND);
            let _ = v.link.command(MavCmd::MAV_CMD_NAV_LAND, land, 0);
        }
        let t0 = Instant::now();
        let mut pending: Vec<usize> = (0..self.vehicles.len()).collect();
        while !pending.is_empty() && t0.elapsed() < secs(self.cfg.ack_timeout * 2.0) {
            pending.retain(|&i| match self.vehicles[i].link.take_ack(MavCmd::MAV_CMD_NAV_LAND) {
                Some((MavResult::MAV_RESULT_ACCEPTED, _)) => false,
                Some((r, _)) => {
                    failed.push((i, format!("{r:?}")));
                    false
                }
                None => true,
            });
            std::thread::sleep(Duration::from_millis(20));
        }
        failed.extend(pending.into_iter().map(|i| (i, "no COMMAND_ACK".to_string())));
        failed.sort();
        failed
    }

    /// Every vehicle's link figures; `ages` from the last [`Swarm::read`].
    pub fn stats(&self, ages: &[f64]) -> Vec<VehicleStats> {
        self.vehicles
            .iter()
            .enumerate()
            .map(|(i, v)| {
                let t = v.link.telemetry();
                VehicleStats {
                    vehicle: i,
                    system_id: t.system_id.unwrap_or(0),
                    setpoints: v.link.setpoints,
                    commands: v.link.commands,
                    states: t.states,
                    bad_frames: t.bad_frames,
                    state_age_ms: ages.get(i).copied().filter(|a| a.is_finite()).unwrap_or(0.0),
                    ack_ms: if v.acks == 0 {
                        0.0
                    } else {
                        v.ack_total.as_secs_f64() * 1e3 / f64::from(v.acks)
                    },
                    setpoint: v.last,
                    lost: v.lost.clone().unwrap_or_default(),
                }
            })
            .collect()
    }
}
