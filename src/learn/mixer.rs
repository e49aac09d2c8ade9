//! The mixers that combine the agents' chosen Q-values into Q_tot(s, k): RMIX's monotonic
//! hypernetwork mixer (QMIX-style) and VDN's plain sum.
//!
//! RMIX (paper III-B): hypernetworks conditioned on the global state s give W1 (N x E), b1 (E),
//! W2 (E) and V(s); `Q_tot = W2^T act(Q W1 + b1) + V(s)` with |W1|, |W2| (absolute values, as
//! pymarl), so dQ_tot/dQ_i >= 0 by construction. The hidden activation is ELU by default (the
//! paper writes ReLU: `activation = "relu"`); the paper's outer ReLU on Q_tot is optional
//! (`outer_relu`), off by default because it pins Q_tot >= 0 under negative rewards.

use serde::{Deserialize, Serialize};

use crate::nn::{Activation, Linear, Module, NnResult, ParamStore, Tensor};

/// Which mixer (`rmix.mixer`).
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum MixerKind {
    /// The monotonic hypernetwork mixer.
    #[default]
    Rmix,
    /// Value decomposition: Q_tot = sum_i Q_i.
    Vdn,
}

impl MixerKind {
    /// The name in configs and files.
    pub fn name(self) -> &'static str {
        match self {
            MixerKind::Rmix => "rmix",
            MixerKind::Vdn => "vdn",
        }
    }
}

/// The mixer's shape.
#[derive(Clone, Debug, PartialEq)]
pub struct MixerShape {
    /// Which mixer.
    pub kind: MixerKind,
    /// Agents N.
    pub agents: usize,
    /// Global state width |s|.
    pub state_dim: usize,
    /// Mixing width E (pymarl's mixing_embed_dim).
    pub embed: usize,
    /// 1: each hypernetwork is one linear layer; 2: linear-ReLU-linear (pymarl's hypernet_layers).
    pub hypernet_layers: usize,
    /// Hidden width of two-layer hypernetworks (pymarl's hypernet_embed).
    pub hypernet_embed: usize,
    /// Hidden activation of the mixing network (ELU or ReLU).
    pub activation: Activation,
    /// ReLU on Q_tot (the paper's outer ReLU).
    pub outer_relu: bool,
}

/// A hypernetwork: s -> weights.
#[derive(Clone, Debug)]
struct Hyper {
    first: Linear,
    second: Option<Linear>,
}

impl Hyper {
    fn new(
        store: &mut ParamStore,
        name: &str,
        input: usize,
        hidden: usize,
        out: usize,
        layers: usize,
    ) -> NnResult<Self> {
        if layers >= 2 {
            let first = store.linear(&format!("{name}.0"), input, hidden)?;
            let second = Some(store.linear(&format!("{name}.1"), hidden, out)?);
            Ok(Self { first, second })
        } else {
            Ok(Self { first: store.linear(&format!("{name}.0"), input, out)?, second: None })
        }
    }

    fn forward(&self, s: &Tensor) -> NnResult<Tensor> {
        let h = self.first.forward(s)?;
        Ok(match &self.second {
            Some(l) => l.forward(&h.relu()?)?,
            None => h,
        })
    }
}

/// The RMIX or VDN mixer.
#[derive(Clone, Debug)]
pub struct Mixer {
    shape: MixerShape,
    w1: Option<Hyper>,
    b1: Option<Linear>,
    w2: Option<Hyper>,
    v: Option<Hyper>,
}

impl Mixer {
    /// Creates the mixer's parameters in `store` under `name` (none for VDN).
    pub fn new(store: &mut ParamStore, name: &str, shape: MixerShape) -> NnResult<Self> {
        if shape.kind == MixerKind::Vdn {
            return Ok(Self { shape, w1: None, b1: None, w2: None, v: None });
        }
        let (s, e, he, l) = (shape.state_dim, shape.embed, shape.hypernet_embed, shape.hypernet_layers);
        let w1 = Hyper::new(store, &format!("{name}.hyper_w_1"), s, he, e * shape.agents, l)?;
        let b1 = store.linear(&format!("{name}.hyper_b_1"), s, e)?;
        let w2 = Hyper::new(store, &format!("{name}.hyper_w_final"), s, he, e, l)?;
        // pymarl's V(s): linear-ReLU-linear of width E.
        let v = Hyper::new(store, &format!("{name}.V"), s, e, 1, 2)?;
        Ok(Self { shape, w1: Some(w1), b1: Some(b1), w2: Some(w2), v: Some(v) })
    }

