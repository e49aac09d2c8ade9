//! The paper's efficiency figures for an LLM run (its Table "Running performance of mainstream
//! LLMs"): AIT, the average inference time, per inference call and per decision round
//! ([`Ait`]), and MF, the memory footprint of the `local` backend's model ([`Footprint`]).
//!
//! An *inference call* is a call a model answered: source `network` or `local` with a reply.
//! Answers from the response cache, the `rules` reasoner and the `replay` book ran no inference
//! and are counted apart ([`Answers`]); so are calls without an answer (timeouts, errors, late
//! calls: `failed`), whose wall time is the time it took to give up, not an inference time.
//!
//! Everything here depends on the clock or on the machine: it goes to `llm.json`, never to
//! `results.json`.

use serde::Serialize;

use crate::decision::Source;
use crate::math::mean;

use super::answer::Answer;

/// Bytes in one MB (10^6, as the paper's GB are 10^9 bytes).
pub const MB: f64 = 1e6;

/// Who answered the calls of an episode, and the wall time of each inference call.
#[derive(Clone, Debug, Default, PartialEq)]
pub struct Answers {
    /// Wall time of every call answered by an inference (source `network` or `local`, with a
    /// reply), in ms. A call of a `local` lockstep batch gets the batch's time over its calls.
    pub inference_ms: Vec<f64>,
    /// Answers written by the `rules` reasoner (no inference).
    pub rules: u64,
    /// Answers read from the `replay` book (no inference).
    pub replay: u64,
}

impl Answers {
    /// Counts `a`: its latency when a model answered it, else who answered it. Cache hits are
    /// counted by the backend that looked them up (`LlmStats::cache_hits`), failed calls by the
    /// policy's verdicts (`LlmStats::failed`).
    pub fn count(&mut self, a: &Answer) {
        match (a.source, a.text.is_some()) {
            (Source::Network | Source::Local, true) => self.inference_ms.push(a.latency_ms),
            (Source::Rules, true) => self.rules += 1,
            (Source::Replay, true) => self.replay += 1,
            _ => {}
        }
    }

    /// Adds `o` into `self`.
    pub fn merge(&mut self, o: &Answers) {
        self.inference_ms.extend_from_slice(&o.inference_ms);
        self.rules += o.rules;
        self.replay += o.replay;
    }
}

/// AIT: mean wall time per inference call and per decision round, in s (`llm.json` has these
/// fields at its top level).
#[derive(Clone, Copy, Debug, Default, PartialEq, Serialize)]
pub struct Ait {
    /// Calls answered by an inference (network or local, with a reply): the calls minus cache
    /// hits, rules and replay answers and failed calls. What `ait_call_s` averages over.
    pub inference_calls: u64,
    /// AIT per call: mean wall time of those calls, in s; `None` (`null`) when there were none
    /// (a `rules`, `replay` or fully cached run).
    pub ait_call_s: Option<f64>,
    /// Decision rounds, what `ait_round_s` averages over.
    pub decision_rounds: u64,
    /// AIT per decision round: mean wall time of a round (every call of both stages, the role
    /// choice and the fallbacks), in s; `None` without rounds.
    pub ait_round_s: Option<f64>,
}

impl Ait {
    /// The AIT of calls taking `inference_ms` and rounds taking `rounds_ms` (both in ms).
    pub fn of(inference_ms: &[f64], rounds_ms: &[f64]) -> Self {
        Self {
            inference_calls: inference_ms.len() as u64,
            ait_call_s: mean(inference_ms).map(|ms| ms / 1e3),
            decision_rounds: rounds_ms.len() as u64,
            ait_round_s: mean(rounds_ms).map(|ms| ms / 1e3),
        }
    }
}

impl Ait {
    /// The line `rally eval` prints under its table.
    pub fn render(&self) -> String {
        // Rules rounds take microseconds: small values with 4 significant digits, as the table.
        let secs = |v: Option<f64>| match v {
            None => "n/a".to_string(),
            Some(v) if v != 0.0 && v.abs() < 0.01 => format!("{v:.3e} s"),
            Some(v) => format!("{v:.3} s"),
        };
        format!(
            "llm AIT {} per inference call ({} calls; cache hits, rules and replay answers not counted) | {} per decision round\n",
            secs(self.ait_call_s),
            self.inference_calls,
            secs(self.ait_round_s)
        )
    }
}

