//! The swarm's bodies out there: each UAV one MAVLink vehicle (PX4 SITL or a real autopilot)
//! flown through PX4's offboard API, as the paper's Gazebo + PX4 setup does.
//!
//! - [`config`]: the `[sitl]` section (ports, altitude, PX4's timings).
//! - [`frame`]: rally's world frame (x east, y north) against MAVLink's `LOCAL_NED`, once.
//! - [`link`]: one vehicle's connection (the `mavlink` crate, common dialect, UDP), its reader
//!   thread and its counted sends.
//! - [`swarm`]: PX4's handshake for every vehicle (heartbeat, setpoint stream, OFFBOARD, arm,
//!   take-off), a step's setpoints and states, lost vehicles held and dropped, landing.
//!
//! The episode loop that drives it in real time is `runner::sitl`.

pub mod config;
pub mod frame;
pub mod link;
pub mod swarm;

pub use config::SitlConfig;
pub use swarm::{Swarm, VehicleStats};

/// What can stop a SITL run; every message names the vehicle (UAV index and endpoint).
#[derive(Debug, thiserror::Error)]
pub enum SitlError {
    /// An endpoint that cannot be opened.
    #[error("cannot open the MAVLink endpoint {0}: {1}")]
    Endpoint(String, String),
    /// A send that failed at the socket.
    #[error("cannot send to {0}: {1}")]
    Send(String, String),
    /// A vehicle that never said something it must.
    #[error("vehicle {vehicle} ({endpoint}): {what} within {seconds} s (sitl.connect_timeout)")]
    Silent {
        /// UAV index.
        vehicle: usize,
        /// Its endpoint.
        endpoint: String,
        /// What did not come.
        what: &'static str,
        /// How long rally waited.
        seconds: f64,
    },
    /// A vehicle whose autopilot is not PX4 (its custom modes would mean something else).
    #[error("vehicle {vehicle} ({endpoint}): its heartbeat is not from a PX4 autopilot")]
    NotPx4 {
        /// UAV index.
        vehicle: usize,
        /// Its endpoint.
        endpoint: String,
    },
    /// A command the vehicle refused or never acknowledged.
    #[error("vehicle {vehicle} ({endpoint}): {command} was answered {result}")]
    Rejected {
        /// UAV index.
        vehicle: usize,
        /// Its endpoint.
        endpoint: String,
        /// The command and what it asked, e.g. "MAV_CMD_DO_SET_MODE (OFFBOARD)".
        command: String,
        /// The result, e.g. "MAV_RESULT_DENIED", or "no COMMAND_ACK after 10 attempts".
        result: String,
    },
    /// Vehicles that were not up, armed and in OFFBOARD in time.
    #[error(
        "vehicles {vehicles:?} were not at sitl.altitude = {altitude} m, armed in OFFBOARD by their heartbeat, within sitl.takeoff_timeout = {seconds} s"
    )]
    Takeoff {
        /// UAV indices.
        vehicles: Vec<usize>,
        /// The altitude asked.
        altitude: f64,
        /// The time allowed.
        seconds: f64,
    },
}
