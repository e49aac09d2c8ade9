//! The statistics of a sweep: per arm and metric the mean, std, 95% CI of the mean, median and
//! IQR; per arm the paired differences against the baseline on the shared seeds (common random
//! numbers make the pairs), with the CI of the mean difference; and the markdown report. A
//! training sweep's "seeds" are its training runs and its report also holds every run's metrics
//! rows and the arms' mean learning curves.

use std::collections::{BTreeMap, BTreeSet};
use std::fmt::Write;

use serde::Serialize;

use crate::math::quantile;
use crate::runner::{METRICS, MetricSummary, QMetricsRow, support};

use super::learning::{CURVE_COLUMNS, LearningCurve};
use super::spec::TRAIN_METRICS;

/// One metric of one arm.
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct ArmMetric {
    /// Mean, std, 95% CI of the mean, min, max.
    #[serde(flatten)]
    pub summary: MetricSummary,
    /// Median (linear interpolation between order statistics, numpy's default).
    pub median: f64,
    /// First quartile.
    pub q1: f64,
    /// Third quartile.
    pub q3: f64,
}

impl ArmMetric {
    /// Summarises `values` (at least one).
    pub fn of(metric: &str, values: &[f64]) -> Self {
        let mut sorted = values.to_vec();
        sorted.sort_by(f64::total_cmp);
        Self {
            summary: MetricSummary::of_within(metric, values, support(metric)),
            median: quantile(&sorted, 0.5),
            q1: quantile(&sorted, 0.25),
            q3: quantile(&sorted, 0.75),
        }
    }

    /// q3 - q1.
    pub fn iqr(&self) -> f64 {
        self.q3 - self.q1
    }
}

/// One arm's raw results: name, config hash, and (seed, metric values) in seed order.
pub type ArmRows = (String, String, Vec<(u64, BTreeMap<String, f64>)>);

/// One arm's results.
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct ArmReport {
    /// The arm's name.
    pub name: String,
    /// What the arm computes (its config hash, seed and episode count aside).
    pub config_hash: String,
    /// The seeds run, in order.
    pub seeds: Vec<u64>,
    /// The report's metrics, in report order.
    pub metrics: Vec<ArmMetric>,
    /// Every episode's value of every metric, in seed order.
    pub values: BTreeMap<String, Vec<f64>>,
}

/// An arm minus the baseline on one metric, paired by seed.
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct PairedDiff {
    /// The arm.
    pub arm: String,
    /// The baseline arm.
    pub baseline: String,
    /// The summary of the per-seed differences (arm - baseline): its mean and 95% CI.
    #[serde(flatten)]
    pub diff: MetricSummary,
    /// Pairs compared.
    pub pairs: usize,
}

/// What `results.json` of an experiment holds.
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct ExperimentReport {
    /// The experiment's name.
    pub name: String,
    /// Its description.
    pub description: String,
    /// The baseline arm of the paired differences.
    pub baseline: String,
    /// Every arm, in declaration order.
    pub arms: Vec<ArmReport>,
    /// Every other arm against the baseline, per metric.
    pub paired: Vec<PairedDiff>,
    /// Training sweeps: every run with its metrics rows (absent for evaluation sweeps).
    #[serde(skip_serializing_if = "Vec::is_empty")]
    pub runs: Vec<TrainRun>,
    /// Training sweeps: per arm, the mean learning curves over its runs with 95% CIs.
    #[serde(skip_serializing_if = "Vec::is_empty")]
    pub curves: Vec<LearningCurve>,
    /// Arms' metrics against published values (`[arms.reference]`), in declaration order.
    #[serde(skip_serializing_if = "Vec::is_empty")]
    pub references: Vec<Reference>,
}

/// One arm's metric against a published value.
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct Reference {
    /// The arm.
    pub arm: String,
    /// The metric.
    pub metric: String,
    /// The published value.
    pub published: f64,
    /// The arm's mean, with its 95% CI.
    #[serde(flatten)]
    pub measured: MetricSummary,
    /// measured mean / published value.
    pub ratio: f64,
}

