//! The per-agent Q-network shared by every agent, Q_i(o_i, extra_i, .), and the feature vector it
//! reads: RMIX's role network (extra = one-hot of the initial intent g'_i, the paper's
//! RL_HI(o_i; g'_i); optionally the histogram of the initial intents heard from the agents in
//! reach, `messages`; actions = roles) and CIHRL's goal network (extra = one-hot of the own
//! current goal and the histogram of the neighbours' goals, actions = the goals of G).
//!
//! Features are scaled to about [-1, 1]: positions and the relative positions of the pursuer and
//! the targets per arena half width, rays per ray range. Only o_i and messages from agents in
//! reach enter, so the network is decentralised as the paper's agent network.

use crate::check::config_section;
use serde::{Deserialize, Serialize};

use crate::env::Observation;
use crate::nn::{Activation, Mlp, NnResult, ParamStore, Tensor, matrix};
use crate::world::GoalId;

config_section! {
    /// The agent network's shape (`[rmix.agent]`, `[cihrl.agent]`).
    #[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
    #[serde(default, deny_unknown_fields)]
    pub struct QNetConfig {
        /// Hidden layer widths of the MLP. Default (pymarl's rnn_hidden_dim is 64).
        pub hidden: Vec<usize> = vec![64, 64],
        /// Append a one-hot agent index to the input (pymarl's obs_agent_id). Default false, so one
        /// network serves any swarm size.
        pub agent_id: bool = false,
        /// Append what the agents in reach said: their initial intents (RMIX) or broadcast goals
        /// (CIHRL), as the share naming each goal. Default true here and in `[cihrl.agent]` (CIHRL's
        /// consensus messages); `[rmix.agent]` defaults to false, the paper's RL_HI(o_i; g'_i) whose
        /// roles are chosen before any exchange.
        pub messages: bool = true,
    }
}

impl QNetConfig {
    /// The `[rmix.agent]` default: no messages, as Eq. (rl).
    pub fn roles_default() -> Self {
        Self { messages: false, ..Self::default() }
    }
}

fn yes() -> bool {
    true
}

/// What the actions of the network are, and so what the extra input is.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum ActionKind {
    /// RMIX: actions are roles, extra input = one-hot g'_i + neighbours' intent histogram.
    Roles,
    /// CIHRL: actions are goals, extra input = one-hot own goal + neighbours' goal histogram.
    Goals,
}

/// The sizes that fix the feature layout and the action count.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct FeatureSpec {
    /// What the actions are.
    pub kind: ActionKind,
    /// Active target slots K (`targets.active`).
    pub targets: usize,
    /// Range rays (`sensors.rays`).
    pub rays: usize,
    /// Goal grid points |G|.
    pub goals: usize,
    /// Agents n when the agent id is an input, else None.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub agents: Option<usize>,
    /// Whether the heard intents / goals are an input ([`QNetConfig::messages`]; headers written
    /// before the option existed had them).
    #[serde(default = "yes")]
    pub messages: bool,
    /// Number of actions (roles of `policy.roles`, or |G|).
    pub actions: usize,
}

/// Scales of the observation, from the config.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct FeatureScale {
    /// Arena half width, in m (positions, and the pursuer's and targets' relative positions).
    pub half_width: f64,
    /// Ray range, in m.
    pub ray_range: f64,
}

/// The observation part: own state (4), pursuer (seen flag, relative position, velocity: 5),
/// targets (relative position, urgency: 3 per slot), rays, neighbour count (1).
const OWN: usize = 4 + 5 + 1;

impl FeatureSpec {
    /// The input width of the network.
    pub fn dim(&self) -> usize {
        OWN + 3 * self.targets
            + self.rays
            + self.goals * (1 + usize::from(self.messages))
            + self.agents.unwrap_or(0)
    }

    /// Appends agent `i`'s features to `out`. For roles `intent` is g'_i and `neighbour_goals`
    /// the initial intents of the agents in reach; for goals the own current goal is `o.goal`
    /// and `neighbour_goals` are the goals of the agents in reach.
    pub fn encode(
        &self,
        o: &Observation,
        scale: &FeatureScale,
        intent: GoalId,
        neighbour_goals: &[GoalId],
        out: &mut Vec<f32>,
    ) {
        let start = out.len();
        let h = scale.half_width;
        out.extend([(o.position.x / h) as f32, (o.position.y / h) as f32]);
        out.extend([o.velocity.x as f32, o.velocity.y as f32]);
        match &o.pursuer {
            Some(e) => {
                let d = (e.position - o.position) / h;
                out.extend([1.0, d.x as f32, d.y as f32, e.velocity.x as f32, e.velocity.y as f32]);
            }
            None => out.extend([0.0; 5]),
        }
        for k in 0..self.targets {
            match o.targets.get(k) {
                Some(t) => {
                    let d = (t.position - o.position) / h;
                    out.extend([d.x as f32, d.y as f32, t.urgency as f32]);
                }
                None => out.extend([0.0; 3]),
            }
        }
        for k in 0..self.rays {
            out.push(o.rays.get(k).map_or(1.0, |r| (r / scale.ray_range) as f32));
        }
        out.push(o.neighbours.len() as f32 / 8.0);
        let hot = out.len();
        // One-hot g'_i (roles) or the own current goal (goals), then (with messages) the share of
        // the agents in reach heard naming each goal (their initial intents, resp. their goals).
        let own = match self.kind {
            ActionKind::Roles => intent,
            ActionKind::Goals => o.goal,
        };
        let heard = if self.messages { self.goals } else { 0 };
        out.extend(std::iter::repeat_n(0.0, self.goals + heard));
        if own < self.goals {
            out[hot + own] = 1.0;
        }
        if self.messages {
            let w = 1.0 / neighbour_goals.len().max(1) as f32;
            for &g in neighbour_goals.iter().filter(|&&g| g < self.goals) {
                out[hot + self.goals + g] += w;
            }
        }
        if let Some(n) = self.agents {
            let id = out.len();
            out.extend(std::iter::repeat_n(0.0, n));
            if o.agent < n {
                out[id + o.agent] = 1.0;
            }
        }
        debug_assert_eq!(out.len() - start, self.dim());
    }
}

