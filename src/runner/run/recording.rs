//! Recording episodes as they run: [`RecordingObserver`], the [`EpisodeObserver`] that hands the
//! environment, every decision round and the result to a [`Recorder`] (an MCAP file per episode,
//! the live view, or both), and the names and metadata of episode logs.
//!
//! Any subcommand that runs episodes records through this observer, so every log has the same
//! layout whatever produced it.

use std::path::{Path, PathBuf};

use anyhow::Context;

use crate::config::Config;
use crate::decision::Source;
use crate::env::{StepOutcome, SwarmEnv};
use crate::llm::CallTrace;
use crate::policy::Decision;
use crate::record::{AgentDecision, EpisodeMeta, EpisodeTotals, Finisher, LlmCall, PromptMessage, Recorder};

use super::episode::{EpisodeObserver, EpisodeResult};

/// The log of episode `k` (seed `seed`) in `dir`: `episode-0003-seed-3.mcap`.
pub fn episode_log_path(dir: &Path, k: usize, seed: u64) -> PathBuf {
    dir.join(format!("episode-{k:04}-seed-{seed}.mcap"))
}

/// What a log records about the run: the seed, the policy, the config hash (as `results.json`
/// has it) and the resolved config, with `eval.jobs` cleared as in the hash, so the log of an
/// episode does not depend on the thread count.
pub fn episode_meta(cfg: &Config, seed: u64) -> EpisodeMeta {
    let mut logged = cfg.clone();
    logged.eval.jobs = 0;
    EpisodeMeta {
        seed,
        policy: cfg.policy.kind.name().to_string(),
        config_hash: cfg.results_hash(),
        // A `Config` always serialises (it is plain data); Null only if that ever changed.
        config: serde_json::to_value(&logged).unwrap_or(serde_json::Value::Null),
    }
}

/// A call as the log holds it; the latency only for calls that went to the network, the one
/// place a log may differ from run to run.
pub fn llm_call(c: &CallTrace) -> LlmCall {
    LlmCall {
        stage: c.stage,
        source: c.source,
        prompts: c
            .messages
            .iter()
            .map(|m| PromptMessage { role: m.role.to_string(), content: m.content.clone() })
            .collect(),
        reply: c.reply.clone(),
        error: c.error.clone(),
        verdict: c.verdict,
        latency_ms: (c.source == Source::Network).then_some(c.latency_ms),
        prompt_tokens: c.prompt_tokens,
        completion_tokens: c.completion_tokens,
        attempts: c.attempts,
    }
}

/// Feeds one episode to a [`Recorder`].
#[derive(Debug)]
pub struct RecordingObserver {
    recorder: Recorder,
    meta: EpisodeMeta,
}

impl RecordingObserver {
    /// Records with `recorder`; `meta` goes into the `/episode` start message.
    pub fn new(recorder: Recorder, meta: EpisodeMeta) -> Self {
        Self { recorder, meta }
    }

    /// A `/sitl/link` message (the MAVLink figures of a `rally sitl` step).
    pub fn link<T: serde::Serialize>(&mut self, env: &SwarmEnv, link: &T) {
        self.recorder.link(env, link);
    }

    /// Finishes the log (renaming it from `.partial`, on `finisher`'s thread if given) and
    /// returns its path, if it had a file.
    pub fn finish(self, finisher: Option<&Finisher>) -> anyhow::Result<Option<PathBuf>> {
        let seed = self.meta.seed;
        self.recorder.finish(finisher).with_context(|| format!("cannot record episode seed {seed}"))
    }
}

impl EpisodeObserver for RecordingObserver {
    fn on_start(&mut self, env: &SwarmEnv) {
        self.recorder.start(env, &self.meta);
    }

    fn on_decision(&mut self, env: &SwarmEnv, decisions: &[Decision]) {
        let plain: Vec<AgentDecision<'_>> = decisions
            .iter()
            .map(|d| AgentDecision {
                role: d.role,
                proposed_role: d.proposed_role,
                intent: d.intent,
                goal: d.goal,
                initial_text: &d.initial_text,
                consensus_text: &d.consensus_text,
                fallback: d.fallback,
            })
            .collect();
        self.recorder.decisions(env, &plain);
    }

    fn on_llm_calls(&mut self, _env: &SwarmEnv, calls: &[CallTrace]) {
        self.recorder.llm_calls(calls.iter().map(|c| (c.agent, llm_call(c))).collect());
    }

    fn on_step(&mut self, env: &SwarmEnv, outcome: &StepOutcome) {
        self.recorder.step(env, outcome);
    }

    fn on_finish(&mut self, env: &SwarmEnv, result: &EpisodeResult) {
        let totals = EpisodeTotals {
            seed: result.seed,
            reward: result.reward,
            terms: result.terms,
            info: result.info.clone(),
            decisions: result.decisions,
            goal_changes: result.goal_changes,
        };
        self.recorder.end(env, &totals);
    }
}
