//! [`GymEnv`]: the DS-CEFC task one step at a time for learners outside rally (the core of the
//! Python binding in `python/`): built from the same resolved [`Config`] as every command, reset
//! by seed, stepped at the high level (a goal of G per UAV each decision window, the formation
//! controller, safety filter and dynamics inside, the paper's pi_H setting) or at the low level
//! (an acceleration per UAV per step, MPE-like).
//!
//! Observations are the o_i features of the goal networks ([`FeatureSpec`] with goal actions:
//! own state, pursuer, active targets, rays, neighbour count, one-hot own goal, the share of
//! the agents in reach flying to each goal); the global state is the critics' s. Rewards follow
//! `reward.episode_return`: at the high level a window's reward is what the window adds to the
//! episode return (its mean step reward by default), so the rewards of an episode add up to
//! `rally eval`'s return for the same seed and goals (bit for bit with the default window
//! means; [`GymEnv::episode_return`] is always the same bits).

use crate::config::Config;
use crate::env::{EnvConfig, EpisodeReturn, Observation, PursuerPolicy, RewardTerms, SwarmEnv};
use crate::math::{Real, Vec2};
use crate::policy::{
    ActionKind, FeatureScale, FeatureSpec, HighLevelPolicy, PolicyFactory, PursuerFactory, QNetConfig,
    run_scale, run_spec,
};
use crate::world::GoalId;

use super::episode::decide_round;
use super::policies::policy_factory;
use super::setup::pursuer_factory;

/// What one action of the learner stands for.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Level {
    /// A goal of G per UAV, once per decision window (`episode.decision_interval` steps).
    High,
    /// An acceleration per UAV (m/s^2, world frame), every step.
    Low,
}

impl std::str::FromStr for Level {
    type Err = String;
    fn from_str(s: &str) -> Result<Self, String> {
        match s {
            "high" => Ok(Self::High),
            "low" => Ok(Self::Low),
            other => Err(format!("level {other:?} is not one of \"high\", \"low\"")),
        }
    }
}

/// A learner's action that the environment cannot take; names the agent.
#[derive(Clone, Debug, PartialEq, thiserror::Error)]
pub enum ActionError {
    /// Not one action per UAV.
    #[error("expected {expected} actions (one per UAV), got {got}")]
    Count {
        /// UAVs.
        expected: usize,
        /// Actions given.
        got: usize,
    },
    /// A goal index outside G.
    #[error("agent {agent}: goal {goal} is outside 0..{goals}")]
    Goal {
        /// The agent.
        agent: usize,
        /// Its action.
        goal: i64,
        /// |G|.
        goals: usize,
    },
    /// A non-finite acceleration.
    #[error("agent {agent}: acceleration ({x}, {y}) is not finite")]
    Accel {
        /// The agent.
        agent: usize,
        /// Its x component.
        x: Real,
        /// Its y component.
        y: Real,
    },
    /// A step after the episode's last.
    #[error("the episode is over: call reset")]
    Done,
}

/// What one learner step (a window, or a step at the low level) gave.
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct GymStep {
    /// The team reward: what this step adds to the episode return.
    pub reward: Real,
    /// Its components, each times its weight and the sign it has in R (+ completion, - the rest)
    /// and scaled as the reward is; they add up to `reward` up to rounding.
    pub parts: RewardTerms,
    /// Simulation steps taken.
    pub steps: usize,
    /// Targets completed.
    pub completed: usize,
    /// The episode reached its step limit (a time limit: a truncation, not a termination).
    pub done: bool,
}

/// One environment for a step-by-step learner.
pub struct GymEnv {
    cfg: EnvConfig,
    level: Level,
    env: SwarmEnv,
    pursuers: PursuerFactory,
    pursuer: Box<dyn PursuerPolicy>,
    policies: PolicyFactory,
    baseline: Box<dyn HighLevelPolicy>,
    spec: FeatureSpec,
    scale: FeatureScale,
    state: Vec<f32>,
    seen: Vec<Observation>,
    heard: Vec<GoalId>,
    features: Vec<f32>,
    accel: Vec<Vec2>,
    reward: Real,
}

