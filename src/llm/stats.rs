//! LLM figures: per episode ([`LlmStats`]: calls, parsed / illegal / failed answers per stage,
//! fallbacks per role, tokens, and the run-dependent cache hits, retries, late calls, latencies
//! and round wall times), and over an evaluation ([`LlmSummary`], with latency p50 / p95 and the
//! paper's AIT and MF, see [`super::efficiency`]).
//!
//! What depends on the clock or on the cache's state is `serde(skip)`: `results.json` stays
//! byte-identical between a first run and its cached re-run.

use crate::decision::{Role, Source, Stage, Verdict};
use crate::math::{mean, quantile_of};
use std::collections::BTreeMap;
use std::fmt::Write as _;

use serde::{Deserialize, Serialize};

use super::ask::ChatMessage;
use super::cost::StageCost;
use super::efficiency::{Ait, Answers, Footprint};

/// A count per role.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Serialize, Deserialize)]
pub struct RoleCounts {
    /// Commanders.
    pub commander: u64,
    /// Coordinators.
    pub coordinator: u64,
    /// Executors.
    pub executor: u64,
    /// Decoys.
    pub decoy: u64,
}

impl RoleCounts {
    /// Adds one for `role`.
    pub fn add(&mut self, role: Role) {
        *self.get_mut(role) += 1;
    }

    /// The count of `role`.
    pub fn get(&self, role: Role) -> u64 {
        match role {
            Role::Commander => self.commander,
            Role::Coordinator => self.coordinator,
            Role::Executor => self.executor,
            Role::Decoy => self.decoy,
        }
    }

    fn get_mut(&mut self, role: Role) -> &mut u64 {
        match role {
            Role::Commander => &mut self.commander,
            Role::Coordinator => &mut self.coordinator,
            Role::Executor => &mut self.executor,
            Role::Decoy => &mut self.decoy,
        }
    }

    /// The sum over roles.
    pub fn total(&self) -> u64 {
        self.commander + self.coordinator + self.executor + self.decoy
    }

    fn merge(&mut self, o: &RoleCounts) {
        for r in Role::ALL {
            *self.get_mut(r) += o.get(r);
        }
    }
}

/// Answers of one stage.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Serialize, Deserialize)]
pub struct StageCounts {
    /// Calls made.
    pub calls: u64,
    /// Answers that named a legal goal (DITTO's role is counted apart, in `role_fallbacks`).
    pub parsed: u64,
    /// Answers that did not (no answer sentence, a point outside G).
    pub illegal: u64,
    /// Calls that got no answer at all (timeouts, errors, empty choices).
    pub failed: u64,
    /// The answers compared with the rules teacher's (every call of a model-backed RALLY run;
    /// left out when nothing was compared, as for the rules backend itself).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub teacher: Option<Agreement>,
}

/// How often a model's answers name the goal the rules teacher names for the same call.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Serialize, Deserialize)]
pub struct Agreement {
    /// Answers compared.
    pub compared: u64,
    /// Of those, the ones with a legal goal equal to the teacher's.
    pub agree: u64,
}

impl StageCounts {
    fn merge(&mut self, o: &StageCounts) {
        self.calls += o.calls;
        self.parsed += o.parsed;
        self.illegal += o.illegal;
        self.failed += o.failed;
        if let Some(t) = o.teacher {
            let mine = self.teacher.get_or_insert_default();
            mine.compared += t.compared;
            mine.agree += t.agree;
        }
    }
}

