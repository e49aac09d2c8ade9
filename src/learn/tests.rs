//! The learner on hand-built problems: a TD update moves Q_tot towards its target, uniformly
//! random data teaches a context-dependent joint action, the target network follows by the
//! soft-update formula, a checkpoint round-trips bit for bit, the `double_q = false` target is the
//! max over joint actions, and the paper preset (`configs/presets/rmix-paper.toml`) trains.

use rand::RngExt;

use super::*;
use crate::policy::{ActionKind, FeatureSpec, argmax};
use crate::rng::{Stream, substream};

fn spec() -> FeatureSpec {
    FeatureSpec {
        kind: ActionKind::Roles,
        targets: 1,
        rays: 1,
        goals: 1,
        agents: None,
        actions: 2,
        messages: true,
    }
}

fn cfg(mixer: MixerKind) -> RmixConfig {
    RmixConfig {
        mixer,
        lr: 1e-2,
        grad_norm_clip: 0.0,
        target_update_interval_or_tau: 0.1,
        ..RmixConfig::default()
    }
}

/// Two agents, one terminal transition with reward 1: the target is exactly 1.
fn batch(dim: usize) -> ReplayBatch {
    let mut b = ReplayBuffer::new(4, 3, 2, dim);
    let feats: Vec<f32> = (0..2 * dim).map(|k| (k % 5) as f32 * 0.2 - 0.4).collect();
    b.push(&Transition {
        state: vec![0.3, -0.2, 0.5],
        features: feats,
        actions: vec![0, 1],
        reward: 1.0,
        next_state: Vec::new(),
        next_features: Vec::new(),
        done: true,
    });
    b.sample(8, &mut crate::rng::substream(0, crate::rng::Stream::Learn, 1))
}

#[test]
fn a_td_update_moves_q_tot_towards_the_target() {
    for mixer in [MixerKind::Rmix, MixerKind::Vdn, MixerKind::WeightedVdn] {
        let mut l = QLearner::new(&cfg(mixer), spec(), 2, 3, 4).unwrap();
        let b = batch(spec().dim());
        let y = crate::nn::scalar(&l.targets(&b).unwrap().mean_all().unwrap()).unwrap();
        assert!((y - 1.0).abs() < 1e-6, "{mixer:?}: a terminal target is the reward, got {y}");
        let before = crate::nn::scalar(&l.q_tot(&b).unwrap().mean_all().unwrap()).unwrap();
        let first = l.update(&b).unwrap();
        assert!((first.q_tot - before).abs() < 1e-6 && (first.loss - (before - 1.0).powi(2)).abs() < 1e-4);
        let mut last = first;
        for _ in 0..200 {
            last = l.update(&b).unwrap();
        }
        let after = crate::nn::scalar(&l.q_tot(&b).unwrap().mean_all().unwrap()).unwrap();
        assert!((after - 1.0).abs() < 0.5 * (before - 1.0).abs(), "{mixer:?}: {before} -> {after}, target 1");
        assert!(last.loss < 0.1 * first.loss, "{mixer:?}: loss {} -> {}", first.loss, last.loss);
    }
}

/// Both agents' features (and the state) carry a context bit c as -1 / +1 in their first entry.
fn context_features(c: u32, dim: usize) -> Vec<f32> {
    let mut f = vec![0.0; 2 * dim];
    f[0] = c as f32 * 2.0 - 1.0;
    f[dim] = f[0];
    f
}

