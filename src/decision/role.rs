//! Roles of the high-level decision (Commander / Coordinator / Executor, plus the Decoy of the
//! four-role ablation).

use std::fmt;

use serde::{Deserialize, Serialize};

/// A UAV's role in the consensus round.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash, PartialOrd, Ord, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum Role {
    /// Decides for itself, maximising its own return.
    Commander,
    /// Balances team and own gain, following a Commander when it must.
    Coordinator,
    /// Follows Commanders and Coordinators, reverting to its own choice when none is valid.
    Executor,
    /// Draws the pursuer away from the formations (four-role ablation only).
    Decoy,
}

impl Role {
    /// All roles in index order.
    pub const ALL: [Role; 4] = [Role::Commander, Role::Coordinator, Role::Executor, Role::Decoy];

    /// The roles available with `n` roles (the paper's ablation): 1 = Executor; 2 = Commander,
    /// Executor; 3 = + Coordinator (default); 4 = + Decoy.
    pub fn set(n: usize) -> &'static [Role] {
        match n {
            0 | 1 => &[Role::Executor],
            2 => &[Role::Commander, Role::Executor],
            3 => &[Role::Commander, Role::Coordinator, Role::Executor],
            _ => &Role::ALL,
        }
    }

    /// Stable index (Commander 0, Coordinator 1, Executor 2, Decoy 3).
    pub fn index(self) -> usize {
        self as usize
    }

    /// The role's name as the prompts write it.
    pub fn name(self) -> &'static str {
        match self {
            Role::Commander => "Commander",
            Role::Coordinator => "Coordinator",
            Role::Executor => "Executor",
            Role::Decoy => "Decoy",
        }
    }
}

impl fmt::Display for Role {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str(self.name())
    }
}
