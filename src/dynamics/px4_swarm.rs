//! [`Px4Swarm`]: one [`Quadrotor`] flown by one [`Px4Cascade`] per agent, behind the
//! [`LowLevel`] seam, with the per-episode metrics (max tilt, altitude error, acceleration
//! tracking error).
//!
//! The swarm's plane is (x east, y north); the quadrotor lives in NED, so horizontal vectors
//! cross the seam with their two components swapped. Each `advance` runs the inner loop for the
//! whole environment step and returns the step's mean velocity, so that rapier, moving the
//! body at that constant velocity, lands exactly where the model is.

use nalgebra::Vector2;

use super::low_level::{LowLevel, LowLevelMetrics, Telemetry};
use super::point_mass::PointMass;
use super::px4::Px4Cascade;
use super::px4_config::Px4Config;
use super::quadrotor::{Quadrotor, QuadrotorConfig, Vec3};
use crate::math::{Real, Vec2, clamp_norm, vec2};

/// A horizontal displacement this large between rapier and the model means a contact (or an
/// edited scene), in m.
const SYNC_TOLERANCE: Real = 1e-6;

/// Swarm (east, north) to NED (north, east), and back: the same swap.
#[inline]
fn swap(v: Vec2) -> Vector2<Real> {
    Vector2::new(v.y, v.x)
}

#[inline]
fn horizontal(v: &Vec3) -> Vec2 {
    vec2(v.y, v.x)
}

struct Agent {
    quad: Quadrotor,
    cascade: Px4Cascade,
    /// Where rapier should put the body after this step, and the velocity it moves with.
    predicted: Vec2,
    mean_velocity: Vec2,
}

/// The `px4` low layer: a quadrotor and PX4 cascade per agent.
pub struct Px4Swarm {
    quad_cfg: QuadrotorConfig,
    px4_cfg: Px4Config,
    /// The point-mass model whose realised acceleration is the setpoint when `mpe_reference`.
    reference: PointMass,
    agents: Vec<Agent>,
    max_tilt: Real,
    max_altitude_error: Real,
    sq_accel_error: Real,
    samples: usize,
    rejected: usize,
}

impl Px4Swarm {
    /// A swarm with no agents yet ([`LowLevel::reset`] creates them). `reference` gives the
    /// damping and limits of the point-mass answer to a command.
    pub fn new(quad_cfg: &QuadrotorConfig, px4_cfg: &Px4Config, reference: PointMass) -> Self {
        Self {
            quad_cfg: quad_cfg.clone(),
            px4_cfg: px4_cfg.clone(),
            reference,
            agents: Vec::new(),
            max_tilt: 0.0,
            max_altitude_error: 0.0,
            sq_accel_error: 0.0,
            samples: 0,
            rejected: 0,
        }
    }

    /// Number of vehicles.
    pub fn len(&self) -> usize {
        self.agents.len()
    }

    /// True when there are no vehicles.
    pub fn is_empty(&self) -> bool {
        self.agents.is_empty()
    }

    /// Vehicle `i`'s rigid body.
    pub fn quadrotor(&self, i: usize) -> Option<&Quadrotor> {
        self.agents.get(i).map(|a| &a.quad)
    }

    /// Vehicle `i`'s cascade.
    pub fn cascade(&self, i: usize) -> Option<&Px4Cascade> {
        self.agents.get(i).map(|a| &a.cascade)
    }

    /// Inner steps per environment step of length `dt`, and the inner step length.
    fn inner_steps(&self, dt: Real) -> (usize, Real) {
        let n = (dt * self.quad_cfg.inner_rate_hz).round().max(1.0) as usize;
        (n, dt / n as Real)
    }

    fn spawn(&self, position: Vec2) -> Agent {
        let p = Vec3::new(position.y, position.x, -self.px4_cfg.altitude);
        Agent {
            quad: Quadrotor::new(&self.quad_cfg, p),
            cascade: Px4Cascade::new(&self.px4_cfg),
            predicted: position,
            mean_velocity: Vec2::zeros(),
        }
    }
}

impl LowLevel for Px4Swarm {
    fn reset(&mut self, positions: &[Vec2]) {
        self.agents = positions.iter().map(|&p| self.spawn(p)).collect();
        self.max_tilt = 0.0;
        self.max_altitude_error = 0.0;
        self.sq_accel_error = 0.0;
        self.samples = 0;
        self.rejected = 0;
    }