/// One episode's LLM figures.
#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct LlmStats {
    /// Calls made, all stages.
    pub calls: u64,
    /// Answers with a legal goal.
    pub parsed: u64,
    /// Answers without one.
    pub illegal: u64,
    /// Calls without an answer.
    pub failed: u64,
    /// The same, per stage (only stages that ran).
    pub stages: BTreeMap<Stage, StageCounts>,
    /// Final goals set by a fallback rule because the deciding answer (stage 2, or the single
    /// call of one-stage, DITTO and CoNavGPT) was unusable, by the agent's role.
    pub fallbacks: RoleCounts,
    /// Unusable RALLY stage-1 answers: the agent's initial intent became the goal it flew to.
    pub intent_fallbacks: u64,
    /// Answers without a legal role where the role was the model's to name: DITTO's (the agent
    /// became an Executor) and, with `policy.roles_from = "llm"`, RALLY's stage-1 proposals (the
    /// agent took the rank rule's role).
    pub role_fallbacks: u64,
    /// Prompt tokens of the answers used (cached ones included).
    pub prompt_tokens: u64,
    /// Completion tokens of the answers used.
    pub completion_tokens: u64,
    /// Answers served from the response cache (depends on the cache: not serialised).
    #[serde(skip)]
    pub cache_hits: u64,
    /// HTTP attempts made (not serialised).
    #[serde(skip)]
    pub requests: u64,
    /// Retries among them (not serialised).
    #[serde(skip)]
    pub retries: u64,
    /// Failed calls among `failed` that were still unanswered when their round stopped waiting
    /// (`llm.round_timeout`); they depend on the clock: not serialised.
    #[serde(skip)]
    pub late: u64,
    /// Why calls failed, by label (`timeout`, `http-500`, `late`, ...; not serialised).
    #[serde(skip)]
    pub errors: BTreeMap<String, u64>,
    /// Cache lookups or stores that failed (not serialised).
    #[serde(skip)]
    pub cache_errors: u64,
    /// Latency of every call that went to the network, in ms (not serialised).
    #[serde(skip)]
    pub latencies_ms: Vec<f64>,
    /// Wall time of every decision round, in ms (not serialised).
    #[serde(skip)]
    pub rounds_ms: Vec<f64>,
    /// Who answered: the wall time of every inference call (network or local, with a reply),
    /// and the rules and replay answers, which ran none (not serialised; cache hits are
    /// `cache_hits`).
    #[serde(skip)]
    pub answers: Answers,
    /// The `local` backend's model footprint (`None` for the other backends; not serialised).
    #[serde(skip)]
    pub footprint: Option<Footprint>,
    /// The `local` backend's prefill and decoding cost per stage (empty for the other backends;
    /// not serialised).
    #[serde(skip)]
    pub costs: BTreeMap<Stage, StageCost>,
}

/// One call of a decision round, for episode logs: what was asked, what came back, how it read.
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct CallTrace {
    /// Which call.
    pub stage: Stage,
    /// The agent (0 for the central call).
    pub agent: usize,
    /// The messages sent (empty for the `rules` and `replay` backends).
    pub messages: Vec<ChatMessage>,
    /// The raw reply, if any.
    pub reply: Option<String>,
    /// Why there was none.
    pub error: Option<String>,
    /// How the reply read.
    pub verdict: Verdict,
    /// Who answered.
    pub source: Source,
    /// Wall time, in ms.
    pub latency_ms: f64,
    /// Prompt tokens.
    pub prompt_tokens: u32,
    /// Completion tokens.
    pub completion_tokens: u32,
    /// HTTP attempts.
    pub attempts: u32,
}

impl LlmStats {
    /// Counts one answer of `stage`.
    pub fn count(&mut self, stage: Stage, verdict: Verdict) {
        let s = self.stages.entry(stage).or_default();
        s.calls += 1;
        self.calls += 1;
        match verdict {
            Verdict::Parsed => {
                s.parsed += 1;
                self.parsed += 1;
            }
            Verdict::Illegal => {
                s.illegal += 1;
                self.illegal += 1;
            }
            Verdict::Failed => {
                s.failed += 1;
                self.failed += 1;
            }
        }
    }

    /// Counts one `stage` answer compared with the teacher's: `agree` when both name the same goal.
    pub fn compare(&mut self, stage: Stage, agree: bool) {
        let t = self.stages.entry(stage).or_default().teacher.get_or_insert_default();
        t.compared += 1;
        t.agree += u64::from(agree);
    }

