//! The rules reasoner, policy logic below the LLM service: [`RulesReasoner`] (the prompts'
//! chain-of-thought rules applied deterministically: intents by score, roles by rank, the
//! stage-2 consensus) with its weights [`RulesConfig`] (`[policy.rules]`), the one message a
//! neighbour sends ([`NeighbourView`]), what one agent is asked in a round ([`Ask`]), the chain of
//! thought the reasoner writes as the offline teacher ([`reasoning`]), and the two answer
//! sentences of the two-stage consensus that the reasoner writes and the LLM parsers read back
//! ([`sentence`]).
//!
//! Rank 4.8: imports check, math, world, env (o_i) and decision (roles, the round's context). The `rules` policy, the role
//! rule (`policy/roles.rs`) and the `rules` backend of the LLM service (`llm/rules.rs`) call it.

mod reasoner;
pub mod sentence;
mod teacher;

pub use reasoner::{Ask, Intent, NeighbourView, RulesConfig, RulesReasoner};
pub use sentence::{format_point, goal_of};
pub use teacher::reasoning;
