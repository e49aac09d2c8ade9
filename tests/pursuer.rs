//! The PPO pursuer end to end: a short seeded training improves the pursuer's return over the
//! untrained policy, a resumed run continues bit for bit, `rally train-pursuer` writes its run
//! directory, a bad `pursuer.checkpoint` is a one-line error, and the shipped checkpoint keeps the
//! swarm under threat longer than the scripted greedy pursuer.

use crate::support::rally;
use std::path::Path;

use rally::config::Config;
use rally::learn::PpoTrainer;
use rally::policy::PursuerCheckpoint;
use rally::rng::{Stream, substream};
use rally::runner::{EvalOptions, TrainOptions, evaluate, policy_factory, train_pursuer, training_episode};
use rally::world::PursuerKind;

/// Short episodes and small updates: one update = 4 episodes of 150 steps.
fn small() -> Config {
    let mut c = Config { seed: 3, ..Config::default() };
    c.episode.steps = 150;
    c.ppo.envs = 4;
    c.ppo.jobs = 2;
    c.ppo.minibatch = 150;
    c.ppo.lr = 1e-3;
    c.ppo.checkpoint_every = 1;
    c
}

/// Mean sampled return of `policy` over 8 fixed seeds (never the training seeds).
fn mean_return(cfg: &Config, ckpt: &PursuerCheckpoint) -> f64 {
    let factory = policy_factory(cfg).unwrap();
    let env = cfg.env();
    let p = &cfg.ppo;
    let total: f64 = (0..8u64)
        .map(|k| {
            let r = training_episode(
                &env,
                &factory,
                ckpt.policy(),
                &p.reward,
                p.gamma as f32,
                p.gae_lambda as f32,
                500 + k,
                substream(77, Stream::Learn, k),
            );
            r.episode_returns[0]
        })
        .sum();
    total / 8.0
}

#[test]
fn a_short_training_run_beats_the_untrained_pursuer() {
    let cfg = small();
    let dir = tempfile::tempdir().unwrap();
    let untrained = PpoTrainer::new(&cfg.ppo, substream(cfg.seed, Stream::Learn, 0)).unwrap();
    let before = mean_return(&cfg, &PursuerCheckpoint::from_net(&untrained.net).unwrap());
    let opts =
        TrainOptions { steps: Some(40 * 600), out: dir.path().to_path_buf(), resume: false, quiet: true };
    let report = train_pursuer(&cfg, &opts).unwrap();
    assert_eq!((report.updates, report.env_steps), (40, 24_000));
    let ckpt = PursuerCheckpoint::load(report.checkpoint.to_str().unwrap()).unwrap();
    let after = mean_return(&cfg, &ckpt);
    eprintln!(
        "pursuer return over 8 held-out episodes of 150 steps: untrained {before:.2}, trained {after:.2}"
    );
    // The progress term alone pays up to 2 x 0.075 m per step; a pursuer that learned to close
    // in on the swarm gains several metres of progress per episode over one that drifts.
    assert!(after > before + 3.0, "untrained {before:.2}, trained {after:.2}");
}

#[test]
fn a_resumed_training_continues_bit_for_bit() {
    let cfg = small();
    let (a, b) = (tempfile::tempdir().unwrap(), tempfile::tempdir().unwrap());
    let run = |dir: &Path, steps: usize, resume: bool| {
        let opts = TrainOptions { steps: Some(steps), out: dir.to_path_buf(), resume, quiet: true };
        train_pursuer(&cfg, &opts).unwrap()
    };
    run(a.path(), 3 * 600, false);
    run(b.path(), 2 * 600, false);
    let resumed = run(b.path(), 3 * 600, true);
    assert_eq!(resumed.updates, 3);
    for f in ["pursuer.safetensors", "adam.safetensors", "metrics.csv"] {
        let (x, y) = (std::fs::read(a.path().join(f)).unwrap(), std::fs::read(b.path().join(f)).unwrap());
        assert!(x == y, "{f} differs between the straight and the resumed run");
    }
    let csv = std::fs::read_to_string(a.path().join("metrics.csv")).unwrap();
    assert_eq!(csv.lines().count(), 4, "{csv}");
    assert!(csv.starts_with("update,env_steps,episode_return,threat_time,captures,"));
    assert!(a.path().join("curve.png").exists() && a.path().join("pursuer.toml").exists());
}

