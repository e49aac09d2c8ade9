//! The mixers that combine the agents' chosen Q-values into Q_tot(s, k) (`rmix.mixer`): RMIX's
//! monotonic hypernetwork mixer (QMIX-style), VDN's plain sum, and the paper's "weighted sum".
//!
//! - `rmix`: hypernetworks conditioned on the global state s give W1 (N x E), b1 (E) and W2 (E);
//!   `Q_tot = W2^T act(Q W1 + b1) + b2` with |W1|, |W2| (absolute values, as pymarl), so
//!   dQ_tot/dQ_i >= 0 by construction. Options: `activation` ELU (default) or ReLU (the paper's);
//!   `outer_relu`, the paper's ReLU on Q_tot, off by default because it pins Q_tot >= 0 under
//!   negative rewards; `final_bias` "state" (default, pymarl's V(s), a linear-ReLU-linear of
//!   width E, tensors `NAME.V.*`) or "scalar" (the paper's b2 in R, one learned parameter
//!   `NAME.b_2`, initialised to 0). Paper form: relu + outer_relu + scalar.
//! - `vdn`: `Q_tot = sum_i Q_i`, no parameters.
//! - `weighted-vdn`: `Q_tot = sum_i |w_i| Q_i` (the paper's VDN of Sec. V, "a simple weighted
//!   sum"), one learned weight per agent in `NAME.agent_weights` `[N]`, initialised to 1 (so it
//!   starts as the plain sum), no state input; |w| keeps dQ_tot/dQ_i >= 0 as in the RMIX mixer.
//!
//! The parameters are drawn in a fixed order (W1, b1, W2, then V), so the defaults create the
//! same tensors with the same initial values as before the options existed.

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
    /// Q_tot = sum_i |w_i| Q_i with learned per-agent weights (1 at the start).
    #[serde(rename = "weighted-vdn")]
    WeightedVdn,
}

impl MixerKind {
    /// The name in configs and files.
    pub fn name(self) -> &'static str {
        match self {
            MixerKind::Rmix => "rmix",
            MixerKind::Vdn => "vdn",
            MixerKind::WeightedVdn => "weighted-vdn",
        }
    }
}

