//! The exported dataset: LLaMA-Factory's ShareGPT records (one human turn, then one gpt turn,
//! and the system prompt in its own column), the `dataset_info.json` entry that registers them,
//! the per-sample metadata of the side JSONL, and the summary (kept, and dropped by reason).

use std::collections::BTreeMap;

use serde::{Deserialize, Serialize};

use super::samples::{LogSamples, SampleMeta};

/// One turn of a ShareGPT conversation.
#[derive(Clone, Debug, PartialEq, Eq, Serialize, Deserialize)]
pub struct Turn {
    /// `human` or `gpt`.
    pub from: String,
    /// The text.
    pub value: String,
}

/// One ShareGPT record: `conversations` (human at odd positions, gpt at even ones) and `system`.
#[derive(Clone, Debug, PartialEq, Eq, Serialize, Deserialize)]
pub struct ShareGptRecord {
    /// [human = Y(o_i), gpt = the teacher's answer].
    pub conversations: Vec<Turn>,
    /// X_task + M_CoT.
    pub system: String,
}

/// The `dataset_info.json` of a dataset `name` stored in `file_name` (next to it).
pub fn dataset_info(name: &str, file_name: &str) -> serde_json::Value {
    let entry = serde_json::json!({
        "file_name": file_name,
        "formatting": "sharegpt",
        "columns": { "messages": "conversations", "system": "system" },
        "tags": { "role_tag": "from", "content_tag": "value", "user_tag": "human", "assistant_tag": "gpt" }
    });
    let mut map = serde_json::Map::new();
    map.insert(name.to_string(), entry);
    serde_json::Value::Object(map)
}

/// How many samples failed each term (a sample can fail several).
#[derive(Clone, Debug, Default, PartialEq, Eq, Serialize)]
pub struct FailedTerms {
    /// g* not in G (no answer sentence, or a point off the grid).
    pub goal: usize,
    /// Anomalous characters.
    pub symbols: usize,
    /// |I*| outside [L_min, L_max].
    pub length: usize,
    /// Reward below tau_r.
    pub reward: usize,
}

/// Candidates and kept samples of one stage.
#[derive(Clone, Debug, Default, PartialEq, Eq, Serialize)]
pub struct StageCount {
    /// Candidates.
    pub candidates: usize,
    /// Kept.
    pub kept: usize,
}

/// What an export did.
#[derive(Clone, Debug, Default, PartialEq, Serialize)]
pub struct ExportSummary {
    /// Complete episode logs read.
    pub logs: usize,
    /// Logs left out: unfinished (`.partial`, or without the `/episode` end message) or unreadable.
    pub logs_skipped: usize,
    /// Calls without prompts (rules / replay backends), not candidates.
    pub calls_without_prompt: usize,
    /// Central (CoNavGPT) calls, not candidates.
    pub calls_central: usize,
    /// Candidate samples.
    pub candidates: usize,
    /// Kept (Check >= threshold).
    pub kept: usize,
    /// Dropped.
    pub dropped: usize,
    /// Among the dropped samples, how many failed each term.
    pub dropped_failing: FailedTerms,
    /// Kept by the Check, then thinned out by `sft.balance_stages` (not in `kept`).
    pub balanced_out: usize,
    /// Per stage.
    pub stages: BTreeMap<String, StageCount>,
}

/// The dataset being built.
#[derive(Clone, Debug, Default, PartialEq)]
pub struct Dataset {
    /// Kept samples, in order.
    pub records: Vec<ShareGptRecord>,
    /// Every candidate's metadata (kept ones with their index into `records`).
    pub meta: Vec<SampleMeta>,
    /// The counts.
    pub summary: ExportSummary,
}