#[test]
fn train_pursuer_cli_writes_a_checkpoint_that_eval_loads_and_bad_ones_fail_in_one_line() {
    let dir = tempfile::tempdir().unwrap();
    let d = dir.path();
    let out = rally(
        d,
        &[
            "train-pursuer",
            "--steps",
            "300",
            "--out",
            "run",
            "--set",
            "episode.steps=150",
            "--set",
            "ppo.envs=2",
            "-q",
        ],
    );
    assert!(out.status.success(), "{}", String::from_utf8_lossy(&out.stderr));
    let stdout = String::from_utf8_lossy(&out.stdout);
    assert!(
        stdout.contains("1 updates, 300 env steps") && stdout.contains("pursuer.safetensors"),
        "{stdout}"
    );
    // --resume with the original config flags trains on to the raised budget; other flags are
    // refused in one line naming the first key that differs.
    let resume = ["train-pursuer", "--resume", "run", "--out", "run", "--set", "episode.steps=150"];
    let resume = [&resume[..], &["--set", "ppo.envs=2", "-q"]].concat();
    let out = rally(d, &[&resume[..], &["--steps", "600"]].concat());
    assert!(out.status.success(), "{}", String::from_utf8_lossy(&out.stderr));
    let stdout = String::from_utf8_lossy(&out.stdout);
    assert!(stdout.contains("2 updates"), "{stdout}");
    let bad = rally(d, &[&resume[..], &["--set", "episode.steps=100"]].concat());
    let err = String::from_utf8_lossy(&bad.stderr);
    assert_eq!(bad.status.code(), Some(2), "{err}");
    assert!(
        err.lines().count() == 1
            && err.contains("run was made with episode.steps = 150, these flags give 100"),
        "{err}"
    );
    let ckpt = "pursuer.checkpoint=run/pursuer.safetensors";
    let ok = rally(d, &["eval", "-q", "--episodes", "2", "--set", "episode.steps=50", "--set", ckpt]);
    assert!(ok.status.success(), "{}", String::from_utf8_lossy(&ok.stderr));

    // A checkpoint of another width: the error names the file and the tensor, in one line.
    let other = rally(
        d,
        &[
            "train-pursuer",
            "--steps",
            "150",
            "--out",
            "small",
            "--set",
            "episode.steps=150",
            "--set",
            "ppo.envs=1",
        ],
    );
    assert!(other.status.success());
    std::fs::copy(d.join("run/pursuer.toml"), d.join("small/pursuer.toml")).unwrap();
    let text = std::fs::read_to_string(d.join("small/pursuer.toml")).unwrap();
    std::fs::write(d.join("small/pursuer.toml"), text.replace("hidden = [64, 64]", "hidden = [32]")).unwrap();
    let bad = rally(d, &["eval", "-q", "--set", "pursuer.checkpoint=small/pursuer.safetensors"]);
    let err = String::from_utf8_lossy(&bad.stderr);
    assert_eq!(bad.status.code(), Some(2), "{err}");
    assert_eq!(err.trim().lines().count(), 1, "{err}");
    assert!(err.contains("small/pursuer.safetensors") && err.contains("`actor.0."), "{err}");

    let missing = rally(d, &["eval", "-q", "--set", "pursuer.checkpoint=nope.safetensors"]);
    let err = String::from_utf8_lossy(&missing.stderr);
    assert_eq!(missing.status.code(), Some(2), "{err}");
    assert!(err.starts_with("rally: ") && err.contains("nope"), "{err}");
}

#[test]
fn the_shipped_pursuer_keeps_the_swarm_under_threat_longer_than_greedy() {
    let threat = |kind: PursuerKind| {
        let mut cfg = Config::default();
        cfg.pursuer.kind = kind;
        let report = evaluate(&cfg, &EvalOptions { quiet: true }).unwrap();
        assert_eq!(report.episode_count, 30);
        report.metric("threat_time").unwrap().mean
    };
    let (ppo, greedy) = (threat(PursuerKind::Ppo), threat(PursuerKind::Greedy));
    eprintln!("time under threat over 30 episodes (agent-s): ppo {ppo:.2}, greedy {greedy:.2}");
    assert!(ppo > greedy, "ppo {ppo:.2} s, greedy {greedy:.2} s");
}