impl GymEnv {
    /// The environment of `cfg` at `level`, reset to episode `cfg.seed` (the first one
    /// `rally eval` runs). Fails as the commands do when the pursuer checkpoint or a network cannot load.
    pub fn new(cfg: &Config, level: Level) -> anyhow::Result<Self> {
        let env_cfg = cfg.env();
        let policies = policy_factory(cfg)?;
        let pursuers = pursuer_factory(cfg)?;
        // The goal networks' layout with the heard goals and without the agent id.
        let net = QNetConfig { agent_id: false, messages: true, ..QNetConfig::default() };
        let spec = run_spec(ActionKind::Goals, &env_cfg, 0, &net);
        let seed = cfg.seed;
        let mut me = Self {
            scale: run_scale(&env_cfg),
            env: SwarmEnv::new(env_cfg.clone(), seed),
            cfg: env_cfg,
            level,
            pursuer: pursuers.make(),
            baseline: policies.make(),
            pursuers,
            policies,
            spec,
            state: Vec::new(),
            seen: Vec::new(),
            heard: Vec::new(),
            features: Vec::new(),
            accel: Vec::new(),
            reward: 0.0,
        };
        me.reset(seed);
        Ok(me)
    }

    /// Starts episode `seed`: the scene `rally eval` runs for that seed, a fresh pursuer and
    /// baseline policy.
    pub fn reset(&mut self, seed: u64) {
        self.env.reset(seed);
        self.pursuer = self.pursuers.make();
        self.pursuer.reset(seed);
        self.baseline = self.policies.make();
        self.baseline.reset(seed);
        self.reward = 0.0;
    }

    /// The level.
    pub fn level(&self) -> Level {
        self.level
    }

    /// The simulation underneath.
    pub fn env(&self) -> &SwarmEnv {
        &self.env
    }

    /// The environment's config.
    pub fn config(&self) -> &EnvConfig {
        &self.cfg
    }

    /// UAVs n.
    pub fn num_agents(&self) -> usize {
        self.env.num_agents()
    }

    /// Goal points |G| (the high level's action count).
    pub fn num_goals(&self) -> usize {
        self.spec.goals
    }

    /// The feature layout of one observation.
    pub fn spec(&self) -> &FeatureSpec {
        &self.spec
    }

    /// Width of one agent's observation.
    pub fn obs_dim(&self) -> usize {
        self.spec.dim()
    }

    /// Width of the global state.
    pub fn state_dim(&self) -> usize {
        self.env.state_dim()
    }

    /// Learner steps in a full episode: decision windows (high) or simulation steps (low).
    pub fn max_steps(&self) -> usize {
        let steps = self.cfg.episode.steps;
        match self.level {
            Level::High => steps.div_ceil(self.cfg.episode.decision_interval.max(1)),
            Level::Low => steps,
        }
    }

    /// Largest acceleration a UAV takes, in m/s^2 (the low level's action bound).
    pub fn max_accel(&self) -> Real {
        self.cfg.world.uav.max_accel
    }

    /// The episode return so far, as `rally eval` adds it up.
    pub fn episode_return(&self) -> Real {
        self.reward
    }

    /// True once the episode reached its step limit.
    pub fn done(&self) -> bool {
        self.env.done()
    }

    /// Every agent's observation, agent after agent (`num_agents x obs_dim` values), in buffers
    /// kept between calls.
    pub fn observe(&mut self) -> &[f32] {
        let n = self.num_agents();
        self.seen.resize_with(n, Observation::default);
        for (i, o) in self.seen.iter_mut().enumerate() {
            self.env.observe_into(i, o);
        }
        self.features.clear();
        let hops = self.cfg.world.comm.hops;
        for (i, o) in self.seen.iter().enumerate() {
            self.heard.clear();
            self.heard.extend(self.env.reachable(i, hops).iter().map(|&j| self.seen[j].goal));
            self.spec.encode(o, &self.scale, o.goal, &self.heard, &mut self.features);
        }
        &self.features
    }

    /// Writes the global state s.
    pub fn state(&mut self, out: &mut Vec<f32>) {
        self.env.state_vector(&mut self.state);
        out.clear();
        out.extend_from_slice(&self.state);
    }

    /// The goals the configured policy (`policy.kind`, the rules baseline by default) picks now,
    /// from the agents' messages as in `rally eval`. Asking once per window and stepping with
    /// the answer gives the episode `rally eval` runs for the same seed.
    pub fn baseline_goals(&mut self) -> Vec<GoalId> {
        let decisions = decide_round(&self.env, self.baseline.as_mut(), &mut self.state);
        self.env.goals().iter().enumerate().map(|(i, &g)| decisions.get(i).map_or(g, |d| d.goal)).collect()
    }

