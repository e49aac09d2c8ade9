//! [`ReplayBuffer`]: a fixed-capacity ring of decision-step transitions
//! <s, {features_i, k_i}, R, s', {features'_i}, done>, sampled uniformly from a seeded stream.
//!
//! Stored flat (one f32 array per field), so a batch is a few slice copies and the whole buffer
//! saves as one safetensors file for an exact `--resume`.

use std::collections::BTreeMap;

use rand::RngExt;

use crate::nn::{NnResult, Tensor, device};
use crate::rng::Rng;

/// One decision step of the whole swarm.
#[derive(Clone, Debug, Default, PartialEq)]
pub struct Transition {
    /// Global state s.
    pub state: Vec<f32>,
    /// Every agent's features, agent after agent (`agents * feature_dim`).
    pub features: Vec<f32>,
    /// Every agent's action index.
    pub actions: Vec<u32>,
    /// Reward summed over the steps until the next decision (scaled).
    pub reward: f32,
    /// s' at the next decision (zeros when `done`).
    pub next_state: Vec<f32>,
    /// The agents' features at the next decision (zeros when `done`).
    pub next_features: Vec<f32>,
    /// Whether the episode ended before another decision.
    pub done: bool,
}

/// A sampled batch, as plain arrays (row-major).
#[derive(Clone, Debug, Default, PartialEq)]
pub struct ReplayBatch {
    /// Rows.
    pub size: usize,
    /// `[size, state_dim]`.
    pub state: Vec<f32>,
    /// `[size * agents, feature_dim]`.
    pub features: Vec<f32>,
    /// `[size * agents]`.
    pub actions: Vec<u32>,
    /// `[size]`.
    pub reward: Vec<f32>,
    /// `[size, state_dim]`.
    pub next_state: Vec<f32>,
    /// `[size * agents, feature_dim]`.
    pub next_features: Vec<f32>,
    /// `[size]`, 1.0 where done.
    pub done: Vec<f32>,
}

/// The ring buffer.
#[derive(Clone, Debug)]
pub struct ReplayBuffer {
    capacity: usize,
    state_dim: usize,
    row: usize,
    agents: usize,
    len: usize,
    next: usize,
    pushed: u64,
    batch: ReplayBatch,
}

impl ReplayBuffer {
    /// An empty buffer of `capacity` transitions of `agents` agents.
    pub fn new(capacity: usize, state_dim: usize, agents: usize, feature_dim: usize) -> Self {
        let capacity = capacity.max(1);
        let b = ReplayBatch {
            size: capacity,
            state: vec![0.0; capacity * state_dim],
            features: vec![0.0; capacity * agents * feature_dim],
            actions: vec![0; capacity * agents],
            reward: vec![0.0; capacity],
            next_state: vec![0.0; capacity * state_dim],
            next_features: vec![0.0; capacity * agents * feature_dim],
            done: vec![0.0; capacity],
        };
        Self { capacity, state_dim, row: agents * feature_dim, agents, len: 0, next: 0, pushed: 0, batch: b }
    }

    /// Transitions held (at most the capacity).
    pub fn len(&self) -> usize {
        self.len
    }

    /// Whether nothing is held.
    pub fn is_empty(&self) -> bool {
        self.len == 0
    }

    /// Transitions ever pushed.
    pub fn pushed(&self) -> u64 {
        self.pushed
    }

    /// Capacity.
    pub fn capacity(&self) -> usize {
        self.capacity
    }

    /// Adds `t`, overwriting the oldest when full. Returns false (and stores nothing) when `t`
    /// has the wrong sizes.
    pub fn push(&mut self, t: &Transition) -> bool {
        let (sd, row, n) = (self.state_dim, self.row, self.agents);
        if t.state.len() != sd || t.features.len() != row || t.actions.len() != n {
            return false;
        }
        let k = self.next;
        let b = &mut self.batch;
        b.state[k * sd..(k + 1) * sd].copy_from_slice(&t.state);
        b.features[k * row..(k + 1) * row].copy_from_slice(&t.features);
        b.actions[k * n..(k + 1) * n].copy_from_slice(&t.actions);
        b.reward[k] = t.reward;
        b.done[k] = if t.done { 1.0 } else { 0.0 };
        let fill = |dst: &mut [f32], src: &[f32]| {
            if src.len() == dst.len() { dst.copy_from_slice(src) } else { dst.fill(0.0) }
        };
        fill(&mut b.next_state[k * sd..(k + 1) * sd], &t.next_state);
        fill(&mut b.next_features[k * row..(k + 1) * row], &t.next_features);
        self.next = (k + 1) % self.capacity;
        self.len = (self.len + 1).min(self.capacity);
        self.pushed += 1;
        true
    }

    /// The transition in slot `k` (0 = the oldest held).
    pub fn get(&self, k: usize) -> Option<Transition> {
        if k >= self.len {
            return None;
        }
        let start = if self.len < self.capacity { 0 } else { self.next };
        let j = (start + k) % self.capacity;
        let mut one = ReplayBatch::default();
        self.copy_row(j, &mut one);
        Some(Transition {
            state: one.state,
            features: one.features,
            actions: one.actions,
            reward: one.reward[0],
            next_state: one.next_state,
            next_features: one.next_features,
            done: one.done[0] > 0.5,
        })
    }

    fn copy_row(&self, j: usize, out: &mut ReplayBatch) {
        let (sd, row, n, b) = (self.state_dim, self.row, self.agents, &self.batch);
        out.state.extend_from_slice(&b.state[j * sd..(j + 1) * sd]);
        out.features.extend_from_slice(&b.features[j * row..(j + 1) * row]);
        out.actions.extend_from_slice(&b.actions[j * n..(j + 1) * n]);
        out.reward.push(b.reward[j]);
        out.next_state.extend_from_slice(&b.next_state[j * sd..(j + 1) * sd]);
        out.next_features.extend_from_slice(&b.next_features[j * row..(j + 1) * row]);
        out.done.push(b.done[j]);
        out.size += 1;
    }

