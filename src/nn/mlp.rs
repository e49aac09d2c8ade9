//! [`Mlp`]: a stack of linear layers with one activation between them (none after the last), the
//! block every network in rally is made of (pursuer actor and critic, RMIX agent network and
//! hypernetworks, the CIHRL goal network).

use candle_core::Tensor;
use candle_nn::{Linear, Module};
use serde::{Deserialize, Serialize};

use super::{NnResult, ParamStore};

/// The activation between hidden layers.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum Activation {
    /// max(x, 0).
    Relu,
    /// tanh(x) (the usual choice of PPO implementations).
    #[default]
    Tanh,
    /// x for x > 0, e^x - 1 otherwise.
    Elu,
}

impl Activation {
    /// Applies the activation element-wise.
    pub fn apply(self, x: &Tensor) -> NnResult<Tensor> {
        Ok(match self {
            Activation::Relu => x.relu()?,
            Activation::Tanh => x.tanh()?,
            Activation::Elu => x.elu(1.0)?,
        })
    }
}

/// Linear layers `input -> hidden[0] -> ... -> output` with `activation` between them.
#[derive(Clone, Debug)]
pub struct Mlp {
    layers: Vec<Linear>,
    activation: Activation,
    input: usize,
    output: usize,
}

impl Mlp {
    /// Creates the layers in `store` as `name.0`, `name.1`, ...; the last layer's initialisation
    /// is scaled by `out_scale` (1.0 for the default).
    pub fn new(
        store: &mut ParamStore,
        name: &str,
        input: usize,
        hidden: &[usize],
        output: usize,
        activation: Activation,
        out_scale: f32,
    ) -> NnResult<Self> {
        let mut dims = Vec::with_capacity(hidden.len() + 2);
        dims.push(input);
        dims.extend_from_slice(hidden);
        dims.push(output);
        let last = dims.len() - 2;
        let layers = dims
            .windows(2)
            .enumerate()
            .map(|(k, w)| {
                let scale = if k == last { out_scale } else { 1.0 };
                store.linear_scaled(&format!("{name}.{k}"), w[0], w[1], scale)
            })
            .collect::<NnResult<Vec<_>>>()?;
        Ok(Self { layers, activation, input, output })
    }

    /// The output for a batch `[batch, input]` -> `[batch, output]`.
    pub fn forward(&self, x: &Tensor) -> NnResult<Tensor> {
        let mut h = x.clone();
        for (k, layer) in self.layers.iter().enumerate() {
            h = layer.forward(&h)?;
            if k + 1 < self.layers.len() {
                h = self.activation.apply(&h)?;
            }
        }
        Ok(h)
    }

    /// The input width.
    pub fn input_dim(&self) -> usize {
        self.input
    }

    /// The output width.
    pub fn output_dim(&self) -> usize {
        self.output
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::nn::matrix;
    use crate::rng::{Stream, substream};

    #[test]
    fn forward_matches_a_hand_computed_two_layer_net() {
        let mut store = ParamStore::new(substream(0, Stream::Learn, 0));
        let mlp = Mlp::new(&mut store, "m", 2, &[2], 1, Activation::Relu, 1.0).unwrap();
        // Overwrite with known weights: h = relu(W0 x + b0), y = W1 h + b1.
        let set = |name: &str, data: &[f32], rows: usize, cols: usize| {
            let (_, var) = store.named().find(|(n, _)| *n == name).unwrap();
            let t =
                if rows == 0 { crate::nn::vector(data).unwrap() } else { matrix(data, rows, cols).unwrap() };
            var.set(&t).unwrap();
        };
        set("m.0.weight", &[1.0, -1.0, 0.5, 2.0], 2, 2);
        set("m.0.bias", &[0.0, -1.0], 0, 0);
        set("m.1.weight", &[3.0, -2.0], 1, 2);
        set("m.1.bias", &[0.5], 0, 0);
        let x = matrix(&[1.0, 2.0, 3.0, -1.0], 2, 2).unwrap();
        let y = mlp.forward(&x).unwrap().flatten_all().unwrap().to_vec1::<f32>().unwrap();
        // x1 = (1, 2): h = relu(-1, 3.5) = (0, 3.5); y = -7 + 0.5 = -6.5.
        // x2 = (3, -1): h = relu(4, -1.5) = (4, 0); y = 12 + 0.5 = 12.5.
        assert_eq!(y, vec![-6.5, 12.5]);
        assert_eq!((mlp.input_dim(), mlp.output_dim()), (2, 1));
    }

    #[test]
    fn elu_and_tanh_match_their_formulas() {
        let x = crate::nn::vector(&[-1.0, 0.0, 2.0]).unwrap();
        let elu = Activation::Elu.apply(&x).unwrap().to_vec1::<f32>().unwrap();
        assert!((elu[0] - ((-1f32).exp() - 1.0)).abs() < 1e-6 && elu[1] == 0.0 && elu[2] == 2.0);
        let tanh = Activation::Tanh.apply(&x).unwrap().to_vec1::<f32>().unwrap();
        assert!((tanh[2] - 2f32.tanh()).abs() < 1e-6);
    }
}
