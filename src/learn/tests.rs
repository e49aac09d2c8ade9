//! The learner on hand-built problems: a TD update moves Q_tot towards its target, the target
//! network follows by the soft-update formula, and a checkpoint round-trips bit for bit.

use super::*;
use crate::policy::{ActionKind, FeatureSpec};

fn spec() -> FeatureSpec {
    FeatureSpec { kind: ActionKind::Roles, targets: 1, rays: 1, goals: 1, agents: None, actions: 2 }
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
    for mixer in [MixerKind::Rmix, MixerKind::Vdn] {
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
