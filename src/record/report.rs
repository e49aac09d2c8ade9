//! [`Replay`]: what `rally replay` prints for one log, as text or JSON: the episode's header,
//! topic counts, the per-decision timeline, the recorded totals, the re-check against `/state`,
//! and, for a truncated file, where it stops.

use serde::Serialize;

use crate::env::RewardTerms;
use crate::math::Real;

use super::check::{Check, Mismatch, check};
use super::messages::EpisodeEnd;
use super::reader::{EpisodeLog, Stop};
use super::timeline::{Round, render_timeline, timeline};

/// A topic and its message count.
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct TopicCount {
    /// Topic name.
    pub topic: String,
    /// Schema name.
    pub schema: String,
    /// Messages read.
    pub messages: usize,
}

/// Where a truncated log stops.
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct Truncation {
    /// The last step whose `/state` could be read (0 if none).
    pub last_step: usize,
    /// Its simulated time, in s.
    pub time: Real,
    /// The reader's account (byte offset and reason), if it hit damage rather than a clean end.
    pub stop: Option<Stop>,
}

/// The replay of one log.
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct Replay {
    /// The file.
    pub file: String,
    /// Its size, in bytes.
    pub size: u64,
    /// Episode seed.
    pub seed: u64,
    /// High-level policy.
    pub policy: String,
    /// Number of UAVs.
    pub agents: usize,
    /// Step limit.
    pub steps: usize,
    /// Step length, in s.
    pub dt: Real,
    /// Hash of the resolved config.
    pub config_hash: String,
    /// Topics and message counts.
    pub topics: Vec<TopicCount>,
    /// Whether the episode was read to its end.
    pub complete: bool,
    /// Set for a log that stops early.
    pub truncated: Option<Truncation>,
    /// The per-decision timeline.
    pub rounds: Vec<Round>,
    /// The totals recorded at the end (absent in a truncated log).
    pub recorded: Option<EpisodeEnd>,
    /// The re-check of the totals against `/state`.
    pub check: Check,
}

impl Replay {
    /// Replays `log`.
    pub fn of(log: &EpisodeLog) -> Self {
        let s = &log.start;
        let truncated = (!log.is_complete()).then(|| {
            let last_step = log.states.last().map_or(0, |st| st.step);
            Truncation { last_step, time: last_step as Real * s.dt, stop: log.stop.clone() }
        });
        Self {
            file: log.path.display().to_string(),
            size: log.size,
            seed: s.seed,
            policy: s.policy.clone(),
            agents: s.agents,
            steps: s.steps,
            dt: s.dt,
            config_hash: s.config_hash.clone(),
            topics: log
                .channels
                .iter()
                .map(|c| TopicCount {
                    topic: c.topic.clone(),
                    schema: c.schema_name.clone(),
                    messages: c.messages,
                })
                .collect(),
            complete: log.is_complete(),
            truncated,
            rounds: timeline(log),
            recorded: log.end.as_deref().cloned(),
            check: check(log),
        }
    }

    /// The replay as text: header, timeline, totals, check, and where a truncated log stops.
    pub fn render_text(&self, log: &EpisodeLog) -> String {
        let mut out = format!("{} ({} bytes)\n", self.file, self.size);
        out.push_str(&format!(
            "seed {} | policy {} | agents {} | steps {} x {} s, a decision every {} | config {}\n",
            self.seed,
            self.policy,
            self.agents,
            self.steps,
            self.dt,
            log.start.decision_interval,
            self.config_hash
        ));
        let topics: Vec<String> = self.topics.iter().map(|t| format!("{} {}", t.topic, t.messages)).collect();
        out.push_str(&format!("topics: {}\n", topics.join(", ")));
        out.push_str(&render_timeline(log, &self.rounds));
        let r = &self.check.recomputed;
        match &self.recorded {
            Some(end) => {
                out.push_str(&format!("totals: {}\n", totals_line(end.reward, &end.terms)));
                out.push_str(&format!("  {}\n", stats_line(end)));
            }
            None => out.push_str(&format!(
                "totals of the {} readable steps (none recorded): {}\n",
                r.steps,
                totals_line(r.reward, &r.terms)
            )),
        }
        out.push_str(&self.check_line());
        out.push('\n');
        if let Some(t) = &self.truncated {
            out.push_str(&format!("truncated: {}\n", self.truncation_text(t)));
        } else if let Some(stop) = &log.stop {
            let at = stop.offset.map_or(String::new(), |o| format!(" at byte {o} of {}", self.size));
            out.push_str(&format!(
                "note: {} ends early{at} ({}): the episode is complete, the file's summary is missing\n",
                self.file, stop.reason
            ));
        }
        out
    }

