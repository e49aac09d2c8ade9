//! [`VehicleLink`]: one vehicle's MAVLink 2 connection (the `mavlink` crate's UDP transport and
//! common dialect): a reader thread that keeps the vehicle's latest [`Telemetry`], and the
//! messages rally sends (setpoints and commands), counted.

use std::collections::VecDeque;
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::{Arc, Mutex, MutexGuard, PoisonError};
use std::thread::JoinHandle;
use std::time::{Duration, Instant};

use mavlink::dialects::common::{
    COMMAND_LONG_DATA, MavAutopilot, MavCmd, MavFrame, MavMessage, MavModeFlag, MavResult,
    PositionTargetTypemask, SET_POSITION_TARGET_LOCAL_NED_DATA,
};
use mavlink::error::MessageReadError;
use mavlink::{Connectable, Connection, MavConnection, MavHeader, UdpConfig, UdpMode};

use super::SitlError;

/// rally's MAVLink identity: a ground/offboard system (255) and an onboard-computer component.
const OWN_SYSTEM: u8 = 255;
const OWN_COMPONENT: u8 = 191;
/// The autopilot's component id.
const AUTOPILOT: u8 = 1;
/// ACKs kept until taken; older ones are dropped first.
const MAX_QUEUED_ACKS: usize = 64;
/// How long the reader blocks before it looks at its stop flag.
const READ_TIMEOUT: Duration = Duration::from_millis(50);

/// A PX4 mode: (main, sub) as px4_custom_mode.h numbers them.
pub type Px4Mode = (u32, u32);
/// PX4 OFFBOARD (main 6).
pub const OFFBOARD: Px4Mode = (6, 0);
/// PX4 AUTO.LOITER (main 4, sub 3): Hold.
pub const HOLD: Px4Mode = (4, 3);

/// PX4's custom mode word of `mode`, as a HEARTBEAT carries it: main mode in bits 16-23, sub
/// mode in bits 24-31.
pub const fn custom_mode((main, sub): Px4Mode) -> u32 {
    (main << 16) | (sub << 24)
}

/// MAV_CMD_DO_SET_MODE's parameters for `mode`: base mode CUSTOM_MODE_ENABLED, then main and sub.
pub fn set_mode_params((main, sub): Px4Mode) -> [f32; 7] {
    [1.0, main as f32, sub as f32, 0.0, 0.0, 0.0, 0.0]
}

/// `type_mask` of a step: afx, afy and z used; x, y, vx, vy, vz, afz, yaw and yaw rate ignored
/// (0xD3B): the horizontal acceleration flown, the altitude held by PX4's position loop.
pub fn accel_mask() -> PositionTargetTypemask {
    use PositionTargetTypemask as M;
    M::POSITION_TARGET_TYPEMASK_X_IGNORE
        | M::POSITION_TARGET_TYPEMASK_Y_IGNORE
        | M::POSITION_TARGET_TYPEMASK_VX_IGNORE
        | M::POSITION_TARGET_TYPEMASK_VY_IGNORE
        | M::POSITION_TARGET_TYPEMASK_VZ_IGNORE
        | M::POSITION_TARGET_TYPEMASK_AZ_IGNORE
        | M::POSITION_TARGET_TYPEMASK_YAW_IGNORE
        | M::POSITION_TARGET_TYPEMASK_YAW_RATE_IGNORE
}

/// `type_mask` of a position setpoint (hold, take-off): x, y, z used (0xDF8).
pub fn position_mask() -> PositionTargetTypemask {
    use PositionTargetTypemask as M;
    M::POSITION_TARGET_TYPEMASK_VX_IGNORE
        | M::POSITION_TARGET_TYPEMASK_VY_IGNORE
        | M::POSITION_TARGET_TYPEMASK_VZ_IGNORE
        | M::POSITION_TARGET_TYPEMASK_AX_IGNORE
        | M::POSITION_TARGET_TYPEMASK_AY_IGNORE
        | M::POSITION_TARGET_TYPEMASK_AZ_IGNORE
        | M::POSITION_TARGET_TYPEMASK_YAW_IGNORE
        | M::POSITION_TARGET_TYPEMASK_YAW_RATE_IGNORE
}

/// What a vehicle last said, kept by the reader thread.
#[derive(Clone, Copy, Debug, Default)]
pub struct Telemetry {
    /// The system id of its heartbeats (the target of every message rally sends).
    pub system_id: Option<u8>,
    /// When the last HEARTBEAT from the autopilot came.
    pub heartbeat_at: Option<Instant>,
    /// Its autopilot is PX4.
    pub px4: bool,
    /// Its custom mode word.
    pub custom_mode: u32,
    /// Its armed flag.
    pub armed: bool,
    /// When the last LOCAL_POSITION_NED (or ODOMETRY) came.
    pub position_at: Option<Instant>,
    /// NED position, m.
    pub position: [f32; 3],
    /// NED velocity, m/s.
    pub velocity: [f32; 3],
    /// Position messages received.
    pub states: u64,
    /// Messages received in all.
    pub messages: u64,
    /// Frames that did not decode (bad CRC, unknown id).
    pub bad_frames: u64,
}