    /// The shape.
    pub fn shape(&self) -> &MixerShape {
        &self.shape
    }

    /// Q_tot `[batch]` of the agents' values `qs` `[batch, N]` in states `s` `[batch, |s|]`.
    pub fn forward(&self, qs: &Tensor, s: &Tensor) -> NnResult<Tensor> {
        let (Some(w1), Some(b1), Some(w2), Some(v)) = (&self.w1, &self.b1, &self.w2, &self.v) else {
            return Ok(qs.sum(1)?);
        };
        let (b, n, e) = (qs.dim(0)?, self.shape.agents, self.shape.embed);
        let w1 = w1.forward(s)?.abs()?.reshape((b, n, e))?;
        let b1 = b1.forward(s)?.reshape((b, 1, e))?;
        let hidden = self.shape.activation.apply(&(qs.reshape((b, 1, n))?.matmul(&w1)? + b1)?)?;
        let w2 = w2.forward(s)?.abs()?.reshape((b, e, 1))?;
        let y = (hidden.matmul(&w2)?.reshape(b)? + v.forward(s)?.reshape(b)?)?;
        Ok(if self.shape.outer_relu { y.relu()? } else { y })
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::nn::matrix;
    use crate::rng::{Stream, substream};
    use rand::RngExt;

    fn shape(kind: MixerKind, activation: Activation, outer_relu: bool) -> MixerShape {
        MixerShape {
            kind,
            agents: 4,
            state_dim: 6,
            embed: 8,
            hypernet_layers: 2,
            hypernet_embed: 16,
            activation,
            outer_relu,
        }
    }

    fn q_tot(m: &Mixer, qs: &[f32], s: &[f32]) -> f32 {
        let qs = matrix(qs, 1, 4).unwrap();
        let s = matrix(s, 1, 6).unwrap();
        m.forward(&qs, &s).unwrap().to_vec1::<f32>().unwrap()[0]
    }

    #[test]
    fn q_tot_never_falls_when_an_agent_value_rises() {
        // Finite differences on random states and values: dQ_tot/dQ_i >= 0 for every agent,
        // for both hidden activations and with the outer ReLU.
        let mut rng = substream(1, Stream::Learn, 9);
        for (k, (act, outer)) in
            [(Activation::Elu, false), (Activation::Relu, false), (Activation::Elu, true)]
                .into_iter()
                .enumerate()
        {
            let mut store = ParamStore::new(substream(k as u64, Stream::Learn, 0));
            let m = Mixer::new(&mut store, "mixer", shape(MixerKind::Rmix, act, outer)).unwrap();
            let mut rising = 0;
            for _ in 0..50 {
                let s: Vec<f32> = (0..6).map(|_| rng.random_range(-2.0..2.0)).collect();
                let qs: Vec<f32> = (0..4).map(|_| rng.random_range(-5.0..5.0)).collect();
                let base = q_tot(&m, &qs, &s);
                for i in 0..4 {
                    let mut up = qs.clone();
                    up[i] += 0.05;
                    let d = q_tot(&m, &up, &s) - base;
                    assert!(d >= -1e-5, "dQ_tot/dQ_{i} = {} < 0 at s = {s:?}, q = {qs:?}", d / 0.05);
                    rising += usize::from(d > 1e-6);
                }
            }
            // Not trivially flat: most probes move Q_tot up.
            assert!(rising > 100, "only {rising} of 200 probes raised Q_tot");
        }
    }

    #[test]
    fn vdn_is_the_plain_sum_and_has_no_parameters() {
        let mut store = ParamStore::new(substream(0, Stream::Learn, 0));
        let m = Mixer::new(&mut store, "mixer", shape(MixerKind::Vdn, Activation::Elu, false)).unwrap();
        assert!(store.is_empty());
        assert_eq!(q_tot(&m, &[1.5, -2.0, 0.25, 4.0], &[9.0; 6]), 3.75);
    }

    #[test]
    fn the_outer_relu_floors_q_tot_at_zero() {
        let mut store = ParamStore::new(substream(2, Stream::Learn, 0));
        let m = Mixer::new(&mut store, "mixer", shape(MixerKind::Rmix, Activation::Elu, true)).unwrap();
        assert!(q_tot(&m, &[-50.0; 4], &[0.5; 6]) >= 0.0);
        assert_eq!(store.named().filter(|(n, _)| n.starts_with("mixer.hyper_w_1")).count(), 4);
    }
}