impl Dataset {
    /// Adds the candidates of one complete log.
    pub fn add(&mut self, log: LogSamples) {
        let s = &mut self.summary;
        s.logs += 1;
        s.calls_without_prompt += log.without_prompt;
        s.calls_central += log.central;
        for sample in log.samples {
            let mut meta = sample.meta;
            let c = &meta.check;
            s.candidates += 1;
            let stage = s.stages.entry(meta.stage.name().to_string()).or_default();
            stage.candidates += 1;
            if c.kept {
                s.kept += 1;
                stage.kept += 1;
                meta.index = Some(self.records.len());
                self.records.push(ShareGptRecord {
                    conversations: vec![
                        Turn { from: "human".into(), value: sample.human },
                        Turn { from: "gpt".into(), value: sample.gpt },
                    ],
                    system: sample.system,
                });
            } else {
                s.dropped += 1;
                let f = &mut s.dropped_failing;
                f.goal += usize::from(!c.goal);
                f.symbols += usize::from(!c.symbols);
                f.length += usize::from(!c.length);
                f.reward += usize::from(!c.reward);
            }
            self.meta.push(meta);
        }
    }

    /// `sft.balance_stages`: thins every stage's kept samples to the smallest stage's count n,
    /// keeping sample i (in log order) of a stage's k when `ceil(i n / k) < ceil((i + 1) n / k)`:
    /// exactly n of them, evenly spread; the records are renumbered.
    pub fn balance_stages(&mut self) {
        let s = &mut self.summary;
        let Some(n) = s.stages.values().map(|c| c.kept).min() else { return };
        let mut seen: BTreeMap<String, usize> = BTreeMap::new();
        let mut records = Vec::with_capacity(n * s.stages.len());
        for meta in self.meta.iter_mut() {
            let Some(index) = meta.index else { continue };
            let stage = meta.stage.name().to_string();
            let k = s.stages.get(&stage).map_or(0, |c| c.kept);
            let i = seen.entry(stage).or_default();
            let keep = (*i * n).div_ceil(k.max(1)) < ((*i + 1) * n).div_ceil(k.max(1));
            *i += 1;
            if keep {
                meta.index = Some(records.len());
                records.push(self.records[index].clone());
            } else {
                meta.index = None;
                meta.balanced_out = true;
                s.balanced_out += 1;
            }
        }
        for c in s.stages.values_mut() {
            c.kept = c.kept.min(n);
        }
        s.kept = records.len();
        self.records = records;
    }

    /// Counts a log that was left out.
    pub fn skip_log(&mut self) {
        self.summary.logs_skipped += 1;
    }

    /// The summary as the lines `rally export-sft` prints.
    pub fn render(&self) -> String {
        let s = &self.summary;
        let f = &s.dropped_failing;
        let mut out = format!(
            "logs {} (skipped {}) | candidates {} | kept {} | dropped {}\n",
            s.logs, s.logs_skipped, s.candidates, s.kept, s.dropped
        );
        out.push_str(&format!(
            "dropped failing: goal {} | symbols {} | length {} | reward {}\n",
            f.goal, f.symbols, f.length, f.reward
        ));
        for (stage, c) in &s.stages {
            out.push_str(&format!("stage {stage}: {} candidates, {} kept\n", c.candidates, c.kept));
        }
        if s.balanced_out > 0 {
            out.push_str(&format!("balanced stages: {} kept samples thinned out\n", s.balanced_out));
        }
        if s.calls_without_prompt + s.calls_central > 0 {
            out.push_str(&format!(
                "not candidates: {} calls without prompts, {} central calls\n",
                s.calls_without_prompt, s.calls_central
            ));
        }
        out
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn dataset_info_registers_a_sharegpt_file() {
        let v = dataset_info("rally_sft", "rally_sft.json");
        let e = &v["rally_sft"];
        assert_eq!(e["file_name"], "rally_sft.json");
        assert_eq!(e["formatting"], "sharegpt");
        assert_eq!(e["columns"]["messages"], "conversations");
        assert_eq!(e["tags"]["user_tag"], "human");
        assert_eq!(e["tags"]["assistant_tag"], "gpt");
    }
}