/// What the reader thread shares with the link: the telemetry and the COMMAND_ACKs not yet
/// taken by [`VehicleLink::take_ack`] (command, result, when; the oldest dropped past
/// `MAX_QUEUED_ACKS`).
#[derive(Debug, Default)]
struct Shared {
    telemetry: Telemetry,
    acks: VecDeque<(MavCmd, MavResult, Instant)>,
}

fn lock(m: &Mutex<Shared>) -> MutexGuard<'_, Shared> {
    m.lock().unwrap_or_else(PoisonError::into_inner)
}

/// One vehicle's link.
pub struct VehicleLink {
    endpoint: String,
    conn: Arc<Connection<MavMessage>>,
    shared: Arc<Mutex<Shared>>,
    stop: Arc<AtomicBool>,
    reader: Option<JoinHandle<()>>,
    started: Instant,
    /// Setpoints sent.
    pub setpoints: u64,
    /// Commands sent (every attempt).
    pub commands: u64,
}

impl std::fmt::Debug for VehicleLink {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("VehicleLink").field("endpoint", &self.endpoint).finish()
    }
}

impl VehicleLink {
    /// Opens `endpoint` (`udpin:HOST:PORT` binds and answers whoever speaks; `udpout:` sends
    /// to it) and starts its reader.
    pub fn open(endpoint: &str) -> Result<Self, SitlError> {
        let (mode, address) = match endpoint.split_once(':') {
            Some(("udpin", a)) => (UdpMode::Udpin, a),
            Some(("udpout", a)) => (UdpMode::Udpout, a),
            _ => {
                return Err(SitlError::Endpoint(
                    endpoint.into(),
                    "not udpin:HOST:PORT or udpout:HOST:PORT".into(),
                ));
            }
        };
        let conn = UdpConfig::new(address.to_string(), mode)
            .read_timeout(READ_TIMEOUT)
            .connect::<MavMessage>()
            .map_err(|e| SitlError::Endpoint(endpoint.into(), e.to_string()))?;
        let conn = Arc::new(conn);
        let shared = Arc::new(Mutex::new(Shared::default()));
        let stop = Arc::new(AtomicBool::new(false));
        let reader = {
            let (conn, shared, stop) = (conn.clone(), shared.clone(), stop.clone());
            std::thread::Builder::new()
                .name(format!("rally-mavlink-{address}"))
                .spawn(move || read_loop(&conn, &shared, &stop))
                .map_err(|e| SitlError::Endpoint(endpoint.into(), e.to_string()))?
        };
        Ok(Self {
            endpoint: endpoint.into(),
            conn,
            shared,
            stop,
            reader: Some(reader),
            started: Instant::now(),
            setpoints: 0,
            commands: 0,
        })
    }

    /// The endpoint it was opened on.
    pub fn endpoint(&self) -> &str {
        &self.endpoint
    }

    /// A copy of the latest telemetry.
    pub fn telemetry(&self) -> Telemetry {
        lock(&self.shared).telemetry
    }

    /// The first queued ACK of `command`, if one has come (earlier ones of it are dropped).
    pub fn take_ack(&self, command: MavCmd) -> Option<(MavResult, Instant)> {
        let mut t = lock(&self.shared);
        let k = t.acks.iter().position(|a| a.0 == command)?;
        let (_, result, at) = t.acks.remove(k)?;
        t.acks.retain(|a| a.0 != command);
        Some((result, at))
    }

    fn header(&self) -> MavHeader {
        MavHeader { system_id: OWN_SYSTEM.into(), component_id: OWN_COMPONENT, sequence: 0 }
    }

    fn target(&self) -> u8 {
        lock(&self.shared).telemetry.system_id.unwrap_or(0)
    }

    fn send(&self, msg: &MavMessage) -> Result<(), SitlError> {
        self.conn
            .send(&self.header(), msg)
            .map(|_| ())
            .map_err(|e| SitlError::Send(self.endpoint.clone(), e.to_string()))
    }

