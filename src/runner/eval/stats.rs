//! Statistics over the episodes of an evaluation: per metric, the mean, sample standard deviation,
//! 95% confidence interval of the mean (Student's t with n - 1 degrees of freedom), min and max.
//!
//! The metrics are read from [`EpisodeResult`]s in a fixed order ([`METRICS`]), so a summary is a
//! pure function of the results and identical for identical results.
//!
//! A metric that cannot be negative (a count, a time, a distance) or lies in [0, 1] (a
//! probability) has its interval intersected with that support ([`support`]): the true mean
//! lies there, so the clipped interval covers it at least as often as the t interval does, and
//! a count is never reported with a negative bound.

use serde::{Deserialize, Serialize};
use statrs::distribution::{ContinuousCDF, StudentsT};

use crate::runner::run::episode::EpisodeResult;

/// The metrics summarised for every evaluation, in table order, with what each one is.
pub const METRICS: &[(&str, &str)] = &[
    (
        "reward",
        "the episode return: weighted reward R, summed over the decision windows of each window's mean step (reward.episode_return)",
    ),
    ("reward_per_agent", "the return per UAV, reward / N (CIHRL's R_H / N)"),
    ("formation", "formation term F, summed as the return (>= 0)"),
    ("navigation", "navigation term N, in m, summed as the return"),
    ("completion", "completion term C, summed as the return"),
    ("enemy", "enemy term E, summed as the return (by default the share of the agents in danger)"),
    ("collision", "collision term K, summed as the return"),
    ("r_formation", "the formation part of the return, -w_f F"),
    ("r_navigation", "the navigation part of the return, -w_n N (CIHRL's R_n)"),
    ("r_completion", "the completion part of the return, +w_tc C (CIHRL's R_t)"),
    ("r_enemy", "the enemy part of the return, -w_e E (CIHRL's R_e)"),
    ("r_collision", "the collision part of the return, -w_c K"),
    ("targets_completed", "targets whose urgency reached 0"),
    ("coverage_steps", "target-steps with an active target covered"),
    ("collisions", "UAV contacts with obstacles, walls or UAVs"),
    ("pursuer_contacts", "UAV contacts with the pursuer"),
    ("min_separation", "smallest UAV-UAV centre distance, in m"),
    ("min_obstacle_gap", "smallest UAV-obstacle free distance, in m"),
    ("min_wall_gap", "smallest UAV-wall free distance, in m"),
    ("threat_time", "agent-seconds within the pursuer's enemy radius, summed over the UAVs, in s"),
    (
        "danger_time",
        "CIHRL's E: time within the pursuer's enemy radius as reward.danger_time says, the swarm's total (= threat_time, the default) or per UAV (threat_time / N), in s",
    ),
    (
        "formation_time",
        "seconds per UAV in a stable formation (>= C_min members, Hausdorff error < 1 m), in s",
    ),
    ("collision_probability", "share of the UAVs that touched an obstacle, wall or UAV at least once"),
    ("goal_changes", "final goals that differed from the initial intent"),
    ("goal_switches", "final goals that differed from the goal flown to before the round (after round 1)"),
    ("interventions", "agent-steps where the safety filter changed the command"),
    ("qp_solves", "agent-steps where clarabel solved the safety QP"),
    (
        "safety_fallbacks",
        "agent-steps braked by the safety filter: failed or infeasible solves, non-finite commands",
    ),
    ("max_tilt_deg", "largest quadrotor tilt, in deg (0 for the point mass, whose table leaves it out)"),
    ("max_altitude_error", "largest quadrotor altitude error, in m (0 for the point mass, left out there)"),
    (
        "rms_accel_error",
        "RMS error tracking the commanded acceleration, in m/s^2 (0 for the point mass, left out there)",
    ),
    ("llm_calls", "LLM calls (answered by any backend)"),
    ("llm_illegal", "LLM answers without a legal goal of G"),
    ("llm_failed", "LLM calls without an answer (timeouts, errors, empty choices)"),
    ("llm_fallbacks", "final goals set by a role fallback, plus unusable stage-1 intents"),
    ("llm_tokens", "LLM prompt plus completion tokens"),
];

/// The run-dependent rows of an LLM evaluation (`runner/eval/run_metrics.rs` computes them), in table
/// order, with what each one is: printed under the table and kept in `llm.json`, never in
/// `results.json`.
pub const RUN_METRICS: &[(&str, &str)] = &[
    (
        "llm_ait_call_s",
        "AIT per call: mean wall time of an LLM call answered by an inference (network or local), in s; cache hits, rules and replay answers and failed calls are not inferences (per episode, over the episodes with one; llm.json's ait_call_s pools the calls)",
    ),
    (
        "llm_ait_round_s",
        "AIT per decision round: mean wall time of a decision round, every call included, in s",
    ),
    (
        "llm_model_mb",
        "the local model in memory: its weights as llama.cpp holds them plus its KV cache of (llm.local.sequences + 4) x llm.local.context cells, in MB (one value per run; --llm local only)",
    ),
    (
        "llm_rss_growth_mb",
        "the process's resident-set growth across the local model's load, in MB (one value per run; --llm local on Linux only)",
    ),
];

