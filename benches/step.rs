//! Criterion benches of the simulation core, on seeded scenes so every run measures the same work:
//! one environment step (11 agents, 12 obstacles, nominal controller, greedy pursuer) and one full
//! 1000-step episode with the rules policy.

#![allow(missing_docs)] // criterion_group! generates undocumented items

use std::hint::black_box;

use criterion::{Criterion, Throughput, criterion_group, criterion_main};
use rally::config::Config;
use rally::env::{GreedyPursuer, SwarmEnv};
use rally::policy::make_policy;
use rally::runner::{make_pursuer, run_episode};

fn env_step(c: &mut Criterion) {
    let mut g = c.benchmark_group("env_step");
    g.throughput(Throughput::Elements(1));
    for agents in [8usize, 11] {
        let mut cfg = Config::default();
        cfg.uav.count = agents;
        let mut env = SwarmEnv::new(cfg.env(), 7);
        assert_eq!(env.world().obstacles().len(), 12);
        let mut pursuer = GreedyPursuer::new();
        g.bench_function(format!("{agents}_agents_12_obstacles"), |b| {
            b.iter(|| {
                if env.done() {
                    env.reset(7);
                }
                black_box(env.step(&mut pursuer))
            })
        });
    }
    g.finish();
}

fn episode(c: &mut Criterion) {
    let mut g = c.benchmark_group("episode");
    g.sample_size(20);
    let mut cfg = Config::default();
    cfg.uav.count = 8;
    let env_cfg = cfg.env();
    g.throughput(Throughput::Elements(cfg.episode.steps as u64));
    g.bench_function("rules_8_agents_1000_steps", |b| {
        b.iter(|| {
            let mut p = make_policy(&cfg.policy);
            let mut e = make_pursuer(cfg.pursuer.kind);
            black_box(run_episode(&env_cfg, p.as_mut(), e.as_mut(), 3, &mut ()))
        })
    });
    g.finish();
}

criterion_group!(benches, env_step, episode);
criterion_main!(benches);
