//! Criterion benches of the simulation core, on seeded scenes so every run measures the same work:
//! one environment step (11 agents, 12 obstacles, nominal controller, greedy pursuer) and one full
//! 1000-step episode with the rules policy.

#![allow(missing_docs)] // criterion_group! generates undocumented items

use std::hint::black_box;

use criterion::{Criterion, Throughput, criterion_group, criterion_main};
use rally::config::Config;
use rally::control::{Qp, SafetyFilter};
use rally::env::{GreedyPursuer, SwarmEnv};
use rally::math::vec2;
use rally::policy::{make_policy, make_pursuer};
use rally::runner::run_episode;

fn env_step(c: &mut Criterion) {
    let mut g = c.benchmark_group("env_step");
    g.throughput(Throughput::Elements(1));
    for (agents, safety) in [(8usize, true), (11, true), (11, false)] {
        let mut cfg = Config::default();
        cfg.uav.count = agents;
        cfg.safety.enabled = safety;
        let tag = if safety { "filter_on" } else { "filter_off" };
        let mut env = SwarmEnv::new(cfg.env(), 7);
        assert_eq!(env.world().obstacles().len(), 12);
        let mut pursuer = GreedyPursuer::new();
        g.bench_function(format!("{agents}_agents_12_obstacles_{tag}"), |b| {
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
    for (agents, safety) in [(8usize, true), (11, true), (11, false)] {
        let mut cfg = Config::default();
        cfg.uav.count = agents;
        cfg.safety.enabled = safety;
        let env_cfg = cfg.env();
        let tag = if safety { "filter_on" } else { "filter_off" };
        g.throughput(Throughput::Elements(cfg.episode.steps as u64));
        g.bench_function(format!("rules_{agents}_agents_1000_steps_{tag}"), |b| {
            b.iter(|| {
                let mut p = make_policy(&cfg.policy).unwrap();
                let mut e = make_pursuer(&cfg.pursuer).unwrap();
                black_box(run_episode(&env_cfg, p.as_mut(), e.as_mut(), 3, &mut ()))
            })
        });
    }
    g.finish();
}

/// One clarabel solve of the safety QP with 15 barrier rows (plus the 4 box rows), reusing the
/// solver as the filter does: the rows are tangent half-planes of a ring, and the reference lies
/// outside so several are active.
fn qp_solve(c: &mut Criterion) {
    let mut qp = Qp::new(24);
    let mut k = 0usize;
    c.bench_function("qp_solve/15_rows", |b| {
        b.iter(|| {
            qp.clear();
            for r in 0..15 {
                let a = std::f64::consts::TAU * r as f64 / 15.0 + 0.01 * (k % 7) as f64;
                qp.push(vec2(a.cos(), a.sin()), 1.0);
            }
            k += 1;
            black_box(qp.solve(vec2(2.5, 1.5), 3.0).unwrap())
        })
    });
}

/// The filter alone over all 11 agents of a mid-episode state (step 230 of a seeded episode).
fn safety_filter(c: &mut Criterion) {
    let mut cfg = Config::default();
    cfg.uav.count = 11;
    let mut env = SwarmEnv::new(cfg.env(), 7);
    let mut pursuer = GreedyPursuer::new();
    for _ in 0..230 {
        env.step(&mut pursuer);
    }
    let mut filter = SafetyFilter::new(cfg.safety.clone(), cfg.dynamics.point_mass.damping, cfg.episode.dt);
    let mut g = c.benchmark_group("safety_filter");
    g.throughput(Throughput::Elements(11));
    g.bench_function("11_agents_one_step", |b| {
        b.iter(|| {
            for i in 0..11 {
                let u = env.nominal_commands()[i];
                black_box(filter.filter(env.world(), i, u, &env.neighbours()[i], env.sees_pursuer(i)));
            }
        })
    });
    g.finish();
}

criterion_group!(benches, env_step, episode, qp_solve, safety_filter);
criterion_main!(benches);
