//! Sharding for batch schedulers: [`Shard`] (`--shard K/N`) deterministically partitions the work
//! items of a run (episodes of an evaluation; (arm, seed) pairs of an experiment) into N disjoint
//! parts, and [`merge_reports`] puts the shards' reports back together into exactly the report
//! an unsharded run gives.
//!
//! Item `i` of a run's canonical order belongs to shard `i mod N` (round-robin): it needs nothing
//! but the item's index, so every job of a Slurm array computes its share alone, and neighbouring
//! items (often of similar cost) spread over all shards.

use std::fmt;
use std::str::FromStr;

use serde::{Deserialize, Serialize};

use super::report::EvalReport;
use super::stats::summarize;
use crate::runner::run::episode::EpisodeResult;

/// Shard `index` of `count` (0-based: `--shard 0/4` .. `--shard 3/4`).
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash, Serialize, Deserialize)]
pub struct Shard {
    /// Which part, in `0..count`.
    pub index: usize,
    /// How many parts, at least 1.
    pub count: usize,
}

/// Why a shard spec or a set of shard reports is unusable.
#[derive(Clone, Debug, PartialEq, Eq, thiserror::Error)]
pub enum ShardError {
    /// The text is not `K/N` with `0 <= K < N`.
    #[error("`{0}` is not a shard K/N with 0 <= K < N (e.g. 0/4)")]
    Spec(String),
    /// Nothing to merge.
    #[error("no shard results to merge")]
    Empty,
    /// Two reports come from different runs.
    #[error("shard results differ in {what}: {a} vs {b}")]
    Mismatch {
        /// The field that differs.
        what: &'static str,
        /// Its value in the first report.
        a: String,
        /// Its value in the other.
        b: String,
    },
    /// An episode appears in more than one shard.
    #[error("episode {0} appears in more than one shard")]
    Duplicate(usize),
    /// An episode is missing from every shard.
    #[error("episode {missing} of {total} is in none of the shards (a shard is missing?)")]
    Missing {
        /// The first missing episode index.
        missing: usize,
        /// Episodes the run should have.
        total: usize,
    },
    /// An episode's seed is not `seed + k` for any `k` of the run.
    #[error("episode seed {seed} is not one of the run's seeds {base}..{base}+{total}")]
    Foreign {
        /// The stray seed.
        seed: u64,
        /// The run's base seed.
        base: u64,
        /// Episodes the run should have.
        total: usize,
    },
}

impl Shard {
    /// The whole run as one shard.
    pub const ALL: Shard = Shard { index: 0, count: 1 };

    /// Shard `index` of `count`, if `index < count`.
    pub fn new(index: usize, count: usize) -> Option<Self> {
        (index < count).then_some(Self { index, count })
    }

    /// Whether item `i` (in the run's canonical order) belongs to this shard.
    pub fn owns(&self, i: usize) -> bool {
        i % self.count.max(1) == self.index
    }

    /// The items of `0..total` that belong to this shard, in increasing order.
    pub fn indices(self, total: usize) -> impl Iterator<Item = usize> {
        (self.index..total).step_by(self.count.max(1))
    }

    /// The items of `items` that belong to this shard, in their order.
    pub fn select<T>(self, items: &[T]) -> impl Iterator<Item = &T> {
        self.indices(items.len()).map(move |i| &items[i])
    }

    /// True for [`Shard::ALL`] (or any 1-way split).
    pub fn is_all(&self) -> bool {
        self.count <= 1
    }
}

impl Default for Shard {
    fn default() -> Self {
        Self::ALL
    }
}

impl fmt::Display for Shard {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        write!(f, "{}/{}", self.index, self.count)
    }
}

impl FromStr for Shard {
    type Err = ShardError;

    fn from_str(s: &str) -> Result<Self, Self::Err> {
        let bad = || ShardError::Spec(s.to_string());
        let (k, n) = s.trim().split_once('/').ok_or_else(bad)?;
        let k: usize = k.trim().parse().map_err(|_| bad())?;
        let n: usize = n.trim().parse().map_err(|_| bad())?;
        Shard::new(k, n).ok_or_else(bad)
    }
}

