//! Learning curves of value-decomposition runs: `curve.png` of one run (test return and TD loss
//! over decision steps, with the random-action baseline), and the RMIX vs VDN comparison of
//! `rally train-rmix --compare` (`curves.csv` + `curves.png`).

use std::path::Path;

use anyhow::Context;

use crate::config::Config;
use crate::fsio::write_atomic;
use crate::learn::MixerKind;
use crate::policy::ActionKind;
use crate::record::{Curve, plot_curves};

use super::train_q::{QTrainOptions, TrainSummary, train_q};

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

/// Trains one RMIX and one VDN network with the same config and seed into `out/rmix` and
/// `out/vdn`, then writes `out/curves.csv` (t_env, mixer, test return, TD loss, Q_tot) and
/// `out/curves.png`.
pub fn compare_mixers(cfg: &Config, opts: &QTrainOptions) -> anyhow::Result<Vec<TrainSummary>> {
    let mut runs = Vec::new();
    for mixer in [MixerKind::Rmix, MixerKind::Vdn] {
        let mut c = cfg.clone();
        match opts.kind {
            Some(ActionKind::Goals) => c.cihrl.mixer = mixer,
            _ => c.rmix.mixer = mixer,
        }
        let o = QTrainOptions { out: opts.out.join(mixer.name()), ..opts.clone() };
        runs.push(train_q(&c, &o)?);
    }
    let mut csv = String::from("t_env,mixer,test_return,td_loss,q_tot\n");
    for r in &runs {
        for m in &r.rows {
            csv.push_str(&format!("{},{},{},{},{}\n", m.t_env, r.mixer, m.test_return, m.td_loss, m.q_tot));
        }
    }
    write_atomic(&opts.out.join("curves.csv"), csv.as_bytes()).context("cannot write curves.csv")?;
    plot_run(&opts.out.join("curves.png"), &runs)?;
    Ok(runs)
}
