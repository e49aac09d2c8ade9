//! The `[sitl]` section: where the vehicles are on the network and PX4's offboard timings.
//!
//! Only `rally sitl` reads it; it changes nothing a simulated episode computes, so
//! `Config::results_hash` leaves it out.

use serde::{Deserialize, Serialize};

use crate::check::{Check, config_section, fail, require};

/// How a vehicle's local frame maps onto rally's world.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum OriginMode {
    /// Each vehicle's first reported position is its rally spawn point: PX4 SITL instances each
    /// start their local frame where they spawned, so only the displacement is taken.
    Spawn,
    /// Every vehicle reports in one shared local frame whose origin is rally's origin.
    Shared,
}

config_section! {
    /// The `[sitl]` section.
    #[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
    #[serde(default, deny_unknown_fields)]
    pub struct SitlConfig {
        /// Address the offboard links bind, one UDP port per vehicle.
        pub host: String = "127.0.0.1".into(),
        /// UDP port of vehicle 0; vehicle i is on `base_port + i` (PX4 SITL instance i sends its
        /// offboard link to 14540 + i).
        pub base_port: u32 = 14540,
        /// Explicit `udpin:HOST:PORT` endpoints, one per vehicle, in UAV order; empty = `host` and
        /// `base_port`.
        pub endpoints: Vec<String> = Vec::new(),
        /// Take-off and flight altitude above the vehicle's start, in m.
        pub altitude: f64 = 5.0,
        /// Take-off is done when every vehicle is this close to `altitude`, in m.
        pub altitude_tolerance: f64 = 0.3 => positive,
        /// How a vehicle's local frame maps onto rally's world.
        pub origin: OriginMode = OriginMode::Spawn,
        /// Seconds to wait for every vehicle's first heartbeat and position.
        pub connect_timeout: f64 = 10.0,
        /// Seconds of setpoint stream before OFFBOARD is asked (PX4 wants more than 1 s).
        pub warmup: f64 = 1.2 => float_in(1.0, 60.0, false),
        /// Setpoint rate before the episode (hold and take-off), in Hz.
        pub stream_hz: f64 = 20.0,
        /// Seconds to wait for a COMMAND_ACK before the command is sent again.
        pub ack_timeout: f64 = 1.0,
        /// How often a command is sent before its vehicle fails (TEMPORARILY_REJECTED answers
        /// count).
        pub command_attempts: u32 = 10,
        /// Seconds for the whole take-off.
        pub takeoff_timeout: f64 = 30.0,
        /// A vehicle whose last heartbeat is older than this, in s, is lost.
        pub heartbeat_timeout: f64 = 3.0,
        /// A vehicle whose last position is older than this, in s, is lost.
        pub position_timeout: f64 = 0.5,
    }
}

impl SitlConfig {
    /// The first value outside its range (keys inside `[sitl]`).
    pub fn check(&self) -> Check {
        self.check_fields()?;
        require(!self.host.trim().is_empty(), "host", &self.host, "a host name or address")?;
        require((1..=65535).contains(&self.base_port), "base_port", self.base_port, "in [1, 65535]")?;
        for e in &self.endpoints {
            if endpoint_host_port(e).is_none() {
                return fail("endpoints", e, "each of the form udpin:HOST:PORT (or udpout:HOST:PORT)");
            }
        }
        require(self.altitude > 0.0 && self.altitude <= 1000.0, "altitude", self.altitude, "in (0, 1000] m")?;
        require(
            self.altitude_tolerance < self.altitude,
            "altitude_tolerance",
            self.altitude_tolerance,
            "< sitl.altitude",
        )?;
        for (key, v) in [
            ("connect_timeout", self.connect_timeout),
            ("ack_timeout", self.ack_timeout),
            ("takeoff_timeout", self.takeoff_timeout),
            ("heartbeat_timeout", self.heartbeat_timeout),
            ("position_timeout", self.position_timeout),
        ] {
            require(v > 0.0 && v <= 3600.0, key, v, "in (0, 3600] s")?;
        }
        require(
            self.stream_hz > 2.0 && self.stream_hz <= 1000.0,
            "stream_hz",
            self.stream_hz,
            "in (2, 1000] Hz",
        )?;
        require(
            (1..=1000).contains(&self.command_attempts),
            "command_attempts",
            self.command_attempts,
            "in [1, 1000]",
        )
    }

    /// The endpoint of vehicle `i` of `n`: `endpoints[i]`, or `udpin:host:base_port+i`. `None`
    /// when `endpoints` is set but has no entry `i` or the port would pass 65535.
    pub fn endpoint(&self, i: usize) -> Option<String> {
        if !self.endpoints.is_empty() {
            return self.endpoints.get(i).cloned();
        }
        let port = u16::try_from(self.base_port as usize + i).ok()?;
        Some(format!("udpin:{}:{port}", self.host))
    }
}

/// The host and port of a `udpin:HOST:PORT` / `udpout:HOST:PORT` endpoint, if it is one.
pub fn endpoint_host_port(endpoint: &str) -> Option<(&str, u16)> {
    let rest = endpoint.strip_prefix("udpin:").or_else(|| endpoint.strip_prefix("udpout:"))?;
    let (host, port) = rest.rsplit_once(':')?;
    let port = port.parse().ok().filter(|&p| p > 0)?;
    (!host.is_empty()).then_some((host, port))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn defaults_pass_their_own_check() {
        assert_eq!(SitlConfig::default().check(), Ok(()));
    }

    #[test]
    fn vehicle_i_is_on_the_base_port_plus_i_unless_endpoints_are_listed() {
        let c = SitlConfig::default();
        assert_eq!(c.endpoint(0).as_deref(), Some("udpin:127.0.0.1:14540"));
        assert_eq!(c.endpoint(3).as_deref(), Some("udpin:127.0.0.1:14543"));
        let c = SitlConfig { base_port: 65535, ..SitlConfig::default() };
        assert_eq!(c.endpoint(1), None);
        let c = SitlConfig { endpoints: vec!["udpin:0.0.0.0:15000".into()], ..SitlConfig::default() };
        assert_eq!(c.endpoint(0).as_deref(), Some("udpin:0.0.0.0:15000"));
        assert_eq!(c.endpoint(1), None);
    }

    #[test]
    fn bad_values_name_their_key() {
        let bad = SitlConfig { endpoints: vec!["tcp:1.2.3.4".into()], ..SitlConfig::default() };
        assert_eq!(bad.check().unwrap_err().key, "endpoints");
        let bad = SitlConfig { warmup: 0.5, ..SitlConfig::default() };
        assert_eq!(bad.check().unwrap_err().key, "warmup");
        let bad = SitlConfig { stream_hz: 2.0, ..SitlConfig::default() };
        assert_eq!(bad.check().unwrap_err().key, "stream_hz");
        let bad = SitlConfig { altitude_tolerance: 5.0, ..SitlConfig::default() };
        assert_eq!(bad.check().unwrap_err().key, "altitude_tolerance");
        let bad = SitlConfig { position_timeout: f64::NAN, ..SitlConfig::default() };
        assert_eq!(bad.check().unwrap_err().key, "position_timeout");
        assert_eq!(endpoint_host_port("udpin::14540"), None);
        assert_eq!(endpoint_host_port("udpin:127.0.0.1:0"), None);
        assert_eq!(endpoint_host_port("udpout:10.0.0.2:14541"), Some(("10.0.0.2", 14541)));
    }
}
