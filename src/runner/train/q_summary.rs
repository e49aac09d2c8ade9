//! What a value-decomposition training reports: the rows of `metrics.csv` ([`QMetricsRow`]),
//! the run's summary in `train_state.json` ([`TrainSummary`]), and JSON's `null` for a metric
//! that does not exist yet. Shared by the trainer (`q.rs`), its plots (`plot.rs`)
//! and the training sweeps.

use serde::{Deserialize, Serialize};

/// One row of `metrics.csv`, written at every test.
#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct QMetricsRow {
    /// `offline` for the first row (written when the buffer holds the offline experience, before
    /// any update), `online` after.
    #[serde(default)]
    pub phase: String,
    /// Online decision steps so far (pymarl's t_env).
    pub t_env: u64,
    /// Training episodes so far.
    pub episode: u64,
    /// Updates so far.
    pub updates: u64,
    /// Exploration rate at this point.
    pub epsilon: f64,
    /// Mean TD loss of the updates since the last row (NaN before the first update; `null` in
    /// `train_state.json`).
    #[serde(with = "nan_as_null")]
    pub td_loss: f64,
    /// Mean Q_tot of those updates.
    #[serde(with = "nan_as_null")]
    pub q_tot: f64,
    /// Mean gradient norm of those updates.
    #[serde(with = "nan_as_null")]
    pub grad_norm: f64,
    /// Mean episode reward of the training episodes since the last row.
    #[serde(with = "nan_as_null")]
    pub train_return: f64,
    /// Mean episode reward of the greedy policy on the test seeds.
    pub test_return: f64,
}

fn nan() -> f64 {
    f64::NAN
}

/// JSON has no NaN: a metric that does not exist yet is written as `null` and read back as NaN.
pub(super) mod nan_as_null {
    use serde::{Deserialize, Deserializer, Serializer};

    pub fn serialize<S: Serializer>(v: &f64, s: S) -> Result<S::Ok, S::Error> {
        if v.is_finite() { s.serialize_f64(*v) } else { s.serialize_none() }
    }

    pub fn deserialize<'de, D: Deserializer<'de>>(d: D) -> Result<f64, D::Error> {
        Ok(Option::<f64>::deserialize(d)?.unwrap_or(f64::NAN))
    }
}

/// The run's summary (`train_state.json`) and the trainer's counters (for `--resume`).
#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct TrainSummary {
    /// "rmix" or "cihrl".
    pub trainer: String,
    /// The mixer ("rmix" or "vdn").
    pub mixer: String,
    /// Transitions of the offline experience (episode logs and LLM-role episodes).
    pub offline_transitions: u64,
    /// Episodes run with the LLM's proposed roles in the offline phase.
    #[serde(default)]
    pub offline_episodes: u64,
    /// Mean return of those episodes (NaN without any; `null` in `train_state.json`).
    #[serde(default = "nan", with = "nan_as_null")]
    pub offline_return: f64,
    /// Test return of uniformly random actions (the baseline a learned policy must beat).
    pub random_return: f64,
    /// Test return of the untrained greedy network.
    pub initial_return: f64,
    /// Test return at the end.
    pub final_return: f64,
    /// Every metrics row.
    pub rows: Vec<QMetricsRow>,
    /// Wall-clock seconds of training (not a result: differs run to run).
    pub wall_seconds: f64,
}

/// The metrics rows as CSV with a header line.
pub fn metrics_csv(rows: &[QMetricsRow]) -> String {
    let mut s = String::from(
        "phase,t_env,episode,updates,epsilon,td_loss,q_tot,grad_norm,train_return,test_return\n",
    );
    for r in rows {
        s.push_str(&format!(
            "{},{},{},{},{},{},{},{},{},{}\n",
            if r.phase.is_empty() { "online" } else { &r.phase },
            r.t_env,
            r.episode,
            r.updates,
            r.epsilon,
            r.td_loss,
            r.q_tot,
            r.grad_norm,
            r.train_return,
            r.test_return
        ));
    }
    s
}