impl ExperimentReport {
    /// Builds the report from each arm's (seed, metric values) rows, in seed order.
    pub fn build(
        name: &str,
        description: &str,
        baseline: &str,
        metrics: &[String],
        arms: Vec<ArmRows>,
    ) -> Self {
        let arms: Vec<ArmReport> = arms
            .into_iter()
            .map(|(arm, config_hash, rows)| {
                let values: BTreeMap<String, Vec<f64>> = metrics
                    .iter()
                    .map(|m| {
                        (m.clone(), rows.iter().map(|(_, v)| v.get(m).copied().unwrap_or(f64::NAN)).collect())
                    })
                    .collect();
                ArmReport {
                    name: arm,
                    config_hash,
                    seeds: rows.iter().map(|(s, _)| *s).collect(),
                    metrics: metrics.iter().map(|m| ArmMetric::of(m, &values[m])).collect(),
                    values,
                }
            })
            .collect();
        let paired = match arms.iter().find(|a| a.name == baseline) {
            Some(base) => {
                arms.iter().filter(|a| a.name != baseline).flat_map(|a| paired(a, base, metrics)).collect()
            }
            None => Vec::new(),
        };
        Self {
            name: name.to_string(),
            description: description.to_string(),
            baseline: baseline.into(),
            arms,
            paired,
            runs: Vec::new(),
            curves: Vec::new(),
            references: Vec::new(),
        }
    }

    /// Sets each arm's published values (arm name, metric -> value) beside its results; a metric
    /// the report does not hold is an error naming the arm and the metric.
    pub fn with_references(mut self, refs: &[(String, BTreeMap<String, f64>)]) -> anyhow::Result<Self> {
        for (arm, values) in refs {
            let Some(a) = self.arms.iter().find(|a| &a.name == arm) else { continue };
            for (metric, &published) in values {
                let Some(m) = a.metrics.iter().find(|m| &m.summary.metric == metric) else {
                    anyhow::bail!("arm {arm}: reference {metric} is not one of the experiment's metrics");
                };
                let ratio = m.summary.mean / published;
                let measured = m.summary.clone();
                self.references.push(Reference {
                    arm: arm.clone(),
                    metric: metric.clone(),
                    published,
                    measured,
                    ratio,
                });
            }
        }
        Ok(self)
    }

    fn references_markdown(&self) -> String {
        let mut md = String::from(
            "## Against the published values\n\n| arm | metric | published | measured mean | 95% CI | ratio |\n|---|---|---:|---:|---:|---:|\n",
        );
        for r in &self.references {
            let _ = writeln!(
                md,
                "| {} | {} | {} | {} | {} | {:.2} |",
                r.arm,
                r.metric,
                num(r.published),
                num(r.measured.mean),
                ci(&r.measured),
                r.ratio
            );
        }
        md.push('\n');
        md
    }

    /// The markdown report: one table per metric (arms as rows), then the paired differences.
    pub fn markdown(&self) -> String {
        let mut md = format!("# Experiment `{}`\n\n", self.name);
        if !self.description.is_empty() {
            let _ = writeln!(md, "{}\n", self.description);
        }
        let episodes: Vec<String> =
            self.arms.iter().map(|a| format!("{} ({})", a.name, a.seeds.len())).collect();
        let (unit, seeds) = if self.runs.is_empty() {
            ("episodes", "seeds")
        } else {
            ("training runs", "training seeds: run k of every arm has seed `seed + k`")
        };
        let _ = writeln!(
            md,
            "Arms ({unit}): {}. Every arm ran the same {seeds} (common random numbers).\n",
            episodes.join(", ")
        );
        if !self.references.is_empty() {
            md.push_str(&self.references_markdown());
        }
        let metrics: Vec<&str> = self
            .arms
            .first()
            .map(|a| a.metrics.iter().map(|m| m.summary.metric.as_str()).collect())
            .unwrap_or_default();
        for (k, metric) in metrics.iter().enumerate() {
            let what = METRICS.iter().chain(TRAIN_METRICS).find(|(m, _)| m == metric).map_or("", |(_, d)| d);
            let _ = writeln!(md, "## {metric}\n\n{what}\n");
            md.push_str(
                "| arm | n | mean | std | 95% CI | median | IQR |\n|---|---:|---:|---:|---:|---:|---:|\n",
            );
            for arm in &self.arms {
                let m = &arm.metrics[k];
                let s = &m.summary;
                let _ = writeln!(
                    md,
                    "| {} | {} | {} | {} | {} | {} | {} |",
                    arm.name,
                    arm.seeds.len(),
                    num(s.mean),
                    s.std.map_or("-".into(), num),
                    ci(s),
                    num(m.median),
                    num(m.iqr())
                );
            }
            let diffs: Vec<&PairedDiff> = self.paired.iter().filter(|d| d.diff.metric == *metric).collect();
            if !diffs.is_empty() {
                let _ = writeln!(md, "\nPaired difference (arm - {}), same seeds:\n", self.baseline);
                md.push_str("| arm | pairs | mean diff | 95% CI | significant |\n|---|---:|---:|---:|---|\n");
                for d in diffs {
                    let sig = match (d.diff.ci95_low, d.diff.ci95_high) {
                        (Some(lo), Some(hi)) if lo > 0.0 || hi < 0.0 => "yes",
                        (Some(_), Some(_)) => "no",
                        _ => "-",
                    };
                    let _ = writeln!(
                        md,
                        "| {} | {} | {} | {} | {sig} |",
                        d.arm,
                        d.pairs,
                        num(d.diff.mean),
                        ci(&d.diff)
                    );
                }
            }
            md.push('\n');
        }
        if !self.curves.is_empty() {
            md.push_str(&curves_markdown(&self.curves));
        }
        md
    }
}

