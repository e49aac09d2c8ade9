//! [`EpisodeEncoder`]: turns what an episode observer sees (the environment after a step, a
//! round of decisions, the totals) into the bytes of the log's messages, the same bytes for the
//! MCAP file and for the live view.
//!
//! Buffers are kept between calls, so a step costs one JSON serialisation and, when due, one
//! protobuf encoding, without allocating on the hot path beyond the scene's entity list.

use foxglove::Encode;
use foxglove::messages::SceneUpdate;

use crate::decision::{Fallback, Role};
use crate::env::{EpisodeInfo, RewardTerms, StepOutcome, SwarmEnv};
use crate::math::Real;
use crate::world::{GoalId, PursuerKind};

use super::config::RecordConfig;
use super::error::RecordError;
use super::messages::{
    AgentState, BodyState, DecisionMessage, EpisodeEnd, EpisodeMessage, EpisodeStart, LOG_FORMAT,
    ObstacleRecord, StateMessage, StepEvents, StepReward, TargetState, Xy,
};
use super::scene::{dynamic_entities, static_entities};
use super::state_json::write_state;

/// What the runner knows about an episode that the environment does not.
#[derive(Clone, Debug, Default, PartialEq)]
pub struct EpisodeMeta {
    /// Episode seed.
    pub seed: u64,
    /// High-level policy name.
    pub policy: String,
    /// Hash of the resolved config.
    pub config_hash: String,
    /// The resolved config, as JSON.
    pub config: serde_json::Value,
}

/// One agent's decision, as plain fields (the policy types sit beside this module, not below).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct AgentDecision<'a> {
    /// Role k_i.
    pub role: Role,
    /// The role the stage-1 answer proposed.
    pub proposed_role: Option<Role>,
    /// Initial intent g'_i.
    pub intent: GoalId,
    /// Final goal g_i.
    pub goal: GoalId,
    /// Stage-1 reply.
    pub initial_text: &'a str,
    /// Stage-2 reply.
    pub consensus_text: &'a str,
    /// The fallback rule used, if any.
    pub fallback: Option<Fallback>,
}

/// An episode's totals, as the runner summed them.
#[derive(Clone, Debug, Default, PartialEq)]
pub struct EpisodeTotals {
    /// Episode seed.
    pub seed: u64,
    /// Sum of R.
    pub reward: Real,
    /// Sums of the components.
    pub terms: RewardTerms,
    /// The environment's statistics.
    pub info: EpisodeInfo,
    /// Decision rounds.
    pub decisions: usize,
    /// Final goals that differed from the initial intent.
    pub goal_changes: usize,
}

/// Simulated time of step `step`, in ns (the log time of every message of that step).
pub fn sim_nanos(step: usize, dt: Real) -> u64 {
    (step as f64 * dt * 1e9).round().max(0.0) as u64
}

/// Builds the messages of one episode.
#[derive(Debug)]
pub struct EpisodeEncoder {
    cfg: RecordConfig,
    roles: Vec<Option<Role>>,
    goals: Vec<GoalId>,
    round: usize,
    last: EpisodeInfo,
    state: StateMessage,
    json: Vec<u8>,
    proto: Vec<u8>,
    static_proto: Vec<u8>,
}

impl EpisodeEncoder {
    /// An encoder with the given settings.
    pub fn new(cfg: RecordConfig) -> Self {
        Self {
            cfg,
            roles: Vec::new(),
            goals: Vec::new(),
            round: 0,
            last: EpisodeInfo::default(),
            state: StateMessage::default(),
            json: Vec::with_capacity(4096),
            proto: Vec::with_capacity(8192),
            static_proto: Vec::new(),
        }
    }

    /// The settings.
    pub fn config(&self) -> &RecordConfig {
        &self.cfg
    }

    /// Every agent's role since the last decision round (`None` before the first).
    pub fn roles(&self) -> &[Option<Role>] {
        &self.roles
    }

    /// The `/episode` start message of `env` freshly reset; resets the encoder.
    pub fn start(&mut self, env: &SwarmEnv, meta: &EpisodeMeta) -> Result<&[u8], RecordError> {
        let cfg = env.config();
        let w = env.world();
        self.roles = vec![None; env.num_agents()];
        self.goals = env.goals().to_vec();
        self.round = 0;
        self.static_proto.clear();
        let fixed = SceneUpdate {
            deletions: Vec::new(),
            entities: static_entities(env, sim_nanos(env.step_index(), cfg.episode.dt)),
        };
        fixed.encode(&mut self.static_proto).map_err(|e| RecordError::Protobuf(e.to_string()))?;
        self.last = env.info().clone();
        let start = EpisodeStart {
            format: LOG_FORMAT,
            seed: meta.seed,
            policy: meta.policy.clone(),
            config_hash: meta.config_hash.clone(),
            config: meta.config.clone(),
            agents: env.num_agents(),
            steps: cfg.episode.steps,
            dt: cfg.episode.dt,
            decision_interval: cfg.episode.decision_interval,
            half_width: cfg.world.arena.half_width,
            uav_radius: cfg.world.uav.radius,
            pursuer_radius: cfg.world.pursuer.radius,
            pursuer_active: cfg.world.pursuer.kind != PursuerKind::None,
            cover_radius: cfg.world.targets.cover_radius,
            enemy_radius: cfg.reward.enemy_radius,
            comm_radius: cfg.world.comm.radius,
            weights: cfg.reward.weights.clone(),
            goal_points: env.goal_points().iter().map(|&p| p.into()).collect(),
            obstacles: w
                .obstacles()
                .iter()
                .map(|o| ObstacleRecord { center: o.center.into(), radius: o.radius })
                .collect(),
            initial_agents: agents(env).collect(),
            initial_pursuer: pursuer(env),
            initial_targets: targets(env).collect(),
        };
        self.json.clear();
        serde_json::to_writer(&mut self.json, &EpisodeMessage::Start(Box::new(start)))?;
        Ok(&self.json)
    }

