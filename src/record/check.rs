//! Re-checking a log: the episode totals recomputed from `/state` (and `/decision`) must equal
//! the totals recorded in the `/episode` end message, exactly.
//!
//! Exact is the right bar: the runner sums the per-step values in step order (into the episode
//! return of the log's `reward.episode_return`), the log holds each value in its shortest
//! round-trip form, and the sums here run in the same order through the same
//! [`ReturnAccumulator`], so any difference is a real one (a lost, duplicated or altered message). Besides the sums, every
//! step's R is recomputed from its components with the recorded weights and the environment's
//! own formula.

use serde::Serialize;

use crate::env::{EpisodeReturn, ReturnAccumulator, RewardTerms};
use crate::math::Real;

use super::messages::EpisodeEnd;
use super::reader::EpisodeLog;

/// Totals recomputed from a log's `/state` and `/decision` messages.
#[derive(Clone, Debug, Default, PartialEq, Serialize)]
pub struct Recomputed {
    /// `/state` messages (= steps).
    pub steps: usize,
    /// The steps' R added up as the episode return.
    pub reward: Real,
    /// The steps' components added up the same way.
    pub terms: RewardTerms,
    /// Sum of the steps' completed targets.
    pub targets_completed: usize,
    /// Sum of the steps' covered targets.
    pub coverage_steps: usize,
    /// Sum of the steps' collisions.
    pub collisions: usize,
    /// Sum of the steps' pursuer contacts.
    pub pursuer_contacts: usize,
    /// Decision rounds seen in `/decision`.
    pub decisions: usize,
    /// `/decision` messages whose goal differs from the intent.
    pub goal_changes: usize,
}

/// A value that differs between the record and the recomputation.
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct Mismatch {
    /// Which value, e.g. `reward` or `terms.enemy` or `step 12 total`.
    pub what: String,
    /// As recorded.
    pub recorded: f64,
    /// As recomputed.
    pub recomputed: f64,
}

/// The outcome of re-checking a log.
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct Check {
    /// What the messages add up to.
    pub recomputed: Recomputed,
    /// Number of values compared with the recorded totals (0 when the log has none).
    pub compared: usize,
    /// Steps whose R disagrees with their own components (first 20).
    pub step_mismatches: Vec<Mismatch>,
    /// Totals that disagree with the record.
    pub mismatches: Vec<Mismatch>,
}

impl Check {
    /// True when nothing disagrees.
    pub fn ok(&self) -> bool {
        self.mismatches.is_empty() && self.step_mismatches.is_empty()
    }
}

/// Sums a log's messages in step order.
pub fn recompute(log: &EpisodeLog) -> Recomputed {
    let mut r = Recomputed { steps: log.states.len(), ..Recomputed::default() };
    let mut ret = ReturnAccumulator::new(return_rule(log), log.start.decision_interval);
    for s in &log.states {
        ret.push(s.reward.total, &s.reward.terms());
        r.targets_completed += s.events.completed;
        r.coverage_steps += s.events.covered;
        r.collisions += s.events.collisions;
        r.pursuer_contacts += s.events.pursuer_contacts;
    }
    (r.reward, r.terms) = ret.totals();
    let mut rounds: Vec<usize> = log.decisions.iter().map(|d| d.round).collect();
    rounds.dedup();
    r.decisions = rounds.len();
    r.goal_changes = log.decisions.iter().filter(|d| d.goal != d.intent).count();
    r
}

/// How the log's run added up its episode return: its config's `reward.episode_return`; logs
/// written before that key summed every step.
pub(crate) fn return_rule(log: &EpisodeLog) -> EpisodeReturn {
    log.start
        .config
        .get("reward")
        .and_then(|r| r.get("episode_return"))
        .and_then(|v| serde_json::from_value(v.clone()).ok())
        .unwrap_or(EpisodeReturn::StepSum)
}

/// What one step's R adds to the running episode return of `log`'s run: 1 / decision_interval
/// under `window-mean` (the step sum over the interval equals the sum of the windows' mean steps
/// at every window's end; the return itself jumps by a whole window's mean at each window's
/// first step), 1 under `step-sum`.
pub(crate) fn return_per_step(log: &EpisodeLog) -> Real {
    match return_rule(log) {
        EpisodeReturn::WindowMean => 1.0 / log.start.decision_interval.max(1) as Real,
        EpisodeReturn::StepSum => 1.0,
    }
}

/// Re-checks `log`: per-step consistency always, the totals when the log has them.
pub fn check(log: &EpisodeLog) -> Check {
    let recomputed = recompute(log);
    let mut step_mismatches = Vec::new();
    let start = &log.start;
    for s in &log.states {
        let total = s.reward.terms().total(&start.weights);
        if total.to_bits() != s.reward.total.to_bits() {
            step_mismatches.push(Mismatch {
                what: format!("step {} R", s.step),
                recorded: s.reward.total,
                recomputed: total,
            });
        }
        if step_mismatches.len() >= 20 {
            break;
        }
    }
    let mut mismatches = Vec::new();
    let compared = match &log.end {
        Some(end) => compare(end, &recomputed, &mut mismatches),
        None => 0,
    };
    Check { recomputed, compared, step_mismatches, mismatches }
}

/// Compares the recorded totals with the recomputed ones; returns how many values it compared.
fn compare(end: &EpisodeEnd, r: &Recomputed, out: &mut Vec<Mismatch>) -> usize {
    let info = |key: &str| end.info.get(key).and_then(serde_json::Value::as_f64).unwrap_or(f64::NAN);
    let all = [
        ("steps", end.steps as f64, r.steps as f64),
        ("info.steps", info("steps"), r.steps as f64),
        ("reward", end.reward, r.reward),
        ("terms.formation", end.terms.formation, r.terms.formation),
        ("terms.navigation", end.terms.navigation, r.terms.navigation),
        ("terms.completion", end.terms.completion, r.terms.completion),
        ("terms.enemy", end.terms.enemy, r.terms.enemy),
        ("terms.collision", end.terms.collision, r.terms.collision),
        ("info.targets_completed", info("targets_completed"), r.targets_completed as f64),
        ("info.coverage_steps", info("coverage_steps"), r.coverage_steps as f64),
        ("info.collisions", info("collisions"), r.collisions as f64),
        ("info.pursuer_contacts", info("pursuer_contacts"), r.pursuer_contacts as f64),
        ("decisions", end.decisions as f64, r.decisions as f64),
        ("goal_changes", end.goal_changes as f64, r.goal_changes as f64),
    ];
    for &(what, recorded, recomputed) in &all {
        // Exact equality (so +0 equals -0, and a missing value, NaN, equals nothing).
        if recorded != recomputed {
            out.push(Mismatch { what: what.to_string(), recorded, recomputed });
        }
    }
    all.len()
}