    /// SET_POSITION_TARGET_LOCAL_NED in `MAV_FRAME_LOCAL_NED` with `mask`, the fields given
    /// (NED; unused ones are sent as 0).
    pub fn setpoint(
        &mut self,
        mask: PositionTargetTypemask,
        position: [f32; 3],
        accel: [f32; 3],
    ) -> Result<(), SitlError> {
        let msg = MavMessage::SET_POSITION_TARGET_LOCAL_NED(SET_POSITION_TARGET_LOCAL_NED_DATA {
            time_boot_ms: self.started.elapsed().as_millis() as u32,
            target_system: self.target(),
            target_component: AUTOPILOT,
            coordinate_frame: MavFrame::MAV_FRAME_LOCAL_NED,
            type_mask: mask,
            x: position[0],
            y: position[1],
            z: position[2],
            vx: 0.0,
            vy: 0.0,
            vz: 0.0,
            afx: accel[0],
            afy: accel[1],
            afz: accel[2],
            yaw: 0.0,
            yaw_rate: 0.0,
        });
        self.send(&msg)?;
        self.setpoints += 1;
        Ok(())
    }

    /// COMMAND_LONG `command` with `params` (param1..7); `confirmation` counts resends.
    pub fn command(&mut self, command: MavCmd, params: [f32; 7], confirmation: u8) -> Result<(), SitlError> {
        let msg = MavMessage::COMMAND_LONG(COMMAND_LONG_DATA {
            target_system: self.target(),
            target_component: AUTOPILOT,
            command,
            confirmation,
            param1: params[0],
            param2: params[1],
            param3: params[2],
            param4: params[3],
            param5: params[4],
            param6: params[5],
            param7: params[6],
        });
        self.send(&msg)?;
        self.commands += 1;
        Ok(())
    }
}

impl Drop for VehicleLink {
    fn drop(&mut self) {
        self.stop.store(true, Ordering::Relaxed);
        if let Some(h) = self.reader.take() {
            let _ = h.join();
        }
    }
}

fn read_loop(conn: &Connection<MavMessage>, shared: &Mutex<Shared>, stop: &AtomicBool) {
    while !stop.load(Ordering::Relaxed) {
        match conn.recv() {
            Ok((header, msg)) => on_message(shared, header, msg),
            Err(MessageReadError::Io(e))
                if matches!(e.kind(), std::io::ErrorKind::WouldBlock | std::io::ErrorKind::TimedOut) => {}
            Err(MessageReadError::Io(_)) => std::thread::sleep(READ_TIMEOUT),
            Err(_) => lock(shared).telemetry.bad_frames += 1,
        }
    }
}

fn on_message(shared: &Mutex<Shared>, header: MavHeader, msg: MavMessage) {
    let now = Instant::now();
    let mut guard = lock(shared);
    let Shared { telemetry: t, acks } = &mut *guard;
    t.messages += 1;
    // Only the autopilot component speaks for the vehicle (a camera or gimbal may share its link).
    if header.component_id != AUTOPILOT {
        return;
    }
    match msg {
        MavMessage::HEARTBEAT(h) => {
            t.system_id = u8::try_from(header.system_id).ok();
            t.heartbeat_at = Some(now);
            t.px4 = h.autopilot == MavAutopilot::MAV_AUTOPILOT_PX4;
            t.custom_mode = h.custom_mode;
            t.armed = h.base_mode.contains(MavModeFlag::MAV_MODE_FLAG_SAFETY_ARMED);
        }
        MavMessage::LOCAL_POSITION_NED(p) => {
            t.position = [p.x, p.y, p.z];
            t.velocity = [p.vx, p.vy, p.vz];
            t.position_at = Some(now);
            t.states += 1;
        }
        // ODOMETRY's velocity is in its child frame (PX4: BODY_FRD), so only a LOCAL_NED one is
        // taken; the position is LOCAL_NED whenever frame_id says so.
        MavMessage::ODOMETRY(o) if o.frame_id == MavFrame::MAV_FRAME_LOCAL_NED => {
            t.position = [o.x, o.y, o.z];
            if o.child_frame_id == MavFrame::MAV_FRAME_LOCAL_NED {
                t.velocity = [o.vx, o.vy, o.vz];
            }
            t.position_at = Some(now);
            t.states += 1;
        }
        MavMessage::COMMAND_ACK(a) => {
            // ACKs nobody waits for (a Hold sent to a lost vehicle) must not pile up.
            if acks.len() >= MAX_QUEUED_ACKS {
                acks.pop_front();
            }
            acks.push_back((a.command, a.result, now));
        }
        _ => {}
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn px4_modes_encode_as_px4_custom_mode_h_says() {
        // main << 16 | sub << 24: OFFBOARD 0x00060000, AUTO.LOITER 0x03040000.
        assert_eq!(custom_mode(OFFBOARD), 0x0006_0000);
        assert_eq!(custom_mode(HOLD), 0x0304_0000);
        assert_eq!(set_mode_params(HOLD), [1.0, 4.0, 3.0, 0.0, 0.0, 0.0, 0.0]);
        // The step mask: afx, afy and z used (0xD3B); the hold mask: x, y, z used (0xDF8).
        assert_eq!(accel_mask().bits(), 0x0D3B);
        assert_eq!(position_mask().bits(), 0x0DF8);
    }
}