/// Combines the reports of the shards of one evaluation (any order) into the report of the
/// unsharded run of `total` episodes: every episode exactly once, in episode order, and the
/// summary recomputed over all of them.
///
/// Fails, naming the problem, when the reports come from different runs (policy, agents, seed,
/// steps, config hash), an episode appears twice, or one is missing.
pub fn merge_reports(reports: &[EvalReport], total: usize) -> Result<EvalReport, ShardError> {
    let first = reports.first().ok_or(ShardError::Empty)?;
    for r in &reports[1..] {
        let same = |what: &'static str, a: String, b: String| {
            if a == b { Ok(()) } else { Err(ShardError::Mismatch { what, a, b }) }
        };
        same("config hash", first.config_hash.clone(), r.config_hash.clone())?;
        same("policy", first.policy.clone(), r.policy.clone())?;
        same("agents", first.agents.to_string(), r.agents.to_string())?;
        same("seed", first.seed.to_string(), r.seed.to_string())?;
        same("steps", first.steps.to_string(), r.steps.to_string())?;
    }
    let base = first.seed;
    let mut slots: Vec<Option<&EpisodeResult>> = vec![None; total];
    for e in reports.iter().flat_map(|r| &r.episodes) {
        let k = e.seed.wrapping_sub(base);
        let slot = usize::try_from(k).ok().and_then(|k| slots.get_mut(k));
        let Some(slot) = slot else {
            return Err(ShardError::Foreign { seed: e.seed, base, total });
        };
        if slot.replace(e).is_some() {
            return Err(ShardError::Duplicate(k as usize));
        }
    }
    let episodes: Vec<EpisodeResult> = slots
        .iter()
        .enumerate()
        .map(|(k, e)| e.cloned().ok_or(ShardError::Missing { missing: k, total }))
        .collect::<Result<_, _>>()?;
    Ok(EvalReport {
        policy: first.policy.clone(),
        agents: first.agents,
        episode_count: total,
        seed: base,
        steps: first.steps,
        config_hash: first.config_hash.clone(),
        wall_seconds: reports.iter().map(|r| r.wall_seconds).sum(),
        threads: reports.iter().map(|r| r.threads).max().unwrap_or(1),
        logs: reports.iter().flat_map(|r| r.logs.iter().cloned()).collect(),
        summary: summarize(&episodes),
        episodes,
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn shards_partition_the_items_exactly_once() {
        for n in 1..6 {
            let mut seen = vec![0usize; 23];
            for k in 0..n {
                let s = Shard::new(k, n).unwrap();
                let got: Vec<usize> = s.indices(23).collect();
                assert!(got.iter().all(|&i| s.owns(i)));
                assert_eq!(got.len(), (0..23).filter(|&i| s.owns(i)).count());
                for i in got {
                    seen[i] += 1;
                }
            }
            assert!(seen.iter().all(|&c| c == 1), "{n} shards: {seen:?}");
        }
        // By hand: 10 items in 3 shards.
        let s1: Vec<usize> = Shard::new(1, 3).unwrap().indices(10).collect();
        assert_eq!(s1, vec![1, 4, 7]);
        let pairs = ["a0", "a1", "b0", "b1", "c0"];
        let s0: Vec<&&str> = Shard::new(0, 2).unwrap().select(&pairs).collect();
        assert_eq!(s0, vec![&"a0", &"b0", &"c0"]);
    }

    #[test]
    fn shard_specs_parse_and_bad_ones_say_why() {
        assert_eq!("2/4".parse::<Shard>().unwrap(), Shard { index: 2, count: 4 });
        assert_eq!(" 0 / 1 ".parse::<Shard>().unwrap(), Shard::ALL);
        for bad in ["4/4", "1/0", "x/2", "3", "-1/2", ""] {
            let err = bad.parse::<Shard>().unwrap_err().to_string();
            assert!(err.contains("K/N"), "{bad}: {err}");
        }
        assert_eq!(Shard::new(3, 4).unwrap().to_string(), "3/4");
    }

    fn report(seeds: &[u64]) -> EvalReport {
        let episodes: Vec<EpisodeResult> = seeds
            .iter()
            .map(|&seed| EpisodeResult { seed, reward: -(seed as f64) * 1.5, ..EpisodeResult::default() })
            .collect();
        EvalReport {
            policy: "rules".into(),
            agents: 8,
            episode_count: episodes.len(),
            seed: 10,
            steps: 100,
            config_hash: "h".into(),
            wall_seconds: 0.0,
            threads: 1,
            logs: Vec::new(),
            summary: summarize(&episodes),
            episodes,
        }
    }

    #[test]
    fn merged_shards_equal_the_whole_run() {
        let whole = report(&[10, 11, 12, 13, 14]);
        let merged = merge_reports(&[report(&[11, 13]), report(&[10, 12, 14])], 5).unwrap();
        assert_eq!(serde_json::to_string(&merged).unwrap(), serde_json::to_string(&whole).unwrap());
    }

    #[test]
    fn merge_refuses_gaps_duplicates_and_other_runs() {
        let missing = merge_reports(&[report(&[10, 12])], 3).unwrap_err();
        assert_eq!(missing, ShardError::Missing { missing: 1, total: 3 });
        let dup = merge_reports(&[report(&[10, 11]), report(&[11])], 2).unwrap_err();
        assert_eq!(dup, ShardError::Duplicate(1));
        let stray = merge_reports(&[report(&[10, 99])], 2).unwrap_err();
        assert!(matches!(stray, ShardError::Foreign { seed: 99, .. }), "{stray}");
        let mut other = report(&[11]);
        other.config_hash = "other".into();
        let err = merge_reports(&[report(&[10]), other], 2).unwrap_err().to_string();
        assert!(err.contains("config hash"), "{err}");
        assert_eq!(merge_reports(&[], 2).unwrap_err(), ShardError::Empty);
    }
}