/// The metrics of [`METRICS`] that only the quadrotor model has (all 0 for the point mass):
/// `rally eval`'s table leaves them out of a point-mass run (results.json keeps them).
pub const QUADROTOR_METRICS: [&str; 3] = ["max_tilt_deg", "max_altitude_error", "rms_accel_error"];

/// The range a metric's values (and so its mean) can take: [0, 1] for probabilities, [0, inf)
/// for counts, times, distances and sizes, the whole line for returns, signed reward parts and
/// the RSS growth. Also for the run-dependent rows ([`RUN_METRICS`]).
pub fn support(metric: &str) -> (f64, f64) {
    const SIGNED: &[&str] = &[
        "reward",
        "reward_per_agent",
        "formation",
        "r_formation",
        "r_navigation",
        "r_completion",
        "r_enemy",
        "r_collision",
        "llm_rss_growth_mb",
    ];
    let known = METRICS.iter().chain(RUN_METRICS).any(|(m, _)| *m == metric);
    if metric == "collision_probability" {
        (0.0, 1.0)
    } else if SIGNED.contains(&metric) || !known {
        (f64::NEG_INFINITY, f64::INFINITY)
    } else {
        (0.0, f64::INFINITY)
    }
}

/// The value of every metric of [`METRICS`] for one episode, in the same order.
pub fn metric_values(r: &EpisodeResult) -> [f64; METRICS.len()] {
    // Per-UAV figures of a result without its agent count (files of older versions) stay finite.
    let n = r.agents.max(1) as f64;
    [
        r.reward,
        r.reward / n,
        r.terms.formation,
        r.terms.navigation,
        r.terms.completion,
        r.terms.enemy,
        r.terms.collision,
        -r.weighted.formation,
        -r.weighted.navigation,
        r.weighted.completion,
        -r.weighted.enemy,
        -r.weighted.collision,
        r.info.targets_completed as f64,
        r.info.coverage_steps as f64,
        r.info.collisions as f64,
        r.info.pursuer_contacts as f64,
        r.info.min_separation,
        r.info.min_obstacle_gap,
        r.info.min_wall_gap,
        r.info.threat_time,
        r.info.danger_time.unwrap_or(r.info.threat_time / n),
        r.info.formation_time / n,
        r.info.collided_uavs as f64 / n,
        r.goal_changes as f64,
        r.goal_switches as f64,
        r.info.safety.interventions as f64,
        r.info.safety.solves as f64,
        (r.info.safety.infeasible + r.info.safety.invalid_commands) as f64,
        r.info.low_level.max_tilt_deg,
        r.info.low_level.max_altitude_error,
        r.info.low_level.rms_accel_error,
        r.llm.calls as f64,
        r.llm.illegal as f64,
        r.llm.failed as f64,
        r.llm.total_fallbacks() as f64,
        (r.llm.prompt_tokens + r.llm.completion_tokens) as f64,
    ]
}

/// One metric summarised over the episodes of an evaluation.
///
/// `std` and the confidence bounds are `None` (JSON `null`) when they are undefined, i.e. for a
/// single episode.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct MetricSummary {
    /// Metric name, one of [`METRICS`].
    pub metric: String,
    /// Sample mean.
    pub mean: f64,
    /// Sample standard deviation (divisor n - 1).
    pub std: Option<f64>,
    /// Lower bound of the 95% confidence interval of the mean.
    pub ci95_low: Option<f64>,
    /// Upper bound of the 95% confidence interval of the mean.
    pub ci95_high: Option<f64>,
    /// Smallest value.
    pub min: f64,
    /// Largest value.
    pub max: f64,
}

impl MetricSummary {
    /// Summarises `values` (at least one; an empty slice gives NaN mean and infinite bounds).
    pub fn of(metric: &str, values: &[f64]) -> Self {
        let n = values.len();
        let mean = values.iter().sum::<f64>() / n as f64;
        let min = values.iter().copied().fold(f64::INFINITY, f64::min);
        let max = values.iter().copied().fold(f64::NEG_INFINITY, f64::max);
        let (std, half) = if n >= 2 {
            let var = values.iter().map(|v| (v - mean).powi(2)).sum::<f64>() / (n - 1) as f64;
            let std = var.sqrt();
            (Some(std), Some(t_quantile_975(n - 1) * std / (n as f64).sqrt()))
        } else {
            (None, None)
        };
        Self {
            metric: metric.to_string(),
            mean,
            std,
            ci95_low: half.map(|h| mean - h),
            ci95_high: half.map(|h| mean + h),
            min,
            max,
        }
    }

