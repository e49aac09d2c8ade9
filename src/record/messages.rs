//! The JSON messages of an episode log: `/episode` (start and end), `/state` (every step) and
//! `/decision` (every agent at every decision round). The same types serialise when recording
//! and deserialise when replaying; their JSON schemas are in `schemas/` (see [`super::schemas`]).
//!
//! Reward values and urgencies are written in their shortest round-trip form and read back with
//! serde_json's `float_roundtrip` parser, so they are bit-identical to the ones recorded;
//! positions and velocities are rounded to [`KINEMATIC_DECIMALS`] decimals.

use serde::{Deserialize, Serialize};

use crate::decision::{Fallback, Role, Source, Stage, Verdict};
use crate::env::{RewardTerms, RewardWeights};
use crate::math::{Real, Vec2};
use crate::world::GoalId;

/// Version of the log layout, written in every `/episode` start message.
pub const LOG_FORMAT: u32 = 1;

/// A 2D point or vector as `{"x": .., "y": ..}` (the shape Foxglove's plot paths expect).
#[derive(Clone, Copy, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct Xy {
    /// x, in m (or m/s).
    pub x: Real,
    /// y, in m (or m/s).
    pub y: Real,
}

impl From<Vec2> for Xy {
    fn from(v: Vec2) -> Self {
        Self { x: v.x, y: v.y }
    }
}

impl From<Xy> for Vec2 {
    fn from(v: Xy) -> Self {
        Vec2::new(v.x, v.y)
    }
}

/// Decimals of the positions (m) and velocities (m/s) in `/state` and `/episode`: 1e-5, ten
/// micrometres, far below anything the controller or a plot resolves; it nearly halves the bytes
/// (and the compression time) of the message written every step.
pub const KINEMATIC_DECIMALS: u32 = 5;

/// `v` rounded to [`KINEMATIC_DECIMALS`] decimals.
pub fn round_kinematic(v: Real) -> Real {
    let scale = 10f64.powi(KINEMATIC_DECIMALS as i32);
    (v * scale).round() / scale
}

fn kinematic<S: serde::Serializer>(v: &Real, s: S) -> Result<S::Ok, S::Error> {
    s.serialize_f64(round_kinematic(*v))
}

/// A body's position and velocity.
#[derive(Clone, Copy, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct BodyState {
    /// Position x, in m.
    #[serde(serialize_with = "kinematic")]
    pub x: Real,
    /// Position y, in m.
    #[serde(serialize_with = "kinematic")]
    pub y: Real,
    /// Velocity x, in m/s.
    #[serde(serialize_with = "kinematic")]
    pub vx: Real,
    /// Velocity y, in m/s.
    #[serde(serialize_with = "kinematic")]
    pub vy: Real,
}

impl BodyState {
    /// A body at `p` moving with `v`.
    pub fn new(p: Vec2, v: Vec2) -> Self {
        Self { x: p.x, y: p.y, vx: v.x, vy: v.y }
    }

    /// The position.
    pub fn position(&self) -> Vec2 {
        Vec2::new(self.x, self.y)
    }
}

/// A UAV's state in a `/state` message.
#[derive(Clone, Copy, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct AgentState {
    /// Position x, in m.
    #[serde(serialize_with = "kinematic")]
    pub x: Real,
    /// Position y, in m.
    #[serde(serialize_with = "kinematic")]
    pub y: Real,
    /// Velocity x, in m/s.
    #[serde(serialize_with = "kinematic")]
    pub vx: Real,
    /// Velocity y, in m/s.
    #[serde(serialize_with = "kinematic")]
    pub vy: Real,
    /// The goal (index into the goal grid) it flies to.
    pub goal: GoalId,
}

impl AgentState {
    /// A UAV at `p` moving with `v` towards `goal`.
    pub fn new(p: Vec2, v: Vec2, goal: GoalId) -> Self {
        Self { x: p.x, y: p.y, vx: v.x, vy: v.y, goal }
    }

    /// The position.
    pub fn position(&self) -> Vec2 {
        Vec2::new(self.x, self.y)
    }
}

/// An active target region.
#[derive(Clone, Copy, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct TargetState {
    /// The grid point it sits on.
    pub goal: GoalId,
    /// Position x, in m.
    pub x: Real,
    /// Position y, in m.
    pub y: Real,
    /// Its urgency kappa, in [0, 1] (exact).
    pub urgency: Real,
}

