//! Criterion benches of the low layer on seeded inputs: one 0.1 s environment step of 11
//! agents through the `LowLevel` seam (advance + sync), for the point mass and for the px4
//! quadrotor (25 inner steps of rigid body + PX4 cascade each), and one inner cascade update.

#![allow(missing_docs)] // criterion_group! generates undocumented items

use std::hint::black_box;

use criterion::{Criterion, Throughput, criterion_group, criterion_main};
use nalgebra::Vector2;
use rally::dynamics::{
    DynamicsConfig, DynamicsKind, LowLevel, Px4Cascade, Px4Config, Quadrotor, QuadrotorConfig, Vec3,
    make_low_level,
};
use rally::math::{Real, Vec2, vec2};

const AGENTS: usize = 11;
const DT: Real = 0.1;

/// Seeded, bounded commands that keep the vehicles manoeuvring (|a| <= 3 m/s^2).
fn command(step: usize, i: usize) -> Vec2 {
    let t = step as Real * DT + i as Real;
    vec2(3.0 * (0.7 * t).sin(), 3.0 * (0.45 * t + 1.0).cos())
}

fn env_step(c: &mut Criterion) {
    let mut g = c.benchmark_group("low_level_step");
    g.throughput(Throughput::Elements(1));
    for (name, kind) in [("point_mass", DynamicsKind::PointMass), ("px4", DynamicsKind::Px4)] {
        let cfg = DynamicsConfig { kind, ..DynamicsConfig::default() };
        let mut low: Box<dyn LowLevel> = make_low_level(&cfg, 1.0, 3.0);
        let start: Vec<Vec2> = (0..AGENTS).map(|i| vec2(i as Real * 0.4 - 2.0, 0.0)).collect();
        low.reset(&start);
        let (mut p, mut v) = (start.clone(), vec![Vec2::zeros(); AGENTS]);
        let mut step = 0usize;
        g.bench_function(format!("{name}_{AGENTS}_agents_0.1s"), |b| {
            b.iter(|| {
                for i in 0..AGENTS {
                    let body = low.advance(i, v[i], command(step, i), DT);
                    p[i] += body * DT;
                    v[i] = low.sync(i, p[i], body);
                }
                step += 1;
                black_box(&v);
            })
        });
    }
    g.finish();
}

fn inner_step(c: &mut Criterion) {
    let mut g = c.benchmark_group("px4_inner");
    g.throughput(Throughput::Elements(1));
    let px4 = Px4Config::default();
    let mut quad = Quadrotor::new(&QuadrotorConfig::default(), Vec3::new(0.0, 0.0, -2.0));
    let mut cascade = Px4Cascade::new(&px4);
    let mut k = 0usize;
    g.bench_function("cascade_and_rigid_body_4ms", |b| {
        b.iter(|| {
            let a = command(k / 25, 0);
            let m = cascade.update(&quad.state, Vector2::new(a.y, a.x), 0.004);
            quad.step(&m, 0.004);
            k += 1;
            black_box(&quad.state);
        })
    });
    g.finish();
}

criterion_group!(benches, env_step, inner_step);
criterion_main!(benches);