    /// [`MetricSummary::of`] with the interval intersected with `[lo, hi]`, the values' support.
    pub fn of_within(metric: &str, values: &[f64], (lo, hi): (f64, f64)) -> Self {
        let mut s = Self::of(metric, values);
        s.ci95_low = s.ci95_low.map(|v| v.clamp(lo, hi));
        s.ci95_high = s.ci95_high.map(|v| v.clamp(lo, hi));
        s
    }

    /// Half the width of the confidence interval, when it is defined.
    pub fn ci95_half_width(&self) -> Option<f64> {
        Some((self.ci95_high? - self.ci95_low?) / 2.0)
    }
}

/// The 0.975 quantile of Student's t with `dof` degrees of freedom (>= 1).
fn t_quantile_975(dof: usize) -> f64 {
    // `new` only fails for a non-positive scale or freedom, which `dof >= 1` rules out.
    StudentsT::new(0.0, 1.0, dof as f64).map_or(f64::NAN, |t| t.inverse_cdf(0.975))
}

/// Summarises every metric of [`METRICS`] over `results`.
pub fn summarize(results: &[EpisodeResult]) -> Vec<MetricSummary> {
    let rows: Vec<[f64; METRICS.len()]> = results.iter().map(metric_values).collect();
    METRICS
        .iter()
        .enumerate()
        .map(|(m, (name, _))| {
            let column: Vec<f64> = rows.iter().map(|row| row[m]).collect();
            MetricSummary::of_within(name, &column, support(name))
        })
        .collect()
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn t_quantiles_match_the_printed_tables() {
        // Two-sided 95%: t_{0.975} for 1, 2, 29 dof and the normal limit.
        assert!((t_quantile_975(1) - 12.706).abs() < 1e-3);
        assert!((t_quantile_975(2) - 4.303).abs() < 1e-3);
        assert!((t_quantile_975(29) - 2.045).abs() < 1e-3);
        assert!((t_quantile_975(100_000) - 1.960).abs() < 1e-3);
    }

    #[test]
    fn summary_by_hand() {
        let s = MetricSummary::of("x", &[1.0, 2.0, 3.0, 4.0]);
        assert_eq!(s.mean, 2.5);
        let std = (5.0f64 / 3.0).sqrt();
        assert!((s.std.unwrap() - std).abs() < 1e-12);
        let half = 3.182446 * std / 2.0;
        assert!((s.ci95_half_width().unwrap() - half).abs() < 1e-5);
        assert_eq!((s.min, s.max), (1.0, 4.0));
    }

    #[test]
    fn a_count_s_interval_stays_within_its_support() {
        // 29 zeros and one 3: mean 0.1, std 0.5477, t interval 0.1 -+ 2.045 x 0.1 = [-0.1045, 0.3045].
        let mut v = vec![0.0; 29];
        v.push(3.0);
        let t = MetricSummary::of("collisions", &v);
        assert!((t.ci95_low.unwrap() + 0.1045).abs() < 1e-3, "{t:?}");
        let s = MetricSummary::of_within("collisions", &v, support("collisions"));
        assert_eq!(s.ci95_low, Some(0.0));
        assert_eq!(s.ci95_high, t.ci95_high);
        assert_eq!((s.mean, s.std), (t.mean, t.std));
        // A probability stays within [0, 1]; a return is not clipped.
        assert_eq!(support("collision_probability"), (0.0, 1.0));
        assert_eq!(support("reward").0, f64::NEG_INFINITY);
        // summarize clips by the same support: collisions 0 and 3 have a t interval reaching
        // 1.5 - 12.706 x 1.5 below 0; the return of -1 and -4 is not clipped.
        let mut hit = EpisodeResult { seed: 1, reward: -4.0, ..EpisodeResult::default() };
        hit.info.collisions = 3;
        let summary = summarize(&[EpisodeResult { reward: -1.0, ..EpisodeResult::default() }, hit]);
        let of = |name: &str| summary.iter().find(|m| m.metric == name).unwrap();
        assert_eq!(of("collisions").ci95_low, Some(0.0));
        assert!(of("reward").ci95_high.unwrap() > 0.0, "the return's bound is not clipped");
    }

    #[test]
    fn one_episode_has_no_spread() {
        let s = MetricSummary::of("x", &[7.0]);
        assert_eq!((s.mean, s.min, s.max), (7.0, 7.0, 7.0));
        assert_eq!((s.std, s.ci95_low, s.ci95_high), (None, None, None));
    }

    #[test]
    fn every_metric_is_summarised_in_order() {
        let results = vec![EpisodeResult { seed: 3, reward: -2.0, ..EpisodeResult::default() }; 2];
        let summary = summarize(&results);
        let names: Vec<&str> = summary.iter().map(|s| s.metric.as_str()).collect();
        let expected: Vec<&str> = METRICS.iter().map(|m| m.0).collect();
        assert_eq!(names, expected);
        assert_eq!(summary[0].mean, -2.0);
        assert_eq!(summary[0].std, Some(0.0));
    }
}