/// MF: what the `local` backend's model holds in memory (`llm.json` field `memory`; absent for
/// the other backends, which hold no model).
#[derive(Clone, Debug, Default, PartialEq, Serialize)]
pub struct Footprint {
    /// The weights as llama.cpp holds them (every tensor in the file's type,
    /// `llama_model_size`), in bytes.
    pub weights_bytes: u64,
    /// The F16 K and V caches the context allocates, every layer: `llm.local.context` cells for
    /// each of the `llm.local.sequences` batch slots and the 4 cached prompt prefixes, in bytes.
    pub kv_cache_bytes: u64,
    /// The KV cells the cache is counted at.
    pub context: usize,
    /// `(weights_bytes + kv_cache_bytes) / 10^6`: the model's resident size computed from the
    /// loaded tensors, in MB (the paper's MF, in MB).
    pub model_mb: f64,
    /// Growth of the process's resident set (Linux `VmRSS`) across the model load, in MB:
    /// measured, so it also holds llama.cpp's compute buffers and the KV cache (allocated and
    /// cleared at load), and counts the memory-mapped weights as their pages are read; `None`
    /// where `/proc` cannot be read.
    pub rss_growth_mb: Option<f64>,
}

impl Footprint {
    /// The footprint of `weights_bytes` of weights and a `kv_cache_bytes` cache at `context`,
    /// with the measured RSS growth.
    pub fn new(weights_bytes: u64, kv_cache_bytes: u64, context: usize, rss_growth_mb: Option<f64>) -> Self {
        Self {
            weights_bytes,
            kv_cache_bytes,
            context,
            model_mb: (weights_bytes + kv_cache_bytes) as f64 / MB,
            rss_growth_mb,
        }
    }
}

impl Footprint {
    /// The line `rally eval` prints under its table.
    pub fn render(&self) -> String {
        let mb = |b: u64| b as f64 / MB;
        let rss = self.rss_growth_mb.map_or_else(|| "n/a".to_string(), |v| format!("{v:.1} MB"));
        format!(
            "llm memory: model {:.1} MB (weights {:.1} MB + KV cache {:.1} MB at {} tokens) | RSS growth at load {rss}\n",
            self.model_mb,
            mb(self.weights_bytes),
            mb(self.kv_cache_bytes),
            self.context
        )
    }
}

/// The process's resident set size, in bytes (the `VmRSS` line of `/proc/self/status`, which
/// gives kB and so needs no page size); `None` off Linux or when it cannot be read.
// Used by the `local` backend only.
#[cfg_attr(not(feature = "local-llm"), allow(dead_code))]
pub fn rss_bytes() -> Option<u64> {
    let status = std::fs::read_to_string("/proc/self/status").ok()?;
    vm_rss(&status)
}

/// The `VmRSS:  N kB` line of a `/proc/PID/status` text, in bytes.
// Used by the `local` backend only.
#[cfg_attr(not(feature = "local-llm"), allow(dead_code))]
fn vm_rss(status: &str) -> Option<u64> {
    let line = status.lines().find_map(|l| l.strip_prefix("VmRSS:"))?;
    let mut words = line.split_whitespace();
    let kb: u64 = words.next()?.parse().ok()?;
    (words.next() == Some("kB")).then_some(kb * 1024)
}

