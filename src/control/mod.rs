//! The mid layer pi_M: grouping of agents by goal, formation slots, and the nominal controller
//! that turns each agent's slot into an acceleration command.
//!
//! Rank 3: uses `check`, `math` and `world`. The CBF-QP safety filter sits after the nominal
//! command (its own files, `qp.rs` the only clarabel user).

mod assign;
mod config;
mod formation;
mod nominal;
mod qp;
mod qp2d;
mod safety;

pub use assign::Assignment;
pub use config::ControlConfig;
pub use formation::{FormationPlan, Group, Planner, ideal_shape, ring_radius};
pub use nominal::nominal_command;
pub use qp::{Qp, QpError, QpSolution};
pub use qp2d::project_2d;
pub use safety::{QpSolver, SafetyConfig, SafetyFilter, SafetyStats};