/// An obstacle disc.
#[derive(Clone, Copy, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct ObstacleRecord {
    /// Centre, in m.
    pub center: Xy,
    /// Radius, in m.
    pub radius: Real,
}

/// One step's reward: the five components (all >= 0) and the weighted total R.
#[derive(Clone, Copy, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct StepReward {
    /// Formation F.
    pub formation: Real,
    /// Navigation N.
    pub navigation: Real,
    /// Completion C.
    pub completion: Real,
    /// Enemy E.
    pub enemy: Real,
    /// Collision K.
    pub collision: Real,
    /// R, as the environment computed it.
    pub total: Real,
}

impl StepReward {
    /// The components as [`RewardTerms`].
    pub fn terms(&self) -> RewardTerms {
        RewardTerms {
            formation: self.formation,
            navigation: self.navigation,
            completion: self.completion,
            enemy: self.enemy,
            collision: self.collision,
        }
    }
}

/// What happened during one step, as counts.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Serialize, Deserialize)]
pub struct StepEvents {
    /// Targets completed (urgency reached 0).
    pub completed: usize,
    /// Active targets covered by at least one formation.
    pub covered: usize,
    /// Contacts started between a UAV and an obstacle, a wall or another UAV.
    pub collisions: usize,
    /// Contacts started between a UAV and the pursuer.
    pub pursuer_contacts: usize,
}

/// A `/state` message: the state after step `step`, and what that step earned.
#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct StateMessage {
    /// Steps taken (1 for the state after the first step).
    pub step: usize,
    /// Simulated time, in s.
    pub time: Real,
    /// Every UAV, by index.
    pub agents: Vec<AgentState>,
    /// The pursuer.
    pub pursuer: BodyState,
    /// The active targets, in slot order.
    pub targets: Vec<TargetState>,
    /// The step's reward.
    pub reward: StepReward,
    /// The step's events.
    pub events: StepEvents,
}

/// One message of a prompt sent to an LLM.
#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct PromptMessage {
    /// `system` or `user`.
    pub role: String,
    /// The text.
    pub content: String,
}

/// One LLM call an agent made in a decision round (stage 1 and stage 2 for RALLY; the central
/// CoNavGPT call is agent 0's).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct LlmCall {
    /// Which call: `init`, `cons`, `one-stage`, `ditto` or `central`.
    pub stage: Stage,
    /// Who answered: `rules`, `cache`, `network`, `replay` or `local`.
    pub source: Source,
    /// The messages sent (none for the `rules` and `replay` backends).
    pub prompts: Vec<PromptMessage>,
    /// The raw reply, if there was one.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub reply: Option<String>,
    /// Why there was none.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub error: Option<String>,
    /// How the reply read: `parsed`, `illegal` or `failed`.
    pub verdict: Verdict,
    /// Wall time of a call that went to the network, in ms (absent otherwise, so that offline
    /// logs stay byte-identical from run to run).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub latency_ms: Option<Real>,
    /// Prompt tokens.
    pub prompt_tokens: u32,
    /// Completion tokens.
    pub completion_tokens: u32,
    /// HTTP attempts (0 when no request was made).
    pub attempts: u32,
}

/// A `/decision` message: one agent's decision in one round.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct DecisionMessage {
    /// Decision round, from 0.
    pub round: usize,
    /// Steps taken before the decision.
    pub step: usize,
    /// Simulated time, in s.
    pub time: Real,
    /// The agent.
    pub agent: usize,
    /// Its role k_i.
    pub role: Role,
    /// The role its stage-1 answer proposed (k_GPT), `none` when it named none or the policy asks
    /// for none; absent in logs written before proposals existed.
    #[serde(with = "crate::decision::role_or_none", default)]
    pub proposed_role: Option<Role>,
    /// The goal it flew to before this round.
    pub previous_goal: GoalId,
    /// Its initial intent g'_i.
    pub intent: GoalId,
    /// Its final (consensus) goal g_i.
    pub goal: GoalId,
    /// Position of the final goal, in m.
    pub goal_point: Xy,
    /// The agents whose messages reached it (within `comm.hops`).
    pub neighbours: Vec<usize>,
    /// Stage-1 reply ("My priority is P, next target point is [x, y]").
    pub initial_text: String,
    /// Stage-2 reply ("I recommend going to target [x, y]"); empty for one-stage policies.
    pub consensus_text: String,
    /// The fallback rule that set the goal when the consensus answer was unusable: `none`,
    /// `own-intent`, `commander` or `leader`.
    #[serde(with = "crate::decision::fallback_or_none")]
    pub fallback: Option<Fallback>,
    /// The LLM calls behind this decision: prompts, raw replies, how they read, latency and
    /// tokens (empty for policies that ask no LLM).
    #[serde(default)]
    pub calls: Vec<LlmCall>,
}