    /// Adds `o` into `self`.
    pub fn merge(&mut self, o: &LlmStats) {
        self.calls += o.calls;
        self.parsed += o.parsed;
        self.illegal += o.illegal;
        self.failed += o.failed;
        for (k, v) in &o.stages {
            self.stages.entry(*k).or_default().merge(v);
        }
        self.fallbacks.merge(&o.fallbacks);
        self.intent_fallbacks += o.intent_fallbacks;
        self.role_fallbacks += o.role_fallbacks;
        self.prompt_tokens += o.prompt_tokens;
        self.completion_tokens += o.completion_tokens;
        self.cache_hits += o.cache_hits;
        self.requests += o.requests;
        self.retries += o.retries;
        self.late += o.late;
        for (k, v) in &o.errors {
            *self.errors.entry(k.clone()).or_default() += v;
        }
        self.cache_errors += o.cache_errors;
        self.latencies_ms.extend_from_slice(&o.latencies_ms);
        self.rounds_ms.extend_from_slice(&o.rounds_ms);
        self.answers.merge(&o.answers);
        if self.footprint.is_none() {
            self.footprint.clone_from(&o.footprint);
        }
        for (k, v) in &o.costs {
            self.costs.entry(*k).or_default().merge(v);
        }
    }

    /// All fallbacks: role fallbacks of final goals plus stage-1 fallbacks.
    pub fn total_fallbacks(&self) -> u64 {
        self.fallbacks.total() + self.intent_fallbacks
    }
}

/// An evaluation's LLM figures, run-dependent ones included (`rally eval` writes it as
/// `llm.json` beside `results.json`).
#[derive(Clone, Debug, Default, PartialEq, Serialize)]
pub struct LlmSummary {
    /// The episodes' figures, added up (its run-dependent fields are repeated below).
    pub total: LlmStats,
    /// Answers served from the response cache.
    pub cache_hits: u64,
    /// HTTP attempts.
    pub requests: u64,
    /// Retries among them.
    pub retries: u64,
    /// Failed calls abandoned at their round's deadline (`llm.round_timeout`).
    pub late: u64,
    /// Why calls failed, by label.
    pub errors: BTreeMap<String, u64>,
    /// Cache lookups or stores that failed.
    pub cache_errors: u64,
    /// Median network-call latency, in ms.
    pub latency_p50_ms: Option<f64>,
    /// 95th percentile network-call latency, in ms.
    pub latency_p95_ms: Option<f64>,
    /// Mean decision-round wall time, in ms.
    pub round_mean_ms: Option<f64>,
    /// 95th percentile decision-round wall time, in ms.
    pub round_p95_ms: Option<f64>,
    /// Answers written by the `rules` reasoner (no inference).
    pub rules_answers: u64,
    /// Answers read from the `replay` book (no inference).
    pub replay_answers: u64,
    /// AIT: `inference_calls`, `ait_call_s`, `decision_rounds`, `ait_round_s`.
    #[serde(flatten)]
    pub ait: Ait,
    /// MF: the `local` backend's model in memory; absent for the other backends.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub memory: Option<Footprint>,
    /// The `local` backend's cost per stage, summed over the run; absent for the other backends.
    #[serde(skip_serializing_if = "BTreeMap::is_empty")]
    pub stage_costs: BTreeMap<Stage, StageCost>,
}

