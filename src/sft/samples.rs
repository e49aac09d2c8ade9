//! The candidate samples of an episode log: one per recorded LLM call that had prompts (stage 1,
//! stage 2, one-stage and DITTO calls; CoNavGPT's central call assigns every agent at once and
//! is left out), with the teacher's reply, the goal it names, the agent's role, the reward that
//! followed and its Check score.
//!
//! The sample's turns are the call's own messages: system = X_task + M_CoT (the first `system`
//! message), human = Y(o_i) (the last `user` message, so few-shot examples shown to the teacher
//! are left out), gpt = the raw reply (or its answer sentence alone, `sft.target`).

use serde::Serialize;

use crate::decision::{Role, Source, Stage};
use crate::llm::{Reading, read_intent, read_recommendation};
use crate::math::{Real, Vec2};
use crate::record::{DecisionMessage, EpisodeLog, LlmCall, Xy};

use super::check::{CheckResult, TokenSource, anomalous_chars, check, count_tokens};
use super::config::SftConfig;

/// The goal tolerance when a log's config does not say, in m (the `[llm]` default).
const DEFAULT_TOLERANCE: Real = 0.5;

/// What the side JSONL holds about a sample.
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct SampleMeta {
    /// The log's file name.
    pub log: String,
    /// Episode seed.
    pub seed: u64,
    /// Decision round, from 0.
    pub round: usize,
    /// Steps taken before the decision.
    pub step: usize,
    /// The agent.
    pub agent: usize,
    /// `init`, `cons`, `one-stage` or `ditto`.
    pub stage: Stage,
    /// The agent's role in the round, as the prompts name it (`Commander`).
    #[serde(serialize_with = "crate::decision::role_name")]
    pub role: Role,
    /// Who answered: `network` or `cache` (the teacher), `rules`, `replay` or `local`.
    pub source: Source,
    /// g*: the point the reply names, if it names one.
    pub point: Option<Xy>,
    /// The reward that followed (see `sft.reward_min`).
    pub reward: Real,
    /// |I*|.
    pub tokens: u32,
    /// Where |I*| came from.
    pub token_source: TokenSource,
    /// The anomalous characters found in the reply.
    pub anomalous: String,
    /// The Check terms and score.
    pub check: CheckResult,
    /// Position in the exported ShareGPT list, when kept.
    pub index: Option<usize>,
    /// Kept by the Check but thinned out by `sft.balance_stages` (absent when false).
    #[serde(skip_serializing_if = "std::ops::Not::not")]
    pub balanced_out: bool,
}

/// One candidate: the three turns and what is known about them.
#[derive(Clone, Debug, PartialEq)]
pub struct Sample {
    /// X_task + M_CoT.
    pub system: String,
    /// Y(o_i) (or Y_cons(z_i)).
    pub human: String,
    /// The teacher's reply.
    pub gpt: String,
    /// The rest.
    pub meta: SampleMeta,
}

/// The candidates of one log and what was left out.
#[derive(Clone, Debug, Default, PartialEq)]
pub struct LogSamples {
    /// Candidates in log order.
    pub samples: Vec<Sample>,
    /// Calls recorded without prompts (the `rules` and `replay` backends): nothing to learn from.
    pub without_prompt: usize,
    /// Central (CoNavGPT) calls.
    pub central: usize,
}

/// The reward that followed each decision step: R summed over the `interval` steps after it,
/// divided by the number of agents.
struct Windows {
    prefix: Vec<Real>,
    interval: usize,
    agents: usize,
}

impl Windows {
    fn of(log: &EpisodeLog) -> Self {
        let mut prefix = Vec::with_capacity(log.states.len() + 1);
        prefix.push(0.0);
        for s in &log.states {
            prefix.push(prefix.last().copied().unwrap_or(0.0) + s.reward.total);
        }
        Self { prefix, interval: log.start.decision_interval.max(1), agents: log.start.agents.max(1) }
    }

    fn after(&self, step: usize) -> Real {
        let last = self.prefix.len() - 1;
        let (a, b) = (step.min(last), (step + self.interval).min(last));
        (self.prefix[b] - self.prefix[a]) / self.agents as Real
    }
}

/// The point `reply` names, read as its stage asks.
fn point_of(stage: Stage, reply: &str) -> Option<Vec2> {
    match stage {
        Stage::Cons => read_recommendation(reply),
        _ => read_intent(reply).map(|(_, p)| p),
    }
}

/// The candidates of `log`, scored with `cfg`.
pub fn samples_of(log: &EpisodeLog, cfg: &SftConfig) -> LogSamples {
    let grid: Vec<Vec2> = log.start.goal_points.iter().map(|&p| p.into()).collect();
    let tol = log.start.config["llm"]["goal_tolerance"].as_f64().unwrap_or(DEFAULT_TOLERANCE);
    let windows = Windows::of(log);
    let name = log.path.file_name().map(|n| n.to_string_lossy().into_owned()).unwrap_or_default();
    let mut out = LogSamples::default();
    for d in &log.decisions {
        let reward = windows.after(d.step);
        for call in &d.calls {
            if call.stage == Stage::Central {
                out.central += 1;
                continue;
            }
            match sample(cfg, &name, log.start.seed, d, call, reward, &grid, tol) {
                Some(s) => out.samples.push(s),
                None => out.without_prompt += 1,
            }
        }
    }
    out
}

#[allow(clippy::too_many_arguments)]
fn sample(
    cfg: &SftConfig,
    log: &str,
    seed: u64,
    d: &DecisionMessage,
    call: &LlmCall,
    reward: Real,
    grid: &[Vec2],
    tol: Real,
) -> Option<Sample> {
    let system = call.prompts.iter().find(|m| m.role == "system")?.content.clone();
    let human = call.prompts.iter().rev().find(|m| m.role == "user")?.content.clone();
    let gpt = call.reply.clone().unwrap_or_default();
    let point = point_of(call.stage, &gpt);
    let legal = Reading::of(point, grid, tol).goal().is_some();
    let (tokens, token_source) = count_tokens(cfg, call.completion_tokens, &gpt);
    let result = check(cfg, legal, &gpt, tokens, reward);
    let meta = SampleMeta {
        log: log.to_string(),
        seed,
        round: d.round,
        step: d.step,
        agent: d.agent,
        stage: call.stage,
        role: d.role,
        source: call.source,
        point: point.map(Xy::from),
        reward,
        tokens,
        token_source,
        anomalous: anomalous_chars(cfg, &gpt).into_iter().collect(),
        check: result,
        index: None,
        balanced_out: false,
    };
    Some(Sample { system, human, gpt: cfg.target.of(&gpt), meta })
}
