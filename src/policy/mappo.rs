//! [`MappoPolicy`]: the MAPPO goal policies of CIHRL's kind (`mappo`, `cihrl-consensus`): every
//! agent picks its anchor g_i from the shared actor over its own features and, for
//! `cihrl-consensus`, the pooled messages of the agents in reach. No LLM, no roles; the critic
//! is never asked at decision time, so the decisions read only o_i and messages (never `state`).
//!
//! Greedy (argmax) for evaluation; for training it samples g_i ~ pi(. | o_i, m_i) from its own
//! seeded stream and records each round ([`MappoStep`]); [`MappoPolicy::random`] draws uniform
//! goals (the baseline a trained network must beat).

use std::sync::Arc;

use rand::RngExt;

use crate::nn::{Tensor, device};
use crate::rng::Rng;

use super::mappo_net::MappoNet;
use super::qnet::{FeatureScale, argmax};
use super::{Decision, DecisionContext, HighLevelPolicy};

/// One recorded decision round of a sampling policy.
#[derive(Clone, Debug, Default, PartialEq)]
pub struct MappoStep {
    /// The agents' features, `n x d` row-major.
    pub features: Vec<f32>,
    /// The row-normalised reach matrix, `n x n` (row i: 1 / |reach_i| at the agents i hears).
    pub adjacency: Vec<f32>,
    /// The sampled goals.
    pub actions: Vec<u32>,
    /// Their log-probabilities under the sampling policy.
    pub log_probs: Vec<f32>,
    /// The global state s at the round (for the critic).
    pub state: Vec<f32>,
}

#[derive(Clone)]
enum Mode {
    Greedy,
    Sample(Rng),
    Random(Rng),
}

/// The `mappo` / `cihrl-consensus` policy.
#[derive(Clone)]
pub struct MappoPolicy {
    net: Arc<MappoNet>,
    scale: FeatureScale,
    mode: Mode,
    /// The rounds seen so far, when sampling (training).
    pub steps: Vec<MappoStep>,
}

impl MappoPolicy {
    /// Greedy goals from `net`.
    pub fn new(net: Arc<MappoNet>, scale: FeatureScale) -> Self {
        Self { net, scale, mode: Mode::Greedy, steps: Vec::new() }
    }

    /// Goals sampled from the policy with `rng`, every round recorded.
    pub fn sampling(mut self, rng: Rng) -> Self {
        self.mode = Mode::Sample(rng);
        self
    }

    /// Uniformly random goals from `rng` (the network is not asked).
    pub fn random(mut self, rng: Rng) -> Self {
        self.mode = Mode::Random(rng);
        self
    }

    /// Features and reach matrix of a round.
    fn encode(&self, ctx: &DecisionContext<'_>) -> (Vec<f32>, Vec<f32>) {
        let spec = self.net.header().spec;
        let obs = ctx.observations;
        let n = obs.len();
        let mut features = Vec::with_capacity(n * spec.dim());
        for o in obs {
            spec.encode(o, &self.scale, o.goal, &[], &mut features);
        }
        (features, reach_matrix(ctx.reach, n))
    }

    /// Goal logits per agent, `None` when the network does not fit the round.
    fn logits(&self, features: &[f32], adjacency: &[f32], n: usize) -> Option<Vec<Vec<f32>>> {
        let d = self.net.header().spec.dim();
        let run = || -> crate::nn::NnResult<Vec<Vec<f32>>> {
            let f = Tensor::from_slice(features, (1, n, d), &device())?;
            let a = Tensor::from_slice(adjacency, (1, n, n), &device())?;
            Ok(self.net.logits(&self.net.actor_input(&f, &a)?)?.to_vec2::<f32>()?)
        };
        run().ok()
    }
}

/// The row-normalised reach matrix `n x n` of `reach` (an agent that hears nobody has a zero row).
pub fn reach_matrix(reach: &[Vec<usize>], n: usize) -> Vec<f32> {
    let mut a = vec![0.0f32; n * n];
    for (i, heard) in reach.iter().enumerate().take(n) {
        let w = 1.0 / heard.len().max(1) as f32;
        for &j in heard.iter().filter(|&&j| j < n) {
            a[i * n + j] += w;
        }
    }
    a
}

