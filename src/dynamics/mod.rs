//! The low layer pi_L: how a commanded acceleration becomes motion.
//!
//! Rank 2, uses `math` only. [`PointMass`] is MPE's semi-implicit double integrator; the
//! PX4-style quadrotor with its control cascade plugs in beside it (`dynamics.kind`).

mod point_mass;

pub use point_mass::{DynamicsConfig, DynamicsKind, PointMass, PointMassConfig};
