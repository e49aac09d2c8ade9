//! The `[dynamics]` section: which low-layer model moves the UAV bodies, and the parameters of each.
//!
//! Every model's parameters are always present (with their defaults), so switching
//! `dynamics.kind` never needs another key.

use serde::{Deserialize, Serialize};

use crate::check::{Check, float_in, within};

use super::point_mass::PointMassConfig;
use super::px4_config::Px4Config;
use super::quadrotor::QuadrotorConfig;

/// Which low-layer model moves the bodies.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum DynamicsKind {
    /// MPE's damped double integrator.
    #[default]
    PointMass,
    /// A rigid-body quadrotor flown by PX4's multicopter cascade (the SITL mode).
    Px4,
}

/// The `[dynamics]` section: the model and its parameters.
#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct DynamicsConfig {
    /// Low-layer model. Default `point-mass`.
    pub kind: DynamicsKind,
    /// Point-mass parameters.
    pub point_mass: PointMassConfig,
    /// The rigid-body quadrotor of the `px4` model.
    pub quadrotor: QuadrotorConfig,
    /// PX4's control cascade of the `px4` model, with PX4's parameter names.
    pub px4: Px4Config,
}

impl DynamicsConfig {
    /// The first value outside its range (keys inside `[dynamics]`).
    pub fn check(&self) -> Check {
        let damping = self.point_mass.damping;
        within("point_mass", float_in("damping", damping, 0.0, 1.0, true))?;
        within("quadrotor", self.quadrotor.check())?;
        within("px4", self.px4.check())
    }
}