/// Arm minus baseline on each metric over the seeds both ran.
fn paired(arm: &ArmReport, base: &ArmReport, metrics: &[String]) -> Vec<PairedDiff> {
    let index: BTreeMap<u64, usize> = base.seeds.iter().enumerate().map(|(i, s)| (*s, i)).collect();
    let pairs: Vec<(usize, usize)> =
        arm.seeds.iter().enumerate().filter_map(|(i, s)| index.get(s).map(|&j| (i, j))).collect();
    metrics
        .iter()
        .filter(|_| !pairs.is_empty())
        .map(|m| {
            let diffs: Vec<f64> = pairs.iter().map(|&(i, j)| arm.values[m][i] - base.values[m][j]).collect();
            PairedDiff {
                arm: arm.name.clone(),
                baseline: base.name.clone(),
                diff: MetricSummary::of(m, &diffs),
                pairs: pairs.len(),
            }
        })
        .collect()
}

/// A number for a table: 4 significant digits, plain for moderate magnitudes.
pub(super) fn num(v: f64) -> String {
    let a = v.abs();
    if !v.is_finite() {
        format!("{v}")
    } else if a != 0.0 && !(1e-3..1e6).contains(&a) {
        format!("{v:.3e}")
    } else if a >= 100.0 {
        format!("{v:.1}")
    } else {
        format!("{v:.4}")
    }
}

fn ci(s: &MetricSummary) -> String {
    match (s.ci95_low, s.ci95_high) {
        (Some(lo), Some(hi)) => format!("[{}, {}]", num(lo), num(hi)),
        _ => "-".to_string(),
    }
}

/// One finished training run, as `results.json` keeps it.
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct TrainRun {
    /// The arm.
    pub arm: String,
    /// The run index k.
    pub run: usize,
    /// Its config seed.
    pub seed: u64,
    /// The mixer trained.
    pub mixer: String,
    /// Every metric of [`TRAIN_METRICS`].
    pub metrics: BTreeMap<String, f64>,
    /// Every metrics row of the run (`metrics.csv`).
    pub rows: Vec<QMetricsRow>,
}