#[test]
fn uniformly_random_data_teaches_the_context_dependent_joint_action() {
    // Two agents, two actions, one terminal step: both play c -> 1, both play 1 - c -> 0.5, a mix
    // -> 0. Under uniformly random partners playing c is worth 0.5 and 1 - c 0.25, so both the
    // monotonic mixer and the sum must learn "play c" in both contexts.
    let dim = spec().dim();
    for mixer in [MixerKind::Rmix, MixerKind::Vdn, MixerKind::WeightedVdn] {
        let c = RmixConfig { mixer, lr: 5e-3, ..RmixConfig::default() };
        let mut l = QLearner::new(&c, spec(), 2, 3, 7).unwrap();
        let mut buf = ReplayBuffer::new(512, 3, 2, dim);
        let mut rng = substream(0, Stream::Learn, 9);
        for _ in 0..512 {
            let ctx = rng.random_range(0..2u32);
            let a = vec![rng.random_range(0..2u32), rng.random_range(0..2u32)];
            let reward = match (a[0] == a[1], a[0] == ctx) {
                (true, true) => 1.0,
                (true, false) => 0.5,
                _ => 0.0,
            };
            let features = context_features(ctx, dim);
            let state = vec![features[0], 0.0, 1.0];
            assert!(buf.push(&Transition {
                state,
                features,
                actions: a,
                reward,
                done: true,
                ..Default::default()
            }));
        }
        let untrained: Vec<usize> = (0..2)
            .map(|ctx| argmax(&l.agent().q_values(&context_features(ctx, dim), 2).unwrap()[0]))
            .collect();
        assert_eq!(untrained[0], untrained[1], "{mixer:?}: the untrained net already tells contexts apart");
        for k in 0..400 {
            l.update(&buf.sample(64, &mut substream(0, Stream::Learn, 100 + k))).unwrap();
        }
        for ctx in 0..2 {
            let q = l.agent().q_values(&context_features(ctx, dim), 2).unwrap();
            for (i, row) in q.iter().enumerate() {
                assert_eq!(argmax(row), ctx as usize, "{mixer:?}: agent {i} in context {ctx}: {row:?}");
            }
        }
    }
}

#[test]
fn the_target_network_follows_by_the_soft_update_formula() {
    let mut l = QLearner::new(&cfg(MixerKind::Rmix), spec(), 2, 3, 4).unwrap();
    // Copied out now: snapshots share storage with the variables, which updates overwrite in place.
    let before_t: Vec<(String, Vec<f32>)> = l
        .target_store()
        .snapshot()
        .into_iter()
        .map(|(k, v)| (k, v.flatten_all().unwrap().to_vec1::<f32>().unwrap()))
        .collect();
    l.update(&batch(spec().dim())).unwrap();
    let online = l.store().snapshot();
    let after_t = l.target_store().snapshot();
    // theta' <- 0.1 theta + 0.9 theta', with theta the online weights after the step.
    for (name, t0) in &before_t {
        let (t1, o) = (after_t[name].flatten_all().unwrap(), online[name].flatten_all().unwrap());
        let (t1, o) = (t1.to_vec1::<f32>().unwrap(), o.to_vec1::<f32>().unwrap());
        for k in 0..t0.len() {
            let want = 0.1 * o[k] + 0.9 * t0[k];
            assert!((t1[k] - want).abs() < 1e-6, "{name}[{k}]: {} != {want}", t1[k]);
        }
    }
    // A hard interval copies every n updates only.
    let hard = RmixConfig { target_update_interval_or_tau: 2.0, ..cfg(MixerKind::Rmix) };
    let mut l = QLearner::new(&hard, spec(), 2, 3, 4).unwrap();
    let b = batch(spec().dim());
    let w = |s: &crate::nn::ParamStore| {
        s.snapshot()["agent.0.weight"].flatten_all().unwrap().to_vec1::<f32>().unwrap()
    };
    let t0 = w(l.target_store()).clone();
    l.update(&b).unwrap();
    assert_eq!(w(l.target_store()), t0);
    l.update(&b).unwrap();
    assert_eq!(w(l.target_store()), w(l.store()));
}

#[test]
fn a_checkpoint_round_trips_and_resumes_the_same_updates() {
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("rmix.safetensors");
    let b = batch(spec().dim());
    let mut a = QLearner::new(&cfg(MixerKind::Rmix), spec(), 2, 3, 4).unwrap();
    a.update(&b).unwrap();
    a.save(&path, true).unwrap();
    let mut c = QLearner::new(&cfg(MixerKind::Rmix), spec(), 2, 3, 99).unwrap();
    c.load(&path).unwrap();
    assert_eq!(c.updates(), 1);
    // Both continue identically.
    let (x, y) = (a.update(&b).unwrap(), c.update(&b).unwrap());
    assert_eq!(x, y);
    let q = |l: &QLearner| l.q_tot(&b).unwrap().to_vec1::<f32>().unwrap();
    assert_eq!(q(&a), q(&c));
    // A VDN learner has no mixer tensors: loading the RMIX checkpoint into it is refused.
    let mut v = QLearner::new(&cfg(MixerKind::Vdn), spec(), 2, 3, 4).unwrap();
    let err = v.load(&path).unwrap_err().to_string();
    assert!(err.contains("mixer."), "{err}");
}