/// log softmax of `logits` at `k` (in f64, max-shifted).
pub fn log_prob_of(logits: &[f32], k: usize) -> f64 {
    let max = logits.iter().fold(f32::NEG_INFINITY, |m, &x| m.max(x)) as f64;
    let z: f64 = logits.iter().map(|&x| (x as f64 - max).exp()).sum();
    logits[k] as f64 - max - z.ln()
}

impl HighLevelPolicy for MappoPolicy {
    fn name(&self) -> &str {
        self.net.header().method.name()
    }

    fn decide(&mut self, ctx: &DecisionContext<'_>) -> Vec<Decision> {
        let obs = ctx.observations;
        let n = obs.len();
        let goals = ctx.goal_points.len();
        let fits = self.net.header().spec.goals == goals;
        let keep = || obs.iter().map(|o| o.goal).collect::<Vec<_>>();
        let logits = match self.mode {
            Mode::Random(_) => None,
            _ if !fits => None,
            _ => {
                let (features, adjacency) = self.encode(ctx);
                self.logits(&features, &adjacency, n).map(|l| (l, features, adjacency))
            }
        };
        let picks: Vec<usize> = match (&mut self.mode, logits) {
            (Mode::Random(rng), _) => (0..n).map(|_| rng.random_range(0..goals)).collect(),
            // A network that does not fit or fails keeps every goal (the factory refuses unfit ones).
            (_, None) => keep(),
            (Mode::Greedy, Some((logits, _, _))) => logits.iter().map(|l| argmax(l)).collect(),
            (Mode::Sample(rng), Some((logits, features, adjacency))) => {
                let picks: Vec<usize> = logits.iter().map(|l| sample(l, rng.random::<f64>())).collect();
                self.steps.push(MappoStep {
                    log_probs: picks.iter().zip(&logits).map(|(&k, l)| log_prob_of(l, k) as f32).collect(),
                    actions: picks.iter().map(|&k| k as u32).collect(),
                    features,
                    adjacency,
                    state: ctx.state.to_vec(),
                });
                picks
            }
        };
        picks.into_iter().map(Decision::goal_only).collect()
    }
}

/// The index the uniform draw `u` in [0, 1) selects from softmax(`logits`) by inverse CDF.
pub fn sample(logits: &[f32], u: f64) -> usize {
    let max = logits.iter().fold(f32::NEG_INFINITY, |m, &x| m.max(x)) as f64;
    let w: Vec<f64> = logits.iter().map(|&x| (x as f64 - max).exp()).collect();
    let total: f64 = w.iter().sum();
    let mut acc = 0.0;
    for (k, x) in w.iter().enumerate() {
        acc += x / total;
        if u < acc {
            return k;
        }
    }
    logits.len() - 1
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn sampling_inverts_the_softmax_cdf_and_log_probs_match() {
        // softmax(ln 1, ln 2, ln 1) = (0.25, 0.5, 0.25).
        let l = [0.0f32, 2f32.ln(), 0.0];
        assert_eq!(sample(&l, 0.0), 0);
        assert_eq!(sample(&l, 0.2499), 0);
        assert_eq!(sample(&l, 0.2501), 1);
        assert_eq!(sample(&l, 0.7501), 2);
        assert_eq!(sample(&l, 0.999_999_9), 2);
        assert!((log_prob_of(&l, 1) - 0.5f64.ln()).abs() < 1e-6);
        assert!((log_prob_of(&l, 2) - 0.25f64.ln()).abs() < 1e-6);
    }

    #[test]
    fn reach_rows_average_what_each_agent_hears() {
        let a = reach_matrix(&[vec![1, 2], vec![0], vec![]], 3);
        assert_eq!(a, vec![0.0, 0.5, 0.5, 1.0, 0.0, 0.0, 0.0, 0.0, 0.0]);
    }
}