/// The report's learning-curve tables: per column, one row per test point, one column per arm.
pub(super) fn curves_markdown(curves: &[LearningCurve]) -> String {
    let mut md = String::from(
        "## Learning curves\n\nMean over the training runs at each test point, 95% CI in brackets.\n\n",
    );
    for (column, label, _) in CURVE_COLUMNS {
        let of: Vec<&LearningCurve> = curves.iter().filter(|c| c.column == column).collect();
        let xs: BTreeSet<u64> = of.iter().flat_map(|c| c.points.iter().map(|p| p.t_env)).collect();
        let _ = writeln!(md, "### {column}\n\n{label}\n");
        let names: Vec<&str> = of.iter().map(|c| c.arm.as_str()).collect();
        let _ = writeln!(md, "| t_env | {} |\n|---:|{}", names.join(" | "), "---:|".repeat(names.len()));
        for x in xs {
            let cells: Vec<String> = of
                .iter()
                .map(|c| match c.points.iter().find(|p| p.t_env == x) {
                    None => "-".to_string(),
                    Some(p) => match (p.ci95_low, p.ci95_high) {
                        (Some(lo), Some(hi)) => format!("{} [{}, {}]", num(p.mean), num(lo), num(hi)),
                        _ => num(p.mean),
                    },
                })
                .collect();
            let _ = writeln!(md, "| {x} | {} |", cells.join(" | "));
        }
        md.push('\n');
    }
    md
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn ci_of_a_known_sample_and_paired_differences() {
        // x = 1..5: mean 3, s = sqrt(2.5) = 1.5811, t(4, 0.975) = 2.7764, half = 1.9632.
        let m = ArmMetric::of("reward", &[5.0, 1.0, 4.0, 2.0, 3.0]);
        assert!((m.summary.std.unwrap() - 2.5f64.sqrt()).abs() < 1e-12);
        let half = m.summary.ci95_half_width().unwrap();
        assert!((half - 2.776445 * 2.5f64.sqrt() / 5f64.sqrt()).abs() < 1e-5, "{half}");
        assert_eq!((m.median, m.q1, m.q3), (3.0, 2.0, 4.0));

        let row = |v: f64| BTreeMap::from([("reward".to_string(), v)]);
        let metrics = vec!["reward".to_string()];
        let base = vec![(1, row(10.0)), (2, row(20.0)), (3, row(30.0))];
        // Arm b is the baseline + 1, +2, +3 on seeds 1..3; seed 4 has no pair.
        let b = vec![(1, row(11.0)), (2, row(22.0)), (3, row(33.0)), (4, row(0.0))];
        let r = ExperimentReport::build(
            "t",
            "",
            "a",
            &metrics,
            vec![("a".into(), "h".into(), base), ("b".into(), "h".into(), b)],
        );
        assert_eq!(r.paired.len(), 1);
        let d = &r.paired[0];
        assert_eq!((d.pairs, d.diff.mean), (3, 2.0));
        // diffs 1, 2, 3: s = 1, t(2, 0.975) = 4.3027, half = 4.3027 / sqrt(3) = 2.4841.
        assert!((d.diff.ci95_half_width().unwrap() - 4.302653 / 3f64.sqrt()).abs() < 1e-5);
        let md = r.markdown();
        assert!(md.contains("| a | 3 | 20.0000 |") && md.contains("| b | 4 | 16.5000 |"), "{md}");
        assert!(md.contains("| b | 3 | 2.0000 | [-0.4841, 4.4841] | no |"), "{md}");
    }

    #[test]
    fn published_values_sit_beside_the_measured_mean_with_their_ratio() {
        let row = |v: f64| BTreeMap::from([("reward".to_string(), v)]);
        let metrics = vec!["reward".to_string()];
        let a = vec![(1, row(-100.0)), (2, row(-200.0)), (3, row(-300.0))];
        let refs = vec![("a".to_string(), BTreeMap::from([("reward".to_string(), -400.0)]))];
        let r = ExperimentReport::build("t", "", "a", &metrics, vec![("a".into(), "h".into(), a)])
            .with_references(&refs)
            .unwrap();
        assert_eq!(r.references.len(), 1);
        let x = &r.references[0];
        // Mean -200, published -400: ratio 0.5; s = 100, half = 4.3027 * 100 / sqrt(3) = 248.41.
        assert_eq!((x.measured.mean, x.published, x.ratio), (-200.0, -400.0, 0.5));
        let md = r.markdown();
        assert!(md.contains("| a | reward | -400.0 | -200.0 | [-448.4, 48.4138] | 0.50 |"), "{md}");
        let bad = vec![("a".to_string(), BTreeMap::from([("speed".to_string(), 1.0)]))];
        let e = r.with_references(&bad).unwrap_err().to_string();
        assert!(e.contains("arm a: reference speed"), "{e}");
    }
}
