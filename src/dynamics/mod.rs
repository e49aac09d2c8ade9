//! The low layer pi_L: how a commanded acceleration becomes motion.
//!
//! Rank 2, uses `math` only. [`PointMass`] is MPE's semi-implicit double integrator;
//! [`Px4Swarm`] flies one rigid-body [`Quadrotor`] per agent with PX4's cascade
//! ([`Px4Cascade`]: acceleration -> thrust vector -> attitude -> body rates -> mixer -> motors).
//! Both sit behind the [`LowLevel`] seam the environment holds; [`make_low_level`] picks one
//! by `dynamics.kind`.

mod config;
mod low_level;
mod mixer;
mod point_mass;
mod px4;
mod px4_config;
mod px4_swarm;
mod quadrotor;
#[cfg(test)]
mod tests;

pub use config::{DynamicsConfig, DynamicsKind};
pub use low_level::{LowLevel, LowLevelMetrics, Telemetry};
pub use mixer::{Airmode, MixerOutput, QuadXMixer};
pub use point_mass::{PointMass, PointMassConfig};
pub use px4::{CascadeOutput, Px4Cascade};
pub use px4_config::Px4Config;
pub use px4_swarm::Px4Swarm;
pub use quadrotor::{GRAVITY, Quadrotor, QuadrotorConfig, QuadrotorState, Vec3};

/// The configured low layer for UAVs with speed limit `max_speed` (m/s) and acceleration limit
/// `max_accel` (m/s^2).
pub fn make_low_level(
    cfg: &DynamicsConfig,
    max_speed: crate::math::Real,
    max_accel: crate::math::Real,
) -> Box<dyn LowLevel> {
    let point_mass = PointMass::new(cfg.point_mass.damping, max_speed, max_accel);
    match cfg.kind {
        DynamicsKind::PointMass => Box::new(point_mass),
        DynamicsKind::Px4 => Box::new(Px4Swarm::new(&cfg.quadrotor, &cfg.px4, point_mass)),
    }
}