/// The RSS growth from `before` to now, in MB (negative when the process shrank).
// Used by the `local` backend only.
#[cfg_attr(not(feature = "local-llm"), allow(dead_code))]
pub fn rss_growth_mb(before: Option<u64>) -> Option<f64> {
    Some((rss_bytes()? as f64 - before? as f64) / MB)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::llm::CallError;

    fn answered(source: Source, ms: f64) -> Answer {
        Answer { latency_ms: ms, ..Answer::text("I recommend going to target [0, 8].".into(), source) }
    }

    #[test]
    fn ait_averages_inference_calls_only() {
        let mut a = Answers::default();
        for ans in [
            answered(Source::Network, 1200.0),
            answered(Source::Local, 300.0),
            answered(Source::Network, 600.0),
            // No inference: a cache hit, a rules answer, a replayed one, and a failed call.
            answered(Source::Cache, 0.4),
            answered(Source::Rules, 0.0),
            answered(Source::Replay, 0.0),
            Answer { latency_ms: 30_000.0, ..Answer::failed(CallError::Late, Source::Network) },
        ] {
            a.count(&ans);
        }
        assert_eq!(a.inference_ms, vec![1200.0, 300.0, 600.0]);
        assert_eq!((a.rules, a.replay), (1, 1));
        let ait = Ait::of(&a.inference_ms, &[2000.0, 1000.0]);
        // (1.2 + 0.3 + 0.6) / 3 s per call; (2 + 1) / 2 s per round.
        assert_eq!(ait.inference_calls, 3);
        assert!((ait.ait_call_s.unwrap() - 0.7).abs() < 1e-12, "{ait:?}");
        assert_eq!((ait.decision_rounds, ait.ait_round_s), (2, Some(1.5)));
        let mut b = a.clone();
        b.merge(&a);
        assert_eq!((b.inference_ms.len(), b.rules, b.replay), (6, 2, 2));
    }

    #[test]
    fn no_inference_call_has_no_call_ait() {
        let ait = Ait::of(&[], &[4.0]);
        assert_eq!((ait.inference_calls, ait.ait_call_s), (0, None));
        assert_eq!(ait.ait_round_s, Some(0.004));
        assert_eq!(Ait::of(&[], &[]).ait_round_s, None);
        assert!(ait.render().starts_with("llm AIT n/a per inference call (0 calls;"), "{}", ait.render());
        assert!(ait.render().contains("| 4.000e-3 s per decision round"), "{}", ait.render());
        let slow = Ait::of(&[1500.0], &[3000.0]).render();
        assert!(
            slow.starts_with("llm AIT 1.500 s per inference call (1 calls;")
                && slow.contains("| 3.000 s per"),
            "{slow}"
        );
    }

    #[test]
    fn a_summary_pools_the_calls_and_a_rules_run_has_no_call_ait_and_no_memory() {
        use crate::llm::{LlmStats, LlmSummary};
        // Rules answers only: what `--llm rules` gives.
        let mut rules = LlmStats { rounds_ms: vec![2.0, 4.0], ..LlmStats::default() };
        for _ in 0..8 {
            rules.answers.count(&answered(Source::Rules, 0.0));
        }
        let s = LlmSummary::of([&rules, &rules]);
        assert_eq!((s.ait.inference_calls, s.ait.ait_call_s, s.rules_answers), (0, None, 16));
        assert_eq!((s.ait.decision_rounds, s.ait.ait_round_s), (4, Some(0.003)));
        let json = serde_json::to_value(&s).unwrap();
        assert!(json.get("memory").is_none(), "absent, not 0: {json}");
        assert!(json["ait_call_s"].is_null() && json["inference_calls"] == 0, "{json}");
        assert_eq!(json["ait_round_s"], 0.003);
        // Pooled over the calls: (100 + 200 + 600) / 3 ms, though the episodes' means are 150 and 600.
        let ep = |ms: &[f64]| {
            let mut e =
                LlmStats { footprint: Some(Footprint::new(10, 5, 64, Some(1.0))), ..LlmStats::default() };
            ms.iter().for_each(|&m| e.answers.count(&answered(Source::Local, m)));
            e
        };
        let s = LlmSummary::of([&ep(&[100.0, 200.0]), &ep(&[600.0])]);
        assert_eq!(s.ait.inference_calls, 3);
        assert!((s.ait.ait_call_s.unwrap() - 0.3).abs() < 1e-12, "{:?}", s.ait);
        assert_eq!(s.memory.as_ref().map(|m| m.weights_bytes + m.kv_cache_bytes), Some(15));
        assert!(s.render().contains("llm memory: model 0.0 MB"), "{}", s.render());
    }

    #[test]
    fn rss_reads_vm_rss_in_kb() {
        let status = "Name:\trally\nVmPeak:\t  9000 kB\nVmRSS:\t    2048 kB\nThreads:\t3\n";
        assert_eq!(vm_rss(status), Some(2048 * 1024));
        assert_eq!(vm_rss("VmRSS: 12 pages\n"), None);
        assert_eq!(vm_rss("Name: x\n"), None);
        // The live figure (other tests allocate and free beside this one: only its presence).
        if cfg!(target_os = "linux") {
            assert!(rss_bytes().is_some_and(|b| b > 0));
            assert!(rss_growth_mb(rss_bytes()).is_some());
        }
        assert_eq!(rss_growth_mb(None), None);
    }

    #[test]
    fn footprint_adds_weights_and_cache() {
        let f = Footprint::new(3_000_000, 500_000, 2048, None);
        assert_eq!(f.model_mb, 3.5);
        let json = serde_json::to_value(&f).unwrap();
        assert_eq!(json["rss_growth_mb"], serde_json::Value::Null);
        assert_eq!(json["kv_cache_bytes"], 500_000);
        assert_eq!(
            f.render(),
            "llm memory: model 3.5 MB (weights 3.0 MB + KV cache 0.5 MB at 2048 tokens) | RSS growth at load n/a\n"
        );
    }
}