    fn place(&mut self, i: usize, position: Vec2, velocity: Vec2) {
        let Some(mut agent) = self.agents.get(i).map(|_| self.spawn(position)) else {
            debug_assert!(false, "place: no agent {i}");
            return;
        };
        let v = swap(velocity);
        agent.quad.state.velocity = Vec3::new(v.x, v.y, 0.0);
        agent.mean_velocity = velocity;
        self.agents[i] = agent;
    }

    fn advance(&mut self, i: usize, velocity: Vec2, accel: Vec2, dt: Real) -> Vec2 {
        let (n, h) = self.inner_steps(dt);
        let Some(agent) = self.agents.get_mut(i) else {
            debug_assert!(false, "advance: no agent {i}");
            return velocity;
        };
        let accel = if accel.iter().all(|a| a.is_finite()) {
            accel
        } else {
            self.rejected += 1;
            Vec2::zeros()
        };
        let v0 = horizontal(&agent.quad.state.velocity);
        let setpoint = if self.px4_cfg.mpe_reference {
            (self.reference.next_velocity(v0, accel, dt) - v0) / dt
        } else {
            clamp_norm(accel, self.reference.max_accel)
        };
        let sp = swap(setpoint);
        let start = agent.quad.state.position;
        let altitude = self.px4_cfg.altitude;
        for _ in 0..n {
            let motors = agent.cascade.update(&agent.quad.state, sp, h);
            agent.quad.step(&motors, h);
            let s = &agent.quad.state;
            self.max_tilt = self.max_tilt.max(s.tilt());
            self.max_altitude_error = self.max_altitude_error.max((-s.position.z - altitude).abs());
        }
        let s = &agent.quad.state;
        let mean = horizontal(&(s.position - start)) / dt;
        let realised = (horizontal(&s.velocity) - v0) / dt;
        self.sq_accel_error += (setpoint - realised).norm_squared();
        self.samples += 1;
        agent.predicted = horizontal(&s.position);
        agent.mean_velocity = mean;
        debug_assert!(mean.iter().all(|m| m.is_finite()));
        mean
    }

    fn sync(&mut self, i: usize, position: Vec2, velocity: Vec2) -> Vec2 {
        let Some(agent) = self.agents.get_mut(i) else {
            debug_assert!(false, "sync: no agent {i}");
            return velocity;
        };
        let s = &mut agent.quad.state;
        let moved = (position - agent.predicted).norm() > SYNC_TOLERANCE
            || (velocity - agent.mean_velocity).norm() > SYNC_TOLERANCE;
        if moved && position.iter().chain(velocity.iter()).all(|x| x.is_finite()) {
            // Take rapier's position, and the velocity change its contact solver applied to the
            // step's mean velocity. Along that change (the contact normal) the end-of-step
            // velocity may not point further into the contact than rapier's answer does.
            let dv = velocity - agent.mean_velocity;
            let mut v = horizontal(&s.velocity) + dv;
            if dv.norm() > SYNC_TOLERANCE {
                let n = dv / dv.norm();
                v += n * (velocity.dot(&n) - v.dot(&n)).max(0.0);
            }
            let (p, v) = (swap(position), swap(v));
            s.position.x = p.x;
            s.position.y = p.y;
            s.velocity.x = v.x;
            s.velocity.y = v.y;
            agent.predicted = position;
            agent.mean_velocity = velocity;
        }
        horizontal(&s.velocity)
    }

    fn metrics(&self) -> LowLevelMetrics {
        let cascade_rejected: usize = self.agents.iter().map(|a| a.cascade.rejected_setpoints()).sum();
        LowLevelMetrics {
            max_tilt_deg: self.max_tilt.to_degrees(),
            max_altitude_error: self.max_altitude_error,
            rms_accel_error: if self.samples > 0 {
                (self.sq_accel_error / self.samples as Real).sqrt()
            } else {
                0.0
            },
            rejected_setpoints: self.rejected + cascade_rejected,
        }
    }

    fn telemetry(&self, i: usize) -> Option<Telemetry> {
        let a = self.agents.get(i)?;
        let s = &a.quad.state;
        let (roll, pitch, yaw) = s.attitude.euler_angles();
        let last = a.cascade.last();
        Some(Telemetry {
            roll,
            pitch,
            yaw,
            altitude: -s.position.z,
            thrust_setpoint: last.thrust,
            motors: last.mix.motors,
        })
    }
}