    /// `size` transitions drawn uniformly with replacement (empty when the buffer is).
    pub fn sample(&self, size: usize, rng: &mut Rng) -> ReplayBatch {
        let mut out = ReplayBatch::default();
        if self.len == 0 {
            return out;
        }
        for _ in 0..size {
            let j = rng.random_range(0..self.len);
            self.copy_row(j, &mut out);
        }
        out
    }

    /// The contents as named tensors (for saving).
    pub fn to_tensors(&self) -> NnResult<BTreeMap<String, Tensor>> {
        let b = &self.batch;
        let dev = device();
        let mut t = BTreeMap::new();
        let c = self.capacity;
        t.insert("state".into(), Tensor::from_slice(&b.state, (c, self.state_dim), &dev)?);
        t.insert("features".into(), Tensor::from_slice(&b.features, (c, self.row), &dev)?);
        t.insert("actions".into(), Tensor::from_slice(&b.actions, (c, self.agents), &dev)?);
        t.insert("reward".into(), Tensor::from_slice(&b.reward, c, &dev)?);
        t.insert("next_state".into(), Tensor::from_slice(&b.next_state, (c, self.state_dim), &dev)?);
        t.insert("next_features".into(), Tensor::from_slice(&b.next_features, (c, self.row), &dev)?);
        t.insert("done".into(), Tensor::from_slice(&b.done, c, &dev)?);
        let counters = [self.len as f64, self.next as f64, self.pushed as f64];
        t.insert("counters".into(), Tensor::from_slice(&counters, 3, &dev)?);
        Ok(t)
    }

    /// Restores what [`ReplayBuffer::to_tensors`] wrote; None when the sizes do not fit.
    pub fn from_tensors(&mut self, t: &BTreeMap<String, Tensor>) -> Option<()> {
        let f32s = |k: &str| t.get(k)?.flatten_all().ok()?.to_vec1::<f32>().ok();
        let b = ReplayBatch {
            size: self.capacity,
            state: f32s("state")?,
            features: f32s("features")?,
            actions: t.get("actions")?.flatten_all().ok()?.to_vec1::<u32>().ok()?,
            reward: f32s("reward")?,
            next_state: f32s("next_state")?,
            next_features: f32s("next_features")?,
            done: f32s("done")?,
        };
        let c = t.get("counters")?.to_vec1::<f64>().ok()?;
        let fits = b.state.len() == self.batch.state.len()
            && b.features.len() == self.batch.features.len()
            && b.actions.len() == self.batch.actions.len()
            && c.len() == 3;
        if !fits {
            return None;
        }
        self.batch = b;
        (self.len, self.next, self.pushed) = (c[0] as usize, c[1] as usize, c[2] as u64);
        Some(())
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::rng::{Stream, substream};

    fn t(k: u32) -> Transition {
        Transition {
            state: vec![k as f32; 2],
            features: vec![k as f32 + 0.5; 3],
            actions: vec![k],
            reward: k as f32,
            next_state: vec![-(k as f32); 2],
            next_features: Vec::new(),
            done: k.is_multiple_of(2),
        }
    }

    #[test]
    fn a_full_buffer_overwrites_the_oldest() {
        let mut b = ReplayBuffer::new(3, 2, 1, 3);
        for k in 0..5 {
            assert!(b.push(&t(k)));
        }
        assert_eq!((b.len(), b.pushed()), (3, 5));
        let held: Vec<u32> = (0..3).map(|k| b.get(k).unwrap().actions[0]).collect();
        assert_eq!(held, vec![2, 3, 4]);
        // Missing next features are stored as zeros.
        assert_eq!(b.get(0).unwrap().next_features, vec![0.0; 3]);
        assert!(b.get(0).unwrap().done);
        assert!(b.get(3).is_none());
        assert!(!b.push(&Transition { state: vec![0.0], ..t(0) }), "a wrong-sized transition was stored");
    }

    #[test]
    fn sampling_is_uniform_seeded_and_draws_only_held_rows() {
        let mut b = ReplayBuffer::new(10, 2, 1, 3);
        for k in 0..4 {
            b.push(&t(k));
        }
        let s1 = b.sample(4000, &mut substream(5, Stream::Learn, 1));
        let s2 = b.sample(4000, &mut substream(5, Stream::Learn, 1));
        assert_eq!(s1, s2);
        let mut counts = [0usize; 4];
        for (k, &a) in s1.actions.iter().enumerate() {
            counts[a as usize] += 1;
            assert_eq!(s1.reward[k], a as f32);
            assert_eq!(s1.state[2 * k], a as f32);
        }
        // 1000 expected each; 5 sigma is ~137.
        assert!(counts.iter().all(|&c| (860..1140).contains(&c)), "{counts:?}");
    }

    #[test]
    fn tensors_round_trip() {
        let mut b = ReplayBuffer::new(3, 2, 1, 3);
        for k in 0..4 {
            b.push(&t(k));
        }
        let mut c = ReplayBuffer::new(3, 2, 1, 3);
        c.from_tensors(&b.to_tensors().unwrap()).unwrap();
        assert_eq!((c.len(), c.pushed()), (3, 4));
        assert_eq!(
            (0..3).map(|k| c.get(k)).collect::<Vec<_>>(),
            (0..3).map(|k| b.get(k)).collect::<Vec<_>>()
        );
        assert!(ReplayBuffer::new(4, 2, 1, 3).from_tensors(&b.to_tensors().unwrap()).is_none());
    }
}
