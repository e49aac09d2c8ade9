//! The learning curves of a training sweep: per arm and column of the metrics rows (test return,
//! TD loss), the mean over the arm's runs at every test point with its 95% CI; drawn as
//! `figures/learning-COLUMN.png|svg` (one line per arm) and tabulated in the report.

use std::collections::BTreeMap;
use std::path::{Path, PathBuf};

use serde::Serialize;

use crate::record::{CurvePoint, CurveSeries, draw_curves};
use crate::runner::{MetricSummary, QMetricsRow, TrainSummary};

use super::spec::{Arm, TrainKind, trainer};

/// The columns of the metrics rows drawn as learning curves: name, axis label, value.
pub(super) type Column = (&'static str, &'static str, fn(&QMetricsRow) -> f64);
pub(super) const CURVE_COLUMNS: [Column; 2] = [
    ("test_return", "greedy test return", |r| r.test_return),
    ("td_loss", "TD loss (scaled rewards)", |r| r.td_loss),
];

/// One point of a mean learning curve.
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct LearningPoint {
    /// The test point ([`learning_x`]).
    pub t_env: u64,
    /// Runs with a value here.
    pub n: usize,
    /// Their mean.
    pub mean: f64,
    /// Lower bound of the 95% CI of the mean (none for one run).
    pub ci95_low: Option<f64>,
    /// Upper bound.
    pub ci95_high: Option<f64>,
}

/// One arm's mean learning curve of one column of the metrics rows.
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct LearningCurve {
    /// The arm.
    pub arm: String,
    /// `test_return` or `td_loss`.
    pub column: String,
    /// Points in t_env order.
    pub points: Vec<LearningPoint>,
}

/// The test point a metrics row belongs to, so runs whose episodes end at different steps line
/// up: the last multiple of `test_interval` crossed, or `t_max` for the final row.
pub fn learning_x(t_env: u64, test_interval: u64, t_max: u64) -> u64 {
    if t_env >= t_max { t_max } else { t_env / test_interval.max(1) * test_interval.max(1) }
}

/// Per arm and curve column, the mean over the arm's runs at every test point.
pub(super) fn learning_curves(
    arms: &[Arm],
    done: &[Vec<TrainSummary>],
    kind: TrainKind,
) -> Vec<LearningCurve> {
    let mut curves = Vec::new();
    for (arm, runs) in arms.iter().zip(done) {
        let t = trainer(&arm.config, kind);
        for (column, _, value) in CURVE_COLUMNS {
            let mut at: BTreeMap<u64, Vec<f64>> = BTreeMap::new();
            for r in runs.iter().flat_map(|s| &s.rows) {
                let v = value(r);
                if v.is_finite() {
                    at.entry(learning_x(r.t_env, t.test_interval, t.t_max)).or_default().push(v);
                }
            }
            let points = at
                .into_iter()
                .map(|(t_env, values)| {
                    let s = MetricSummary::of(column, &values);
                    LearningPoint {
                        t_env,
                        n: values.len(),
                        mean: s.mean,
                        ci95_low: s.ci95_low,
                        ci95_high: s.ci95_high,
                    }
                })
                .collect();
            curves.push(LearningCurve { arm: arm.name.clone(), column: column.to_string(), points });
        }
    }
    curves
}

/// `figures/learning-COLUMN.png|svg`: one line per arm with 95% CI bars.
pub(super) fn draw_learning(
    name: &str,
    runs: usize,
    curves: &[LearningCurve],
    dir: &Path,
) -> anyhow::Result<Vec<PathBuf>> {
    let mut files = Vec::new();
    for (column, label, _) in CURVE_COLUMNS {
        let series: Vec<CurveSeries> = curves
            .iter()
            .filter(|c| c.column == column)
            .map(|c| CurveSeries {
                name: c.arm.clone(),
                points: c
                    .points
                    .iter()
                    .map(|p| CurvePoint {
                        x: p.t_env as f64,
                        mean: p.mean,
                        low: p.ci95_low.unwrap_or(p.mean),
                        high: p.ci95_high.unwrap_or(p.mean),
                    })
                    .collect(),
            })
            .collect();
        let title = format!("{name}: {label}, mean of {runs} runs per arm (95% CI)");
        for ext in ["png", "svg"] {
            let path = dir.join(format!("learning-{column}.{ext}"));
            draw_curves(&path, &title, "t_env (decision steps)", label, &series)?;
            files.push(path);
        }
    }
    Ok(files)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn rows_line_up_on_the_test_point_they_crossed() {
        // Interval 4, t_max 10: tests fire when t crosses 4 and 8 and at the end.
        assert_eq!(learning_x(0, 4, 10), 0);
        assert_eq!(learning_x(4, 4, 10), 4);
        assert_eq!(learning_x(5, 4, 10), 4, "an episode that overshot 4 still reports the 4 test");
        assert_eq!(learning_x(9, 4, 10), 8);
        assert_eq!(learning_x(10, 4, 10), 10);
        assert_eq!(learning_x(12, 4, 10), 10, "the final row is t_max whatever the overshoot");
        assert_eq!(learning_x(3, 0, 10), 3, "a zero interval does not divide by zero");
    }
}
