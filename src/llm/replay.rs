//! [`ReplayBook`]: the answers of recorded decisions, by (episode seed, decision step, agent,
//! slot): the `replay` backend. A decision log keeps each agent's stage-1 reply (`initial`)
//! and stage-2 reply (`consensus`); single-call policies use the initial slot, and CoNavGPT's
//! central answer sits in agent 0's initial slot.
//!
//! Filling a book from episode logs lives with the log reader (`runner`), which may see both
//! this module and `record`.

use crate::decision::{Source, Stage};
use std::collections::HashMap;

use super::answer::Answer;
use super::ask::Round;
use super::backend::{Backend, Shared};
use super::error::CallError;
use crate::reason::Ask;

use super::stats::LlmStats;

/// Which reply of a recorded decision.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash)]
pub enum Slot {
    /// The stage-1 (or only) reply.
    Initial,
    /// The stage-2 reply.
    Consensus,
}

impl Slot {
    /// Where the answer of `stage` is recorded.
    pub fn of(stage: Stage) -> Self {
        match stage {
            Stage::Cons => Slot::Consensus,
            Stage::Init | Stage::OneStage | Stage::Ditto | Stage::Central => Slot::Initial,
        }
    }
}

/// Recorded answers.
#[derive(Clone, Debug, Default, PartialEq)]
pub struct ReplayBook {
    answers: HashMap<(u64, usize, usize, Slot), String>,
}

impl ReplayBook {
    /// An empty book.
    pub fn new() -> Self {
        Self::default()
    }

    /// Records `text` as the `slot` reply of `agent` at decision step `step` of episode `seed`.
    pub fn insert(&mut self, seed: u64, step: usize, agent: usize, slot: Slot, text: impl Into<String>) {
        self.answers.insert((seed, step, agent, slot), text.into());
    }

    /// The recorded reply, if any.
    pub fn get(&self, seed: u64, step: usize, agent: usize, slot: Slot) -> Option<&str> {
        self.answers.get(&(seed, step, agent, slot)).map(String::as_str)
    }

    /// Number of recorded replies.
    pub fn len(&self) -> usize {
        self.answers.len()
    }

    /// Whether nothing is recorded.
    pub fn is_empty(&self) -> bool {
        self.answers.is_empty()
    }
}

/// The `replay` backend: each call's recorded reply, or [`CallError::NotRecorded`].
impl Backend for ReplayBook {
    fn answer(&self, _: &Shared, round: &Round<'_>, asks: &[Ask], _: &mut LlmStats) -> Vec<Answer> {
        asks.iter()
            .map(|a| match self.get(round.seed, round.ctx.step, a.agent, Slot::of(a.stage)) {
                Some(t) => Answer::text(t.to_string(), Source::Replay),
                None => Answer::failed(CallError::NotRecorded, Source::Replay),
            })
            .collect()
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn answers_are_found_by_their_full_key_only() {
        let mut b = ReplayBook::new();
        b.insert(7, 50, 2, Slot::of(Stage::Cons), "I recommend going to target [8, 8]");
        assert_eq!(b.get(7, 50, 2, Slot::Consensus), Some("I recommend going to target [8, 8]"));
        assert_eq!(b.get(7, 50, 2, Slot::Initial), None);
        assert_eq!(b.get(8, 50, 2, Slot::Consensus), None);
        assert_eq!(Slot::of(Stage::Central), Slot::Initial);
        assert_eq!(b.len(), 1);
    }
}