    /// The `/decision` message of agent `agent` in the round about to take effect, taken before
    /// the environment applies the new goals (so `env.goals()` are the previous ones), without
    /// its LLM calls yet. Call [`EpisodeEncoder::end_round`] after the last agent of a round.
    pub fn decision(&mut self, env: &SwarmEnv, agent: usize, d: &AgentDecision<'_>) -> DecisionMessage {
        let step = env.step_index();
        let msg = DecisionMessage {
            round: self.round,
            step,
            time: step as Real * env.config().episode.dt,
            agent,
            role: d.role,
            proposed_role: d.proposed_role,
            previous_goal: env.goals().get(agent).copied().unwrap_or(d.goal),
            intent: d.intent,
            goal: d.goal,
            goal_point: env.goal_points().get(d.goal).map_or(Xy::default(), |&p| p.into()),
            neighbours: env.reachable(agent, env.config().world.comm.hops),
            initial_text: d.initial_text.to_string(),
            consensus_text: d.consensus_text.to_string(),
            fallback: d.fallback,
            calls: Vec::new(),
        };
        if let Some(r) = self.roles.get_mut(agent) {
            *r = Some(d.role);
        }
        // As the environment will: a goal outside G keeps the previous one.
        if let Some(g) = self.goals.get_mut(agent)
            && d.goal < env.goal_points().len()
        {
            *g = d.goal;
        }
        msg
    }

    /// The JSON of a `/decision` message.
    pub fn encode_decision(&mut self, msg: &DecisionMessage) -> Result<&[u8], RecordError> {
        self.json.clear();
        serde_json::to_writer(&mut self.json, msg)?;
        Ok(&self.json)
    }

    /// Closes a decision round.
    pub fn end_round(&mut self) {
        self.round += 1;
    }

    /// Decision rounds closed so far.
    pub fn rounds(&self) -> usize {
        self.round
    }

    /// The `/state` message after a step that returned `out`.
    pub fn state(&mut self, env: &SwarmEnv, out: &StepOutcome) -> Result<&[u8], RecordError> {
        let info = env.info();
        let events = StepEvents {
            completed: out.completed,
            covered: info.coverage_steps.saturating_sub(self.last.coverage_steps),
            collisions: info.collisions.saturating_sub(self.last.collisions),
            pursuer_contacts: info.pursuer_contacts.saturating_sub(self.last.pursuer_contacts),
        };
        self.last.clone_from(info);
        self.goals.clear();
        self.goals.extend_from_slice(env.goals());
        let s = &mut self.state;
        s.step = env.step_index();
        s.time = s.step as Real * env.config().episode.dt;
        s.agents.clear();
        s.agents.extend(agents(env));
        s.pursuer = pursuer(env);
        s.targets.clear();
        s.targets.extend(targets(env));
        let t = &out.terms;
        s.reward = StepReward {
            formation: t.formation,
            navigation: t.navigation,
            completion: t.completion,
            enemy: t.enemy,
            collision: t.collision,
            total: out.reward,
        };
        s.events = events;
        self.json.clear();
        write_state(&mut self.json, s);
        Ok(&self.json)
    }

    /// Whether a `/scene` update is due at the current step.
    pub fn scene_due(&self, env: &SwarmEnv) -> bool {
        self.cfg.scene_due(env.step_index(), env.config().episode.steps)
    }

    /// The `/scene` update of the current state (protobuf): the static entities' bytes, kept
    /// since [`EpisodeEncoder::start`], then the moving ones.
    pub fn scene(&mut self, env: &SwarmEnv) -> Result<&[u8], RecordError> {
        let nanos = sim_nanos(env.step_index(), env.config().episode.dt);
        let update = SceneUpdate {
            deletions: Vec::new(),
            entities: dynamic_entities(env, &self.roles, &self.goals, nanos),
        };
        self.proto.clear();
        self.proto.extend_from_slice(&self.static_proto);
        update.encode(&mut self.proto).map_err(|e| RecordError::Protobuf(e.to_string()))?;
        Ok(&self.proto)
    }

    /// The `/episode` end message.
    pub fn end(&mut self, totals: &EpisodeTotals) -> Result<&[u8], RecordError> {
        let end = EpisodeEnd {
            seed: totals.seed,
            steps: totals.info.steps,
            reward: totals.reward,
            terms: totals.terms,
            decisions: totals.decisions,
            goal_changes: totals.goal_changes,
            info: serde_json::to_value(&totals.info)?,
        };
        self.json.clear();
        serde_json::to_writer(&mut self.json, &EpisodeMessage::End(Box::new(end)))?;
        Ok(&self.json)
    }
}

fn agents(env: &SwarmEnv) -> impl Iterator<Item = AgentState> + '_ {
    let w = env.world();
    w.positions()
        .iter()
        .zip(w.velocities())
        .zip(env.goals())
        .map(|((&p, &v), &goal)| AgentState::new(p, v, goal))
}

fn pursuer(env: &SwarmEnv) -> BodyState {
    let w = env.world();
    BodyState::new(w.pursuer_position(), w.pursuer_velocity())
}

fn targets(env: &SwarmEnv) -> impl Iterator<Item = TargetState> + '_ {
    env.world().targets().active().iter().map(|t| TargetState {
        goal: t.goal,
        x: t.position.x,
        y: t.position.y,
        urgency: t.urgency,
    })
}