    /// One line on the re-check.
    pub fn check_line(&self) -> String {
        let c = &self.check;
        let r = &c.recomputed;
        let from = format!("{} /state and {} /decision messages", r.steps, decisions_in(&self.topics));
        if !c.step_mismatches.is_empty() {
            return format!(
                "check: FAILED, steps disagree with their own components: {}",
                mismatch_list(&c.step_mismatches)
            );
        }
        if c.compared == 0 {
            return format!("check: {from} are consistent step by step; no recorded totals to compare with");
        }
        if c.mismatches.is_empty() {
            format!(
                "check: the totals recomputed from {from} equal the recorded ones ({} values, exact)",
                c.compared
            )
        } else {
            format!(
                "check: FAILED, totals recomputed from {from} differ from the recorded ones: {}",
                mismatch_list(&c.mismatches)
            )
        }
    }

    /// Where a truncated log stops, in one sentence.
    pub fn truncation_text(&self, t: &Truncation) -> String {
        let mut s =
            format!("{} stops after step {} of {} (t {:.1} s)", self.file, t.last_step, self.steps, t.time);
        match &t.stop {
            Some(stop) => {
                if let Some(at) = stop.offset {
                    s.push_str(&format!(" at byte {at} of {}", self.size));
                }
                s.push_str(&format!(": {}", stop.reason));
            }
            None => s.push_str(": the episode's end message is missing"),
        }
        s.push_str("; replayed what is readable");
        s
    }
}

fn decisions_in(topics: &[TopicCount]) -> usize {
    topics.iter().find(|t| t.topic == "/decision").map_or(0, |t| t.messages)
}

fn mismatch_list(ms: &[Mismatch]) -> String {
    let items: Vec<String> = ms
        .iter()
        .take(5)
        .map(|m| format!("{} recorded {} recomputed {}", m.what, m.recorded, m.recomputed))
        .collect();
    let more = if ms.len() > 5 { format!(" and {} more", ms.len() - 5) } else { String::new() };
    format!("{}{more}", items.join("; "))
}

fn totals_line(reward: Real, t: &RewardTerms) -> String {
    format!(
        "reward {reward:.3} | F {:.3} N {:.3} C {:.3} E {:.3} K {:.3}",
        t.formation, t.navigation, t.completion, t.enemy, t.collision
    )
}

fn stats_line(end: &EpisodeEnd) -> String {
    let num = |k: &str| end.info.get(k).and_then(serde_json::Value::as_f64);
    let int = |k: &str| num(k).map_or("n/a".to_string(), |v| format!("{v}"));
    let real = |k: &str| num(k).map_or("n/a".to_string(), |v| format!("{v:.3}"));
    format!(
        "targets completed {} | coverage steps {} | collisions {} | pursuer contacts {} | min separation {} m | threat time {} agent-s | decisions {} | goal changes {}",
        int("targets_completed"),
        int("coverage_steps"),
        int("collisions"),
        int("pursuer_contacts"),
        real("min_separation"),
        real("threat_time"),
        end.decisions,
        end.goal_changes
    )
}
