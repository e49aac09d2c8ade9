//! [`Recorder`]: one episode's messages, built once by the [`EpisodeEncoder`] and sent to an
//! MCAP file, a live feed, or both. The runner calls it from its episode observer.
//!
//! The observer's callbacks cannot fail, so the first error is kept, the file is left alone
//! from then on, and [`Recorder::finish`] reports it.
//!
//! A `/scene` update that falls on a decision step is sent after the decisions, so it already
//! shows the new roles and goals. The `/decision` messages of a round wait for the round's LLM
//! calls ([`Recorder::llm_calls`]), which come right after the decisions, and go out with them
//! (or, if none come, before the next step's state).

use std::path::PathBuf;

use crate::env::{StepOutcome, SwarmEnv};
use crate::math::Real;

use super::config::RecordConfig;
use super::encode::{AgentDecision, EpisodeEncoder, EpisodeMeta, EpisodeTotals, sim_nanos};
use super::error::RecordError;
use super::live::LiveFeed;
use super::messages::{DecisionMessage, LlmCall};
use super::schemas::Topic;
use super::writer::{Finisher, McapSink};

/// Records one episode.
#[derive(Debug)]
pub struct Recorder {
    enc: EpisodeEncoder,
    out: Outputs,
    pending_scene: bool,
    pending_decisions: Vec<DecisionMessage>,
    decision_time: u64,
    dt: Real,
}

#[derive(Debug)]
struct Outputs {
    file: Option<McapSink>,
    live: Option<LiveFeed>,
    error: Option<RecordError>,
}

impl Outputs {
    fn emit(&mut self, topic: Topic, log_time: u64, data: Result<&[u8], RecordError>) {
        let data = match data {
            Ok(d) => d,
            Err(e) => return self.fail(e),
        };
        if let Some(live) = &mut self.live {
            live.publish(topic, log_time, data);
        }
        if self.error.is_none()
            && let Some(file) = &mut self.file
            && let Err(e) = file.write(topic, log_time, data)
        {
            self.fail(e);
        }
    }

    fn fail(&mut self, e: RecordError) {
        if self.error.is_none() {
            self.error = Some(e);
        }
    }
}

impl Recorder {
    /// A recorder writing to `file` and/or `live`.
    pub fn new(cfg: RecordConfig, file: Option<McapSink>, live: Option<LiveFeed>) -> Self {
        Self {
            enc: EpisodeEncoder::new(cfg),
            out: Outputs { file, live, error: None },
            pending_scene: false,
            pending_decisions: Vec::new(),
            decision_time: 0,
            dt: 0.0,
        }
    }

    /// The first error so far, if any.
    pub fn error(&self) -> Option<&RecordError> {
        self.out.error.as_ref()
    }

    /// After the environment is reset: the `/episode` start message and the first scene.
    pub fn start(&mut self, env: &SwarmEnv, meta: &EpisodeMeta) {
        self.dt = env.config().episode.dt;
        self.out.emit(Topic::Episode, 0, self.enc.start(env, meta));
        self.scene_or_defer(env);
    }

    /// A decision round, before its goals take effect.
    pub fn decisions(&mut self, env: &SwarmEnv, decisions: &[AgentDecision<'_>]) {
        self.flush_decisions();
        let t = sim_nanos(env.step_index(), self.dt);
        self.decision_time = t;
        self.pending_decisions =
            decisions.iter().enumerate().map(|(i, d)| self.enc.decision(env, i, d)).collect();
        self.enc.end_round();
        if self.pending_scene {
            self.pending_scene = false;
            self.out.emit(Topic::Scene, t, self.enc.scene(env));
        }
    }

    /// The LLM calls of the round just decided, as `(agent, call)`; writes the round's
    /// `/decision` messages with them.
    pub fn llm_calls(&mut self, calls: Vec<(usize, LlmCall)>) {
        for (agent, call) in calls {
            if let Some(d) = self.pending_decisions.get_mut(agent) {
                d.calls.push(call);
            }
        }
        self.flush_decisions();
    }

    fn flush_decisions(&mut self) {
        let t = self.decision_time;
        for d in std::mem::take(&mut self.pending_decisions) {
            self.out.emit(Topic::Decision, t, self.enc.encode_decision(&d));
        }
    }

    /// After every step.
    pub fn step(&mut self, env: &SwarmEnv, out: &StepOutcome) {
        self.flush_decisions();
        let t = sim_nanos(env.step_index(), self.dt);
        self.out.emit(Topic::State, t, self.enc.state(env, out));
        self.scene_or_defer(env);
    }

    fn scene_or_defer(&mut self, env: &SwarmEnv) {
        if !self.enc.scene_due(env) {
            return;
        }
        if env.decision_due() {
            self.pending_scene = true;
        } else {
            let t = sim_nanos(env.step_index(), self.dt);
            self.out.emit(Topic::Scene, t, self.enc.scene(env));
        }
    }

    /// After a step of a `rally sitl` run: the `/sitl/link` message, `link` as JSON.
    pub fn link<T: serde::Serialize>(&mut self, env: &SwarmEnv, link: &T) {
        let t = sim_nanos(env.step_index(), self.dt);
        match serde_json::to_vec(link) {
            Ok(data) => self.out.emit(Topic::Link, t, Ok(&data)),
            Err(e) => self.out.emit(Topic::Link, t, Err(RecordError::Json(e))),
        }
    }

    /// After the last step: the `/episode` end message with the totals.
    pub fn end(&mut self, env: &SwarmEnv, totals: &EpisodeTotals) {
        self.flush_decisions();
        let t = sim_nanos(env.step_index(), self.dt);
        self.out.emit(Topic::Episode, t, self.enc.end(totals));
    }

    /// Finishes the file (summary, fsync, rename from `.partial`) and returns its path, or the
    /// first error of the episode. With a `finisher`, the fsync and rename happen on its thread.
    /// Without a file, returns `None`.
    pub fn finish(self, finisher: Option<&Finisher>) -> Result<Option<PathBuf>, RecordError> {
        if let Some(e) = self.out.error {
            // The writer's own drop still closes the `.partial` file as well as it can.
            return Err(e);
        }
        let Some(file) = self.out.file else { return Ok(None) };
        let closed = file.close()?;
        match finisher {
            Some(f) => f.submit(closed).map(Some),
            None => closed.commit().map(Some),
        }
    }
}
