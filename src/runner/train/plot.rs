//! Learning curves of value-decomposition runs: `curve.png` of one run (test return and TD loss
//! over decision steps, with the random-action baseline), and of several side by side (the RMIX
//! vs VDN comparison of `rally train-rmix --compare`, [`crate::runner::compare_mixers`]).

use std::path::Path;

use anyhow::Context;

use crate::record::{Curve, plot_curves};

use super::q_summary::TrainSummary;

/// Draws the test return and the TD loss of `runs` over t_env into `path`.
pub fn plot_run(path: &Path, runs: &[TrainSummary]) -> anyhow::Result<()> {
    let x_max = runs.iter().flat_map(|r| r.rows.iter()).map(|r| r.t_env as f64).fold(1.0, f64::max);
    let mut ret: Vec<Curve> = runs
        .iter()
        .map(|r| Curve {
            name: format!("{} test return", r.mixer),
            points: r.rows.iter().map(|m| (m.t_env as f64, m.test_return)).collect(),
        })
        .collect();
    if let Some(r) = runs.first() {
        ret.push(Curve {
            name: "random actions".into(),
            points: vec![(0.0, r.random_return), (x_max, r.random_return)],
        });
    }
    let loss: Vec<Curve> = runs
        .iter()
        .map(|r| Curve {
            name: format!("{} TD loss", r.mixer),
            points: r
                .rows
                .iter()
                .filter(|m| m.td_loss.is_finite())
                .map(|m| (m.t_env as f64, m.td_loss))
                .collect(),
        })
        .collect();
    let trainer = runs.first().map_or("rmix", |r| r.trainer.as_str());
    let panels = vec![
        (format!("{trainer}: mean episode reward on the test seeds (greedy)"), "reward".to_string(), ret),
        ("TD loss (scaled rewards)".to_string(), "loss".to_string(), loss),
    ];
    plot_curves(path, "t_env (decision steps)", &panels, (900, 700)).context("cannot draw the learning curve")
}
