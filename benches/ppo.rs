//! Criterion benches of the PPO pursuer on seeded inputs: one action of the shipped policy (plain
//! f32 forward plus its observation), one training episode (150 steps, rules swarm, sampling
//! pursuer: env-steps/s of a rollout), and one PPO update (4 epochs over a 4 x 150-sample rollout,
//! minibatch 150: 16 gradient steps).

#![allow(missing_docs)] // criterion_group! generates undocumented items

use std::hint::black_box;

use criterion::{Criterion, Throughput, criterion_group, criterion_main};
use rally::config::Config;
use rally::env::{PursuerPolicy, SwarmEnv};
use rally::learn::{PpoTrainer, Rollout};
use rally::policy::PursuerCheckpoint;
use rally::rng::{Stream, substream};
use rally::runner::{policy_factory, training_episode};

fn small() -> Config {
    let mut c = Config::default();
    c.episode.steps = 150;
    c.ppo.minibatch = 150;
    c
}

fn rollout(cfg: &Config, trainer: &PpoTrainer) -> Rollout {
    let ckpt = PursuerCheckpoint::from_net(&trainer.net).unwrap();
    let factory = policy_factory(cfg).unwrap();
    let mut all = Rollout::default();
    for k in 0..4u64 {
        let p = &cfg.ppo;
        all.append(training_episode(
            &cfg.env(),
            &factory,
            ckpt.policy(),
            &p.reward,
            p.gamma as f32,
            p.gae_lambda as f32,
            k,
            substream(1, Stream::Learn, k),
        ));
    }
    all.normalise_advantages();
    all
}

fn pursuer(c: &mut Criterion) {
    let cfg = Config::default();
    let env = SwarmEnv::new(cfg.env(), 7);
    let mut p = PursuerCheckpoint::load("builtin").unwrap().pursuer();
    c.bench_function("ppo_pursuer_act_8_uavs", |b| b.iter(|| black_box(p.act(&env.pursuer_view()))));
}

fn training(c: &mut Criterion) {
    let cfg = small();
    let trainer = PpoTrainer::new(&cfg.ppo, substream(0, Stream::Learn, 0)).unwrap();
    let mut g = c.benchmark_group("ppo");
    g.sample_size(10);
    g.throughput(Throughput::Elements(150));
    let ckpt = PursuerCheckpoint::from_net(&trainer.net).unwrap();
    let factory = policy_factory(&cfg).unwrap();
    g.bench_function("training_episode_150_steps", |b| {
        b.iter(|| {
            let p = &cfg.ppo;
            black_box(training_episode(
                &cfg.env(),
                &factory,
                ckpt.policy(),
                &p.reward,
                p.gamma as f32,
                p.gae_lambda as f32,
                3,
                substream(1, Stream::Learn, 3),
            ))
        })
    });
    let data = rollout(&cfg, &trainer);
    let mut trainer = trainer;
    let mut rng = substream(0, Stream::Learn, 99);
    g.throughput(Throughput::Elements(16));
    g.bench_function("update_600_samples_16_grad_steps", |b| {
        b.iter(|| black_box(trainer.update(&data, &mut rng).unwrap()))
    });
    g.finish();
}

criterion_group!(benches, pursuer, training);
criterion_main!(benches);