/// The paper preset as the CLI resolves it (`--config configs/presets/rmix-paper.toml`).
fn paper() -> RmixConfig {
    let path = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("configs/presets/rmix-paper.toml");
    let layers = crate::config::Layers { files: vec![path], ..Default::default() };
    crate::config::resolve(&layers).unwrap().rmix
}

/// One non-terminal transition of two agents with reward 0.5.
fn step(dim: usize) -> ReplayBatch {
    let f = |k: usize| ((k * 7) % 11) as f32 * 0.15 - 0.7;
    ReplayBatch {
        size: 1,
        state: vec![0.3, -0.2, 0.5],
        features: (0..2 * dim).map(f).collect(),
        actions: vec![1, 0],
        reward: vec![0.5],
        next_state: vec![-0.4, 0.6, 0.1],
        next_features: (0..2 * dim).map(|k| f(k + 3)).collect(),
        done: vec![0.0],
    }
}

#[test]
fn the_paper_preset_is_the_papers_rmix_and_trains_with_finite_loss() {
    let c = paper();
    assert_eq!((c.mixer, c.activation, c.outer_relu), (MixerKind::Rmix, crate::nn::Activation::Relu, true));
    assert_eq!((c.final_bias, c.mixing_embed_dim, c.lr, c.double_q), (FinalBias::Scalar, 16, 1e-5, false));
    // The keys the preset leaves alone are the defaults (of `[rmix]`, whose agent reads no
    // messages).
    let d = crate::config::Config::default().rmix;
    let rest = RmixConfig {
        activation: d.activation,
        outer_relu: d.outer_relu,
        final_bias: d.final_bias,
        mixing_embed_dim: d.mixing_embed_dim,
        lr: d.lr,
        double_q: d.double_q,
        ..c.clone()
    };
    assert_eq!(rest, d);
    let mut l = QLearner::new(&c, spec(), 2, 3, 5).unwrap();
    assert_eq!(l.store().named().filter(|(n, _)| n.starts_with("mixer.b_2")).count(), 1);
    let w0 = l.store().snapshot()["agent.0.weight"].flatten_all().unwrap().to_vec1::<f32>().unwrap();
    let b = batch(spec().dim());
    for k in 0..10 {
        let s = l.update(&b).unwrap();
        assert!(s.loss.is_finite() && s.grad_norm.is_finite(), "update {k}: {s:?}");
        assert!(s.q_tot >= 0.0, "update {k}: the outer ReLU keeps Q_tot >= 0, got {}", s.q_tot);
    }
    let w1 = l.store().snapshot()["agent.0.weight"].flatten_all().unwrap().to_vec1::<f32>().unwrap();
    assert_ne!(w0, w1, "ten updates at lr 1e-5 moved no agent weight");
}

#[test]
fn without_double_q_the_target_is_the_max_over_joint_actions_of_the_target_network() {
    // y_tot = R + gamma max_k' Q_tot^-(s', k'): enumerate the 4 joint actions of 2 agents on the
    // target network (loaded into a probe learner) after updates have moved it off the online one.
    let dim = spec().dim();
    let c = RmixConfig { lr: 1e-2, target_update_interval_or_tau: 0.1, ..paper() };
    let mut l = QLearner::new(&c, spec(), 2, 3, 6).unwrap();
    let b = step(dim);
    for _ in 0..5 {
        l.update(&b).unwrap();
    }
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("q.safetensors");
    l.save(&path, true).unwrap();
    let probe = QLearner::new(&c, spec(), 2, 3, 99).unwrap();
    probe.store().load(&side_path(&path, "target")).unwrap();
    let joint: Vec<f32> = [[0, 0], [0, 1], [1, 0], [1, 1]]
        .iter()
        .map(|a| {
            let next = ReplayBatch {
                state: b.next_state.clone(),
                features: b.next_features.clone(),
                actions: a.to_vec(),
                ..b.clone()
            };
            probe.q_tot(&next).unwrap().to_vec1::<f32>().unwrap()[0]
        })
        .collect();
    let best = joint.iter().copied().fold(f32::MIN, f32::max);
    let y = l.targets(&b).unwrap().to_vec1::<f32>().unwrap()[0];
    let want = 0.5 + c.gamma as f32 * best;
    assert!((y - want).abs() < 1e-5, "y = {y}, R + gamma max = {want} (joint {joint:?})");
}