/// The last bias of the RMIX mixer (`rmix.final_bias`).
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum FinalBias {
    /// pymarl's state value V(s): linear(|s|, E)-ReLU-linear(E, 1).
    #[default]
    State,
    /// The paper's b2 in R: one learned scalar, the same in every state.
    Scalar,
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
    /// V(s) or the paper's scalar b2.
    pub final_bias: FinalBias,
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

/// The last bias: V(s) or a scalar `[1]`.
#[derive(Clone, Debug)]
enum Bias {
    State(Hyper),
    Scalar(Tensor),
}

/// What a mixer computes with.
#[derive(Clone, Debug)]
enum Params {
    Sum,
    Weighted(Tensor),
    Hyper { w1: Hyper, b1: Linear, w2: Hyper, bias: Bias },
}

/// The RMIX, VDN or weighted-VDN mixer.
#[derive(Clone, Debug)]
pub struct Mixer {
    shape: MixerShape,
    params: Params,
}

impl Mixer {
    /// Creates the mixer's parameters in `store` under `name` (none for VDN).
    pub fn new(store: &mut ParamStore, name: &str, shape: MixerShape) -> NnResult<Self> {
        let params = match shape.kind {
            MixerKind::Vdn => Params::Sum,
            MixerKind::WeightedVdn => {
                Params::Weighted(store.constant(&format!("{name}.agent_weights"), &[shape.agents], 1.0)?)
            }
            MixerKind::Rmix => {
                let (s, e, he, l) =
                    (shape.state_dim, shape.embed, shape.hypernet_embed, shape.hypernet_layers);
                let w1 = Hyper::new(store, &format!("{name}.hyper_w_1"), s, he, e * shape.agents, l)?;
                let b1 = store.linear(&format!("{name}.hyper_b_1"), s, e)?;
                let w2 = Hyper::new(store, &format!("{name}.hyper_w_final"), s, he, e, l)?;
                let bias = match shape.final_bias {
                    // pymarl's V(s): linear-ReLU-linear of width E.
                    FinalBias::State => Bias::State(Hyper::new(store, &format!("{name}.V"), s, e, 1, 2)?),
                    FinalBias::Scalar => Bias::Scalar(store.constant(&format!("{name}.b_2"), &[1], 0.0)?),
                };
                Params::Hyper { w1, b1, w2, bias }
            }
        };
        Ok(Self { shape, params })
    }

    /// The shape.
    pub fn shape(&self) -> &MixerShape {
        &self.shape
    }

    /// Q_tot `[batch]` of the agents' values `qs` `[batch, N]` in states `s` `[batch, |s|]`.
    pub fn forward(&self, qs: &Tensor, s: &Tensor) -> NnResult<Tensor> {
        let (w1, b1, w2, bias) = match &self.params {
            Params::Sum => return Ok(qs.sum(1)?),
            Params::Weighted(w) => return Ok(qs.broadcast_mul(&w.abs()?)?.sum(1)?),
            Params::Hyper { w1, b1, w2, bias } => (w1, b1, w2, bias),
        };
        let (b, n, e) = (qs.dim(0)?, self.shape.agents, self.shape.embed);
        let w1 = w1.forward(s)?.abs()?.reshape((b, n, e))?;
        let b1 = b1.forward(s)?.reshape((b, 1, e))?;
        let hidden = self.shape.activation.apply(&(qs.reshape((b, 1, n))?.matmul(&w1)? + b1)?)?;
        let w2 = w2.forward(s)?.abs()?.reshape((b, e, 1))?;
        let mixed = hidden.matmul(&w2)?.reshape(b)?;
        let y = match bias {
            Bias::State(v) => (mixed + v.forward(s)?.reshape(b)?)?,
            Bias::Scalar(b2) => mixed.broadcast_add(b2)?,
        };
        Ok(if self.shape.outer_relu { y.relu()? } else { y })
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::nn::matrix;
    use crate::rng::{Stream, substream};
    use rand::RngExt;

    fn shape(kind: MixerKind, activation: Activation, outer_relu: bool, final_bias: FinalBias) -> MixerShape {
        MixerShape {
            kind,
            agents: 4,
            state_dim: 6,
            embed: 8,
            hypernet_layers: 2,
            hypernet_embed: 16,
            activation,
            outer_relu,
            final_bias,
        }
    }

    fn q_tot(m: &Mixer, qs: &[f32], s: &[f32]) -> f32 {
        let qs = matrix(qs, 1, 4).unwrap();
        let s = matrix(s, 1, 6).unwrap();
        m.forward(&qs, &s).unwrap().to_vec1::<f32>().unwrap()[0]
    }

    /// Overwrites tensor `name` of `store` with `values`.
    fn set(store: &ParamStore, name: &str, values: &[f32]) {
        let (_, var) = store.named().find(|(n, _)| *n == name).unwrap();
        var.set(&Tensor::from_vec(values.to_vec(), values.len(), var.device()).unwrap()).unwrap();
    }

    #[test]
    fn q_tot_never_falls_when_an_agent_value_rises() {
        // Finite differences on random states and values: dQ_tot/dQ_i >= 0 for every agent, for
        // both hidden activations, with the outer ReLU, with the scalar b2 (the paper's form), and
        // for the weighted sum with raw weights of both signs (|w| is what keeps it monotonic).
        use {Activation::*, FinalBias::*, MixerKind::*};
        let mut rng = substream(1, Stream::Learn, 9);
        let cases = [
            (Rmix, Elu, false, State),
            (Rmix, Relu, false, State),
            (Rmix, Elu, true, State),
            (Rmix, Elu, false, Scalar),
            (Rmix, Relu, true, Scalar),
            (WeightedVdn, Elu, false, State),
        ];
        for (k, (kind, act, outer, bias)) in cases.into_iter().enumerate() {
            let mut store = ParamStore::new(substream(k as u64, Stream::Learn, 0));
            let m = Mixer::new(&mut store, "mixer", shape(kind, act, outer, bias)).unwrap();
            if kind == WeightedVdn {
                set(&store, "mixer.agent_weights", &[0.5, -1.5, 2.0, -0.25]);
            } else if bias == Scalar {
                set(&store, "mixer.b_2", &[-0.3]);
            }
            let mut rising = 0;
            for _ in 0..50 {
                let s: Vec<f32> = (0..6).map(|_| rng.random_range(-2.0..2.0)).collect();
                let qs: Vec<f32> = (0..4).map(|_| rng.random_range(-5.0..5.0)).collect();
                let base = q_tot(&m, &qs, &s);
                for i in 0..4 {
                    let mut up = qs.clone();
                    up[i] += 0.05;
                    let d = q_tot(&m, &up, &s) - base;
                    assert!(
                        d >= -1e-5,
                        "{kind:?} {act:?} outer {outer} {bias:?}: dQ_tot/dQ_{i} = {} < 0",
                        d / 0.05
                    );
                    rising += usize::from(d > 1e-6);
                }
            }
            // Not trivially flat: most probes move Q_tot up.
            assert!(
                rising > 100,
                "{kind:?} {act:?} outer {outer} {bias:?}: only {rising} of 200 probes raised Q_tot"
            );
        }
    }

    #[test]
    fn vdn_is_the_plain_sum_and_has_no_parameters() {
        let mut store = ParamStore::new(substream(0, Stream::Learn, 0));
        let m =
            Mixer::new(&mut store, "mixer", shape(MixerKind::Vdn, Activation::Elu, false, FinalBias::State))
                .unwrap();
        assert!(store.is_empty());
        assert_eq!(q_tot(&m, &[1.5, -2.0, 0.25, 4.0], &[9.0; 6]), 3.75);
    }

    #[test]
    fn weighted_vdn_starts_as_the_plain_sum_and_then_weighs_each_agent() {
        let mut store = ParamStore::new(substream(0, Stream::Learn, 0));
        let kind = MixerKind::WeightedVdn;
        let m =
            Mixer::new(&mut store, "mixer", shape(kind, Activation::Elu, false, FinalBias::State)).unwrap();
        assert_eq!((store.len(), store.named().next().unwrap().0), (4, "mixer.agent_weights"));
        // Two rows by hand: 1.5 - 2 + 0.25 + 4 = 3.75 and -1 + 0.5 + 2 - 3.5 = -2; s is not read.
        let qs = matrix(&[1.5, -2.0, 0.25, 4.0, -1.0, 0.5, 2.0, -3.5], 2, 4).unwrap();
        let at = |s: f32| m.forward(&qs, &matrix(&[s; 12], 2, 6).unwrap()).unwrap().to_vec1::<f32>().unwrap();
        assert_eq!(at(0.0), vec![3.75, -2.0]);
        assert_eq!(at(7.0), vec![3.75, -2.0]);
        // Raw w = (0.5, -1.5, 2, -0.25) weighs by |w| = (0.5, 1.5, 2, 0.25):
        // 0.75 - 3 + 0.5 + 1 = -0.75 and -0.5 + 0.75 + 4 - 0.875 = 3.375.
        set(&store, "mixer.agent_weights", &[0.5, -1.5, 2.0, -0.25]);
        assert_eq!(at(0.0), vec![-0.75, 3.375]);
    }

    #[test]
    fn the_scalar_b2_is_one_parameter_and_the_state_bias_keeps_its_tensors() {
        // E = 16, N = 8, |s| = 10, two-layer hypernetworks of width 64:
        // hyper_w_1 (10*64 + 64) + (64*128 + 128) = 9024, hyper_b_1 10*16 + 16 = 176,
        // hyper_w_final (10*64 + 64) + (64*16 + 16) = 1744, b2 1: 10945;
        // V(s) instead of b2: (10*16 + 16) + (16 + 1) = 193, so 11137.
        let count = |final_bias| {
            let s = MixerShape {
                kind: MixerKind::Rmix,
                agents: 8,
                state_dim: 10,
                embed: 16,
                hypernet_layers: 2,
                hypernet_embed: 64,
                activation: Activation::Relu,
                outer_relu: true,
                final_bias,
            };
            let mut store = ParamStore::new(substream(3, Stream::Learn, 0));
            Mixer::new(&mut store, "mixer", s).unwrap();
            let names: Vec<String> = store.named().map(|(n, _)| n.to_string()).collect();
            (store.len(), names)
        };
        let (scalar, names) = count(FinalBias::Scalar);
        assert_eq!(scalar, 10945);
        assert!(names.contains(&"mixer.b_2".to_string()) && !names.iter().any(|n| n.starts_with("mixer.V")));
        let (state, names) = count(FinalBias::State);
        assert_eq!(state, 11137);
        let v: Vec<&String> = names.iter().filter(|n| n.starts_with("mixer.V")).collect();
        assert_eq!(v, ["mixer.V.0.bias", "mixer.V.0.weight", "mixer.V.1.bias", "mixer.V.1.weight"]);
    }

    #[test]
    fn the_shipped_checkpoints_still_load_into_the_default_mixer() {
        // models/{rmix,cihrl}.safetensors were trained before `final_bias` existed: 8 agents,
        // |s| = 42, E = 32. The default ("state") must find every one of their mixer tensors.
        for file in ["rmix", "cihrl"] {
            let path =
                std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join(format!("models/{file}.safetensors"));
            let bytes = std::fs::read(&path).unwrap();
            let build = |final_bias| {
                let mut store = ParamStore::new(substream(0, Stream::Learn, 0));
                let s = MixerShape {
                    kind: MixerKind::Rmix,
                    agents: 8,
                    state_dim: 42,
                    embed: 32,
                    hypernet_layers: 2,
                    hypernet_embed: 64,
                    activation: Activation::Elu,
                    outer_relu: false,
                    final_bias,
                };
                Mixer::new(&mut store, "mixer", s).unwrap();
                store
            };
            let store = build(FinalBias::State);
            store.load_bytes(&path, &bytes, Some("mixer.")).unwrap();
            let file_tensors =
                candle_core::safetensors::load_buffer(&bytes, &candle_core::Device::Cpu).unwrap();
            for (name, var) in store.named() {
                let want = file_tensors[name].flatten_all().unwrap().to_vec1::<f32>().unwrap();
                assert_eq!(var.flatten_all().unwrap().to_vec1::<f32>().unwrap(), want, "{file}: {name}");
            }
            let err = build(FinalBias::Scalar).load_bytes(&path, &bytes, Some("mixer.")).unwrap_err();
            assert!(err.to_string().contains("mixer.b_2"), "{err}");
        }
    }

    #[test]
    fn the_outer_relu_floors_q_tot_at_zero() {
        for bias in [FinalBias::State, FinalBias::Scalar] {
            let mut store = ParamStore::new(substream(2, Stream::Learn, 0));
            let m =
                Mixer::new(&mut store, "mixer", shape(MixerKind::Rmix, Activation::Elu, true, bias)).unwrap();
            if bias == FinalBias::Scalar {
                set(&store, "mixer.b_2", &[-100.0]);
            }
            assert!(q_tot(&m, &[-50.0; 4], &[0.5; 6]) >= 0.0);
            assert_eq!(store.named().filter(|(n, _)| n.starts_with("mixer.hyper_w_1")).count(), 4);
        }
    }
}
