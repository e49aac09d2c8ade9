//! The RMIX update at the size: batch 256, 8 agents, mixing width 32, hypernet width 64,
//! the default agent network; seeded inputs, so every run measures the same work. Compare with
//! `benches/qmix_torch.py` (pymarl-style QMIX in PyTorch at the same sizes). Run on one thread
//! with `RAYON_NUM_THREADS=1 cargo bench --bench rmix`.

#![allow(missing_docs)] // criterion_group! generates undocumented items

use criterion::{Criterion, criterion_group, criterion_main};
use rally::learn::{MixerKind, QLearner, ReplayBuffer, RmixConfig, Transition};
use rally::policy::{ActionKind, FeatureSpec};
use rally::rng::{Stream, substream};
use rand::RngExt;

fn bench(c: &mut Criterion) {
    let (agents, state_dim) = (8, 4 * 8 + 4 + 6);
    let spec = FeatureSpec {
        kind: ActionKind::Roles,
        targets: 2,
        rays: 8,
        goals: 9,
        agents: None,
        actions: 3,
        messages: false,
    };
    let mut rng = substream(0, Stream::Learn, 7);
    let mut buffer = ReplayBuffer::new(4096, state_dim, agents, spec.dim());
    for _ in 0..4096 {
        let mut v = |n: usize| (0..n).map(|_| rng.random_range(-1.0f32..1.0)).collect::<Vec<f32>>();
        let t = Transition {
            state: v(state_dim),
            features: v(agents * spec.dim()),
            actions: (0..agents as u32).map(|k| k % 3).collect(),
            reward: -0.5,
            next_state: v(state_dim),
            next_features: v(agents * spec.dim()),
            done: false,
        };
        buffer.push(&t);
    }
    for mixer in [MixerKind::Rmix, MixerKind::Vdn] {
        let cfg = RmixConfig { mixer, ..RmixConfig::default() };
        let mut learner = QLearner::new(&cfg, spec, agents, state_dim, 0).unwrap();
        let batch = buffer.sample(256, &mut substream(0, Stream::Learn, 8));
        c.bench_function(&format!("{}_update_b256_n8", mixer.name()), |b| {
            b.iter(|| learner.update(&batch).unwrap())
        });
    }
}

criterion_group!(benches, bench);
criterion_main!(benches);