/// The shared agent network: an MLP from features to one Q-value per action.
#[derive(Clone, Debug)]
pub struct QNet {
    mlp: Mlp,
    spec: FeatureSpec,
}

impl QNet {
    /// Builds the network in `store` under `name` (ReLU between layers, as pymarl's agents).
    pub fn new(store: &mut ParamStore, name: &str, spec: FeatureSpec, cfg: &QNetConfig) -> NnResult<Self> {
        let mlp = Mlp::new(store, name, spec.dim(), &cfg.hidden, spec.actions, Activation::Relu, 1.0)?;
        Ok(Self { mlp, spec })
    }

    /// The feature layout.
    pub fn spec(&self) -> &FeatureSpec {
        &self.spec
    }

    /// Q-values `[batch, actions]` of features `[batch, dim]`.
    pub fn forward(&self, x: &Tensor) -> NnResult<Tensor> {
        self.mlp.forward(x)
    }

    /// Q-values of `rows` feature rows (row-major), as plain numbers.
    pub fn q_values(&self, features: &[f32], rows: usize) -> NnResult<Vec<Vec<f32>>> {
        let x = matrix(features, rows, self.spec.dim())?;
        Ok(self.forward(&x)?.to_vec2::<f32>()?)
    }
}

/// The index of the largest value (ties to the lower index; NaN never wins).
pub fn argmax(q: &[f32]) -> usize {
    q.iter().enumerate().fold((0, f32::NEG_INFINITY), |b, (i, &v)| if v > b.1 { (i, v) } else { b }).0
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::env::PursuerSighting;
    use crate::math::vec2;
    use crate::rng::{Stream, substream};
    use crate::world::Target;

    fn spec(kind: ActionKind) -> FeatureSpec {
        FeatureSpec { kind, targets: 2, rays: 2, goals: 3, agents: Some(2), actions: 3, messages: true }
    }

    #[test]
    fn features_are_laid_out_and_scaled_as_documented() {
        let o = Observation {
            agent: 1,
            position: vec2(5.0, -5.0),
            velocity: vec2(0.5, 0.0),
            pursuer: Some(PursuerSighting { position: vec2(6.5, -5.0), velocity: vec2(0.0, 0.25) }),
            targets: vec![Target { goal: 2, position: vec2(0.0, 5.0), urgency: 0.5 }],
            rays: vec![3.0, 1.5],
            goal: 1,
            neighbours: vec![0, 2],
        };
        let scale = FeatureScale { half_width: 10.0, ray_range: 3.0 };
        let mut out = Vec::new();
        spec(ActionKind::Roles).encode(&o, &scale, 2, &[0, 0, 2], &mut out);
        let want = [
            0.5,
            -0.5,
            0.5,
            0.0, // own
            1.0,
            0.15,
            0.0,
            0.0,
            0.25, // pursuer 1.5 m east of it (per half width 10 m), seen
            -0.5,
            1.0,
            0.5,
            0.0,
            0.0,
            0.0, // one active target, one empty slot
            1.0,
            0.5,
            0.25, // rays, 2 neighbours / 8
            0.0,
            0.0,
            1.0, // intent 2
            2.0 / 3.0,
            0.0,
            1.0 / 3.0, // two neighbours intend 0, one intends 2
            0.0,
            1.0, // agent 1 of 2
        ];
        assert_eq!(out, want);
        out.clear();
        spec(ActionKind::Goals).encode(&o, &scale, 0, &[0, 2, 2, 2], &mut out);
        assert_eq!(out.len(), spec(ActionKind::Goals).dim());
        assert_eq!(&out[18..24], &[0.0, 1.0, 0.0, 0.25, 0.0, 0.75]);
        // Without messages (the paper's RL_HI(o_i; g'_i)) the heard part is gone, the rest stays.
        let quiet = FeatureSpec { messages: false, ..spec(ActionKind::Roles) };
        out.clear();
        quiet.encode(&o, &scale, 2, &[0, 0, 2], &mut out);
        assert_eq!(quiet.dim(), spec(ActionKind::Roles).dim() - 3);
        assert_eq!(out, [&want[..21], &want[24..]].concat());
    }

    #[test]
    fn argmax_takes_the_first_best_and_skips_nan() {
        assert_eq!(argmax(&[1.0, 3.0, 3.0]), 1);
        assert_eq!(argmax(&[f32::NAN, -1.0]), 1);
    }

    #[test]
    fn the_network_gives_one_value_per_action() {
        let mut store = ParamStore::new(substream(0, Stream::Learn, 0));
        let net = QNet::new(&mut store, "agent", spec(ActionKind::Roles), &QNetConfig::default()).unwrap();
        let rows = vec![0.1; 2 * net.spec().dim()];
        let q = net.q_values(&rows, 2).unwrap();
        assert_eq!((q.len(), q[0].len()), (2, 3));
        assert_eq!(q[0], q[1]);
    }
}