/// The scene and parameters of an episode, in the `/episode` start message.
#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct EpisodeStart {
    /// [`LOG_FORMAT`] of the writer.
    pub format: u32,
    /// Episode seed.
    pub seed: u64,
    /// High-level policy name.
    pub policy: String,
    /// Hash of the resolved config (as `results.json` has it).
    pub config_hash: String,
    /// The resolved config.
    pub config: serde_json::Value,
    /// Number of UAVs.
    pub agents: usize,
    /// Step limit.
    pub steps: usize,
    /// Step length, in s.
    pub dt: Real,
    /// Steps between decisions.
    pub decision_interval: usize,
    /// Arena half width, in m.
    pub half_width: Real,
    /// UAV radius, in m.
    pub uav_radius: Real,
    /// Pursuer radius, in m.
    pub pursuer_radius: Real,
    /// Whether a pursuer takes part.
    pub pursuer_active: bool,
    /// Coverage radius of a target, in m.
    pub cover_radius: Real,
    /// Enemy radius (reward E and threat time), in m.
    pub enemy_radius: Real,
    /// Communication radius (neighbours, separation cap), in m.
    pub comm_radius: Real,
    /// Reward weights.
    pub weights: RewardWeights,
    /// The goal grid G.
    pub goal_points: Vec<Xy>,
    /// The obstacles.
    pub obstacles: Vec<ObstacleRecord>,
    /// UAVs before the first step.
    pub initial_agents: Vec<AgentState>,
    /// The pursuer before the first step.
    pub initial_pursuer: BodyState,
    /// Active targets before the first step.
    pub initial_targets: Vec<TargetState>,
}

/// The episode's totals, in the `/episode` end message.
#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct EpisodeEnd {
    /// Episode seed.
    pub seed: u64,
    /// Steps taken.
    pub steps: usize,
    /// Sum of R over the episode.
    pub reward: Real,
    /// Sums of the components.
    pub terms: RewardTerms,
    /// Decision rounds.
    pub decisions: usize,
    /// Decisions whose final goal differed from the initial intent.
    pub goal_changes: usize,
    /// The environment's episode statistics (`EpisodeInfo`), as JSON so that logs stay readable
    /// when statistics are added.
    pub info: serde_json::Value,
}

/// An `/episode` message.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(tag = "phase", rename_all = "lowercase")]
pub enum EpisodeMessage {
    /// Written first.
    Start(Box<EpisodeStart>),
    /// Written last, when the episode finished.
    End(Box<EpisodeEnd>),
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn floats_survive_a_json_round_trip_bit_for_bit() {
        // serde_json's default parser may be one ulp off; the log relies on `float_roundtrip`.
        let values = [0.1 + 0.2, -1234.567890123456, 1e-300, 2.0f64.sqrt(), -0.0, 7.0e22];
        for v in values {
            let text = serde_json::to_string(&v).unwrap();
            let back: f64 = serde_json::from_str(&text).unwrap();
            assert_eq!(back.to_bits(), v.to_bits(), "{text}");
        }
    }

    #[test]
    fn episode_messages_are_tagged_by_phase() {
        let end = EpisodeMessage::End(Box::new(EpisodeEnd { seed: 4, ..EpisodeEnd::default() }));
        let v = serde_json::to_value(&end).unwrap();
        assert_eq!(v["phase"], "end");
        assert_eq!(v["seed"], 4);
        let back: EpisodeMessage = serde_json::from_value(v).unwrap();
        assert_eq!(back, end);
    }
}