    /// Checks high-level actions without taking them: one goal of G per UAV.
    pub fn check_goals(&self, goals: &[i64]) -> Result<(), ActionError> {
        let (n, g) = (self.num_agents(), self.num_goals());
        if goals.len() != n {
            return Err(ActionError::Count { expected: n, got: goals.len() });
        }
        match goals.iter().position(|&k| !(0..g as i64).contains(&k)) {
            Some(agent) => Err(ActionError::Goal { agent, goal: goals[agent], goals: g }),
            None => Ok(()),
        }
    }

    /// Checks low-level actions without taking them: one finite acceleration per UAV.
    pub fn check_accel(&self, accel: &[[Real; 2]]) -> Result<(), ActionError> {
        let n = self.num_agents();
        if accel.len() != n {
            return Err(ActionError::Count { expected: n, got: accel.len() });
        }
        match accel.iter().position(|a| !(a[0].is_finite() && a[1].is_finite())) {
            Some(agent) => Err(ActionError::Accel { agent, x: accel[agent][0], y: accel[agent][1] }),
            None => Ok(()),
        }
    }

    /// High level: flies `goals` (one index of G per UAV) for a decision window.
    pub fn step_goals(&mut self, goals: &[i64]) -> Result<GymStep, ActionError> {
        if self.env.done() {
            return Err(ActionError::Done);
        }
        self.check_goals(goals)?;
        let picked: Vec<GoalId> = goals.iter().map(|&g| g as GoalId).collect();
        self.env.set_goals(&picked);
        let step_sum = self.cfg.reward.episode_return == EpisodeReturn::StepSum;
        let mut sum = 0.0;
        let mut terms = RewardTerms::default();
        let mut out = GymStep::default();
        loop {
            let s = self.env.step(self.pursuer.as_mut());
            sum += s.reward;
            if step_sum {
                // Added step by step, as `rally eval` does, so the return is the same bits.
                self.reward += s.reward;
            }
            terms.add(&s.terms);
            out.steps += 1;
            out.completed += s.completed;
            if self.env.done() || self.env.decision_due() {
                break;
            }
        }
        // As ReturnAccumulator adds a window up: its mean, or its sum.
        let scale = match self.cfg.reward.episode_return {
            EpisodeReturn::WindowMean => 1.0 / out.steps as Real,
            EpisodeReturn::StepSum => 1.0,
        };
        out.reward = if step_sum { sum } else { sum * scale };
        out.parts = self.signed(&terms.scaled(scale));
        out.done = self.env.done();
        if !step_sum {
            self.reward += out.reward;
        }
        Ok(out)
    }

    /// Low level: one simulation step with `accel[i]` = (x, y) in m/s^2 for UAV i. The reward is
    /// the step's share of the episode return (its reward over the window length when the
    /// return adds window means), so an episode's rewards add up to the return.
    pub fn step_accel(&mut self, accel: &[[Real; 2]]) -> Result<GymStep, ActionError> {
        if self.env.done() {
            return Err(ActionError::Done);
        }
        self.check_accel(accel)?;
        self.accel.clear();
        self.accel.extend(accel.iter().map(|&[x, y]| Vec2::new(x, y)));
        let s = self.env.step_commanded(self.pursuer.as_mut(), &self.accel);
        let scale = match self.cfg.reward.episode_return {
            EpisodeReturn::WindowMean => 1.0 / self.cfg.episode.decision_interval.max(1) as Real,
            EpisodeReturn::StepSum => 1.0,
        };
        let reward = s.reward * scale;
        self.reward += reward;
        Ok(GymStep {
            reward,
            parts: self.signed(&s.terms.scaled(scale)),
            steps: 1,
            completed: s.completed,
            done: s.done,
        })
    }

    /// The arena now as an RGB image of `size` (width, height; width x height x 3 bytes, rows
    /// top to bottom), drawn by `rally replay`'s renderer (UAVs uncoloured by role: a learner's
    /// agents have none).
    pub fn render(&self, size: (u32, u32)) -> Result<Vec<u8>, crate::record::RecordError> {
        crate::record::render_env(&self.env, &vec![None; self.num_agents()], self.reward, size)
    }

    /// `terms` weighted and signed as they enter R.
    fn signed(&self, terms: &RewardTerms) -> RewardTerms {
        let w = terms.weighted(&self.cfg.reward.weights);
        RewardTerms {
            formation: -w.formation,
            navigation: -w.navigation,
            completion: w.completion,
            enemy: -w.enemy,
            collision: -w.collision,
        }
    }
}
