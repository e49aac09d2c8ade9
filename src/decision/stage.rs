//! [`Stage`]: which call of a decision round (RALLY's two stages, the one-stage ablation, DITTO,
//! CoNavGPT's central call), with its stable index and report name.

use serde::{Deserialize, Serialize};

/// Which call of a decision round.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash, PartialOrd, Ord, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum Stage {
    /// RALLY stage 1, LLM_init(X_task, Y_init(o_i), M_CoT) -> g'_i.
    Init,
    /// RALLY stage 2, LLM_cons(X_task, M_CoT, Y_cons(z_i)) -> g_i.
    Cons,
    /// The one-stage ablation: o_i and the role -> g_i.
    OneStage,
    /// DITTO: o_i -> (own role, g_i).
    Ditto,
    /// CoNavGPT: the global state -> every g_i.
    Central,
}

impl Stage {
    /// All stages, in index order.
    pub const ALL: [Stage; 5] = [Stage::Init, Stage::Cons, Stage::OneStage, Stage::Ditto, Stage::Central];

    /// Stable index (the order of [`Stage::ALL`]).
    pub fn index(self) -> usize {
        self as usize
    }

    /// Name in reports.
    pub fn name(self) -> &'static str {
        match self {
            Stage::Init => "init",
            Stage::Cons => "cons",
            Stage::OneStage => "one-stage",
            Stage::Ditto => "ditto",
            Stage::Central => "central",
        }
    }
}