impl LlmSummary {
    /// Adds up `episodes`.
    pub fn of<'a>(episodes: impl IntoIterator<Item = &'a LlmStats>) -> Self {
        let mut total = LlmStats::default();
        for e in episodes {
            total.merge(e);
        }
        let ait = Ait::of(&total.answers.inference_ms, &total.rounds_ms);
        Self {
            cache_hits: total.cache_hits,
            requests: total.requests,
            retries: total.retries,
            late: total.late,
            errors: total.errors.clone(),
            cache_errors: total.cache_errors,
            latency_p50_ms: quantile_of(&total.latencies_ms, 0.5),
            latency_p95_ms: quantile_of(&total.latencies_ms, 0.95),
            round_mean_ms: mean(&total.rounds_ms),
            round_p95_ms: quantile_of(&total.rounds_ms, 0.95),
            rules_answers: total.answers.rules,
            replay_answers: total.answers.replay,
            ait,
            memory: total.footprint.clone(),
            stage_costs: total.costs.clone(),
            total,
        }
    }

    /// The lines `rally eval` prints under its table.
    pub fn render(&self) -> String {
        let t = &self.total;
        let ms = |v: Option<f64>| v.map_or_else(|| "n/a".to_string(), |v| format!("{v:.1} ms"));
        let mut s = String::new();
        // "(late N)" only when a round timed out, so runs without late calls print as before.
        let late = if t.late > 0 { format!(" (late {})", t.late) } else { String::new() };
        let _ = writeln!(
            s,
            "llm calls {} | cache hits {} | requests {} (retries {}) | parsed {} | illegal {} | failed {}{late}",
            t.calls, t.cache_hits, t.requests, t.retries, t.parsed, t.illegal, t.failed
        );
        let f = &t.fallbacks;
        let _ = writeln!(
            s,
            "llm fallbacks: commander {} | coordinator {} | executor {} | decoy {} | stage-1 {} | role {}",
            f.commander, f.coordinator, f.executor, f.decoy, t.intent_fallbacks, t.role_fallbacks
        );
        let _ = writeln!(
            s,
            "llm tokens {} prompt + {} completion | latency p50 {} p95 {} | decision round mean {} p95 {}",
            t.prompt_tokens,
            t.completion_tokens,
            ms(self.latency_p50_ms),
            ms(self.latency_p95_ms),
            ms(self.round_mean_ms),
            ms(self.round_p95_ms)
        );
        s.push_str(&self.ait.render());
        if let Some(m) = &self.memory {
            s.push_str(&m.render());
        }
        for (stage, c) in &t.stages {
            let agree = match c.teacher {
                Some(Agreement { compared: n, agree }) if n > 0 => {
                    format!(
                        ", the rules teacher's goal in {agree} of {n} ({:.1}%)",
                        100.0 * agree as f64 / n as f64
                    )
                }
                _ => String::new(),
            };
            let _ = writeln!(
                s,
                "llm stage {}: {} calls, {} parsed, {} illegal, {} failed{agree}",
                stage.name(),
                c.calls,
                c.parsed,
                c.illegal,
                c.failed
            );
        }
        for (stage, c) in &self.stage_costs {
            s.push_str(&c.render(stage.name(), t.rounds_ms.len()));
        }
        if !t.errors.is_empty() {
            let e: Vec<String> = t.errors.iter().map(|(k, v)| format!("{k} {v}")).collect();
            let _ = writeln!(s, "llm errors: {}", e.join(", "));
        }
        s
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn counts_merge_and_percentiles() {
        let mut a = LlmStats::default();
        a.count(Stage::Init, Verdict::Parsed);
        a.count(Stage::Cons, Verdict::Illegal);
        a.fallbacks.add(Role::Coordinator);
        a.latencies_ms = vec![10.0, 20.0, 30.0, 40.0];
        let mut b = a.clone();
        b.count(Stage::Cons, Verdict::Failed);
        b.merge(&a);
        assert_eq!((b.calls, b.parsed, b.illegal, b.failed), (5, 2, 2, 1));
        assert_eq!(
            b.stages[&Stage::Cons],
            StageCounts { calls: 3, parsed: 0, illegal: 2, failed: 1, ..StageCounts::default() }
        );
        assert_eq!(b.fallbacks.coordinator, 2);
        let s = LlmSummary::of([&a, &b]);
        assert_eq!(s.total.calls, 7);
        // 12 latencies, three each of 10, 20, 30, 40 ms: type 7 puts the median halfway between
        // the 6th (20) and 7th (30) and the p95 at 10.45 of 11 steps, between two 40s.
        assert_eq!(s.latency_p50_ms, Some(25.0));
        assert_eq!(s.latency_p95_ms, Some(40.0));
        assert!(s.render().contains("coordinator 3"), "{}", s.render());
        assert!(!s.render().contains("(late"), "no late calls, no late figure: {}", s.render());
        let mut c = b.clone();
        c.late = 1;
        c.merge(&b);
        let s = LlmSummary::of([&c]);
        assert_eq!((s.late, s.total.late), (1, 1));
        assert!(s.render().contains("| failed 2 (late 1)"), "{}", s.render());
    }

    #[test]
    fn run_dependent_figures_are_not_serialised() {
        let mut a =
            LlmStats { cache_hits: 3, requests: 9, late: 1, latencies_ms: vec![1.0], ..LlmStats::default() };
        a.count(Stage::Init, Verdict::Parsed);
        let json = serde_json::to_string(&a).unwrap();
        assert!(
            !json.contains("cache_hits")
                && !json.contains("latencies")
                && !json.contains("requests")
                && !json.contains("late"),
            "{json}"
        );
        assert!(json.contains("\"init\""), "{json}");
    }
}
