//! Recording overhead: one 1000-step episode of 8 UAVs (rules policy, seed 3) without an
//! observer, with its full MCAP log (the default scene rate), and with `/state` only. Logs go to
//! a temporary directory and are committed (fsync, rename) on a background [`Finisher`] thread,
//! as `rally eval` does, so the figures are the episode thread's cost.

#![allow(missing_docs)] // criterion_group! generates undocumented items

use std::hint::black_box;

use criterion::{Criterion, criterion_group, criterion_main};
use rally::config::Config;
use rally::policy::{make_policy, make_pursuer};
use rally::record::{Finisher, McapSink, RecordConfig, Recorder};
use rally::runner::{RecordingObserver, episode_meta, run_episode};

fn episode(c: &mut Criterion) {
    let cfg = Config::default();
    let env_cfg = cfg.env();
    let dir = tempfile::tempdir().unwrap();
    let finisher = Finisher::start().unwrap();
    let mut group = c.benchmark_group("record");
    group.sample_size(20);
    group.bench_function("episode_off", |b| {
        b.iter(|| {
            let mut p = make_policy(&cfg.policy).unwrap();
            let mut e = make_pursuer(&cfg.pursuer).unwrap();
            black_box(run_episode(&env_cfg, p.as_mut(), e.as_mut(), 3, &mut ()))
        })
    });
    for (name, rc) in [
        ("episode_recorded", cfg.record.clone()),
        ("episode_state_only", RecordConfig { scene_every: 1_000_000, ..cfg.record.clone() }),
    ] {
        group.bench_function(name, |b| {
            b.iter(|| {
                let mut p = make_policy(&cfg.policy).unwrap();
                let mut e = make_pursuer(&cfg.pursuer).unwrap();
                let file = McapSink::create(&dir.path().join("bench.mcap"), &rc).unwrap();
                let mut o = RecordingObserver::new(
                    Recorder::new(rc.clone(), Some(file), None),
                    episode_meta(&cfg, 3),
                );
                let r = run_episode(&env_cfg, p.as_mut(), e.as_mut(), 3, &mut o);
                black_box(o.finish(None).unwrap());
                black_box(r)
            })
        });
    }
    group.finish();
    finisher.wait().unwrap();
}

criterion_group!(benches, episode);
criterion_main!(benches);
