//! The run-dependent metric rows of an LLM evaluation: the paper's AIT per inference call and
//! per decision round (one value per episode, summarised like [`crate::runner::METRICS`]) and the
//! `local` model's memory footprint (one value per run). They depend on the clock and the
//! machine, so they are printed under `rally eval`'s table and kept in `llm.json`, never in
//! `results.json`, whose summary stays identical between a run and its cached re-run.

use super::stats::{MetricSummary, RUN_METRICS, support};
use crate::runner::run::episode::EpisodeResult;

fn mean_s(ms: &[f64]) -> Option<f64> {
    (!ms.is_empty()).then(|| ms.iter().sum::<f64>() / ms.len() as f64 / 1e3)
}

/// The rows of [`RUN_METRICS`] that have a value in `episodes`, confidence intervals clipped
/// to [`support`]: the AITs over the episodes that had an inference call (a round), the
/// footprint as one value (every episode of a run shares its model).
pub fn run_metric_rows(episodes: &[EpisodeResult]) -> Vec<MetricSummary> {
    let per_episode =
        |f: &dyn Fn(&EpisodeResult) -> Option<f64>| -> Vec<f64> { episodes.iter().filter_map(f).collect() };
    let footprint = episodes.iter().find_map(|e| e.llm.footprint.as_ref());
    let values: [Vec<f64>; 4] = [
        per_episode(&|e| mean_s(&e.llm.answers.inference_ms)),
        per_episode(&|e| mean_s(&e.llm.rounds_ms)),
        footprint.map(|f| f.model_mb).into_iter().collect(),
        footprint.and_then(|f| f.rss_growth_mb).into_iter().collect(),
    ];
    RUN_METRICS
        .iter()
        .zip(values)
        .filter(|(_, v)| !v.is_empty())
        .map(|((name, _), v)| MetricSummary::of_within(name, &v, support(name)))
        .collect()
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::decision::Source;
    use crate::llm::{Answer, Footprint};

    fn episode(inference_ms: &[f64], cached: usize, rounds_ms: &[f64]) -> EpisodeResult {
        let mut e = EpisodeResult::default();
        for &ms in inference_ms {
            e.llm.answers.count(&Answer { latency_ms: ms, ..Answer::text("reply".into(), Source::Network) });
        }
        for _ in 0..cached {
            e.llm.cache_hits += 1;
            e.llm.answers.count(&Answer { latency_ms: 0.5, ..Answer::text("reply".into(), Source::Cache) });
        }
        e.llm.rounds_ms = rounds_ms.to_vec();
        e
    }

    #[test]
    fn ait_rows_are_per_episode_means_in_seconds() {
        // Episode means 0.2 s and 0.6 s per call; 1 s and 3 s per round. The third episode was
        // answered from the cache only: no call AIT, but its rounds count.
        let eps = [
            episode(&[100.0, 300.0], 0, &[1000.0]),
            episode(&[600.0], 2, &[3000.0]),
            episode(&[], 5, &[2000.0]),
        ];
        let rows = run_metric_rows(&eps);
        let names: Vec<&str> = rows.iter().map(|r| r.metric.as_str()).collect();
        assert_eq!(names, ["llm_ait_call_s", "llm_ait_round_s"], "no footprint without a local model");
        assert!((rows[0].mean - 0.4).abs() < 1e-12 && rows[0].min == 0.2 && rows[0].max == 0.6, "{rows:?}");
        assert_eq!((rows[1].mean, rows[1].min, rows[1].max), (2.0, 1.0, 3.0));
        // Two episodes of 0.2 and 0.6: the t interval 0.4 -+ 12.706 x 0.2 is clipped at 0.
        assert_eq!(rows[0].ci95_low, Some(0.0));
        assert!(rows[0].ci95_high.unwrap() > 2.0);
    }

    #[test]
    fn the_footprint_is_one_value_per_run() {
        let mut eps = [episode(&[50.0], 0, &[80.0]), episode(&[70.0], 0, &[90.0])];
        for e in &mut eps {
            e.llm.footprint = Some(Footprint::new(200_000_000, 50_000_000, 2048, Some(260.5)));
        }
        let rows = run_metric_rows(&eps);
        let mb = rows.iter().find(|r| r.metric == "llm_model_mb").unwrap();
        assert_eq!((mb.mean, mb.std, mb.ci95_low), (250.0, None, None));
        let rss = rows.iter().find(|r| r.metric == "llm_rss_growth_mb").unwrap();
        assert_eq!(rss.mean, 260.5);
        assert!(run_metric_rows(&[]).is_empty());
    }

    #[test]
    fn run_metrics_have_their_support_and_are_not_in_results_json() {
        for (m, _) in RUN_METRICS {
            // The RSS may shrink across a load (memory the allocator gave back).
            let lo = if *m == "llm_rss_growth_mb" { f64::NEG_INFINITY } else { 0.0 };
            assert_eq!(support(m), (lo, f64::INFINITY), "{m}");
            assert!(
                !crate::runner::METRICS.iter().any(|(n, _)| n == m),
                "{m} would make results.json clock-dependent"
            );
        }
    }
}
