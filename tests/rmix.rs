//! RMIX / VDN / CIHRL training end to end on short seeded runs: a run lowers its TD loss and the
//! greedy goal network beats uniformly random goals on the fixed test seeds; `--resume` continues
//! exactly; recorded episodes seed the buffer; the trained checkpoint drives `eval`; the
//! comparison command writes both curves.

use std::path::Path;

use rally::config::Config;
use rally::env::Navigation;
use rally::policy::ActionKind;
use rally::runner::{QTrainOptions, TrainSummary, train_q};

use crate::support::reward_v1;

/// A small, fast setting: 8 UAVs, 4 decisions per episode.
fn small() -> Config {
    let mut cfg = Config { seed: 5, ..Config::default() };
    cfg.episode.steps = 200;
    for t in [&mut cfg.rmix, &mut cfg.cihrl] {
        t.batch_size = 64;
        t.buffer_size = 2000;
        t.t_max = 480;
        t.test_interval = 160;
        t.test_nepisode = 6;
        t.epsilon_anneal_time = 300;
        t.updates_per_episode = 6;
        t.lr = 1e-3;
    }
    cfg
}

fn train(cfg: &Config, out: &Path, kind: ActionKind, resume: bool) -> TrainSummary {
    let opts = QTrainOptions { kind: Some(kind), out: out.to_path_buf(), resume, ..QTrainOptions::default() };
    train_q(cfg, &opts).unwrap()
}

fn falling_td_loss(s: &TrainSummary) {
    let losses: Vec<f64> = s.rows.iter().map(|r| r.td_loss).filter(|l| l.is_finite()).collect();
    assert!(losses.len() >= 2, "{:?}", s.rows);
    assert!(losses.last() < losses.first(), "{}: TD loss did not fall: {losses:?}", s.trainer);
}

#[test]
fn a_short_run_lowers_td_loss_and_the_goal_network_beats_random_goals() {
    // The same trainer with goals as actions (CIHRL) learns the swarm task in 120 short
    // episodes: measured -23097 against -40529 for uniformly random goals and -75636 untrained.
    // Under reward-v1's readings (own-goal navigation), whose signal 120 episodes can follow.
    let dir = tempfile::tempdir().unwrap();
    let s = train(&reward_v1(small(), Navigation::OwnGoal), dir.path(), ActionKind::Goals, false);
    falling_td_loss(&s);
    // Rewards are negative; "beats" = at least 20% less negative than random goals.
    let margin = 0.2 * s.random_return.abs();
    assert!(
        s.final_return > s.random_return + margin && s.final_return > s.initial_return,
        "greedy {:.0} vs random goals {:.0} (margin {margin:.0}), untrained {:.0}",
        s.final_return,
        s.random_return,
        s.initial_return
    );
    // Roles as actions (RMIX): the TD loss falls and the run writes its files. Its greedy roles
    // are not asserted to beat random roles: on the rules backend they do not, reliably (docs/rmix.md,
    // "RMIX role network"); the learner's ability to find a coordinated joint action from random
    // data is tested on a hand-built problem in learn::tests.
    let dir = tempfile::tempdir().unwrap();
    let s = train(&small(), dir.path(), ActionKind::Roles, false);
    falling_td_loss(&s);
    for f in ["rmix.safetensors", "rmix.toml", "metrics.csv", "curve.png", "train_state.json"] {
        assert!(dir.path().join(f).is_file(), "{f} missing");
    }
    let csv = std::fs::read_to_string(dir.path().join("metrics.csv")).unwrap();
    assert_eq!(csv.lines().count(), 1 + s.rows.len());
    assert!(
        csv.starts_with(
            "phase,t_env,episode,updates,epsilon,td_loss,q_tot,grad_norm,train_return,test_return"
        )
    );
}

#[test]
fn an_offline_phase_of_llm_role_episodes_fills_the_buffer_then_online_training_runs() {
    // Algorithm 1, step 1 then step 2: 2 episodes of 4 decision rounds with the LLM's proposed
    // roles (the rules backend proposes by its rank rule) put 2 x 4 transitions in the buffer
    // before any update; the online phase then trains and tests as usual.
    let mut cfg = small();
    cfg.rmix.offline_episodes = 2;
    cfg.rmix.t_max = 160;
    cfg.rmix.test_nepisode = 1;
    let dir = tempfile::tempdir().unwrap();
    let s = train(&cfg, dir.path(), ActionKind::Roles, false);
    assert_eq!((s.offline_episodes, s.offline_transitions), (2, 8));
    assert!(s.offline_return.is_finite() && s.offline_return < 0.0, "{}", s.offline_return);
    assert_eq!(s.rows[0].phase, "offline");
    assert_eq!((s.rows[0].t_env, s.rows[0].updates), (0, 0));
    assert_eq!(s.rows[0].train_return, s.offline_return);
    assert!(
        s.rows.len() >= 2 && s.rows[1..].iter().all(|r| r.phase == "online" && r.updates > 0),
        "{:?}",
        s.rows
    );
    let csv = std::fs::read_to_string(dir.path().join("metrics.csv")).unwrap();
    let phases: Vec<&str> = csv.lines().skip(1).map(|l| l.split(',').next().unwrap()).collect();
    assert_eq!(phases[0], "offline");
    assert!(phases[1..].iter().all(|p| *p == "online"));
    // The offline episodes' returns are those of the rally policy flying the proposals, i.e. the
    // rules roles offline (a second reader of the same seeds).
    let mut eval = cfg.clone();
    eval.policy.kind = rally::policy::PolicyKind::Rally;
    eval.policy.roles_from = rally::policy::RoleSource::Llm;
    let factory = rally::policy::PolicyFactory::new(&eval.policy, &eval.llm, &eval.env()).unwrap();
    let mean: f64 = (0..2u64)
        .map(|e| {
            let mut p = factory.make();
            let mut q = rally::policy::make_pursuer(&eval.pursuer).unwrap();
            let seed = cfg.seed + rally::runner::OFFLINE_SEEDS + e;
            rally::runner::run_episode(&eval.env(), p.as_mut(), q.as_mut(), seed, &mut ()).reward
        })
        .sum::<f64>()
        / 2.0;
    assert!((mean - s.offline_return).abs() < 1e-9, "{mean} vs {}", s.offline_return);
}

#[test]
fn a_resumed_run_continues_exactly() {
    let mut cfg = small();
    cfg.rmix.t_max = 320;
    cfg.rmix.test_nepisode = 1;
    let (a, b) = (tempfile::tempdir().unwrap(), tempfile::tempdir().unwrap());
    let whole = train(&cfg, a.path(), ActionKind::Roles, false);
    let mut half = cfg.clone();
    half.rmix.t_max = 160;
    train(&half, b.path(), ActionKind::Roles, false);
    let resumed = train(&cfg, b.path(), ActionKind::Roles, true);
    let key = |s: &TrainSummary| s.rows.iter().map(|r| format!("{r:?}")).collect::<Vec<_>>();
    assert_eq!(key(&whole), key(&resumed));
    let w = |d: &Path| std::fs::read(d.join("rmix.safetensors")).unwrap();
    assert_eq!(w(a.path()), w(b.path()), "the resumed run's weights differ");
}

#[test]
fn recorded_episodes_seed_the_buffer_and_the_checkpoint_drives_eval() {
    let dir = tempfile::tempdir().unwrap();
    let rally = |args: &[&str]| {
        let out = crate::support::rally(dir.path(), args);
        (
            out.status.code(),
            String::from_utf8_lossy(&out.stdout).into_owned(),
            String::from_utf8_lossy(&out.stderr).into_owned(),
        )
    };
    let steps = "episode.steps=100";
    // A tiny training: 100-step episodes, 8 decision steps, batches of 4.
    let tiny = |test_interval: &'static str, head: &[&'static str]| {
        let mut a = head.to_vec();
        a.extend(["--quiet", "--set", steps, "--set", "rmix.t_max=8", "--set", test_interval]);
        a.extend(["--set", "rmix.test_nepisode=1", "--set", "rmix.batch_size=4"]);
        a
    };
    let (code, _, err) = rally(&[
        "eval",
        "--policy",
        "rally",
        "--episodes",
        "2",
        "--set",
        steps,
        "--record",
        "logs",
        "--out",
        "ev",
        "--quiet",
    ]);
    assert_eq!(code, Some(0), "{err}");
    let (code, out, err) =
        rally(&tiny("rmix.test_interval=8", &["train-rmix", "--offline", "logs", "--out", "tr"]));
    assert_eq!(code, Some(0), "{err}");
    // 2 episodes x 2 decisions.
    assert!(out.contains("4 offline transitions"), "{out}");
    // --resume with the original flags (and a raised budget) goes on; other flags are refused,
    // naming the first key that differs.
    let original =
        tiny("rmix.test_interval=8", &["train-rmix", "--offline", "logs", "--out", "tr", "--resume"]);
    let (code, _, err) = rally(&[&original[..], &["--set", "rmix.t_max=16"]].concat());
    assert_eq!(code, Some(0), "{err}");
    let (code, _, err) = rally(&[&original[..], &["--set", "episode.steps=50"]].concat());
    assert_eq!(code, Some(2), "{err}");
    assert!(
        err.lines().count() == 1 && err.contains("tr was made with episode.steps = 100, these flags give 50"),
        "{err}"
    );
    let (code, out, err) = rally(&[
        "eval",
        "--policy",
        "rally",
        "--episodes",
        "1",
        "--set",
        steps,
        "--roles-from",
        "rmix",
        "--rmix-checkpoint",
        "tr/rmix.safetensors",
        "--out",
        "ev2",
    ]);
    assert_eq!(code, Some(0), "{err}");
    assert!(out.contains("policy rally"), "{out}");
    // A checkpoint for another role count is refused in one line.
    let (code, _, err) = rally(&[
        "eval",
        "--policy",
        "rally",
        "--roles",
        "4",
        "--roles-from",
        "rmix",
        "--rmix-checkpoint",
        "tr/rmix.safetensors",
    ]);
    assert_eq!(code, Some(2));
    assert!(
        err.lines().count() == 1 && err.contains("policy.roles = 3") && err.contains("--roles-from rules"),
        "{err}"
    );
    let (code, _, err) = rally(&[
        "eval",
        "--policy",
        "rally",
        "--roles-from",
        "rmix",
        "--rmix-checkpoint",
        "nowhere.safetensors",
    ]);
    assert_eq!(code, Some(2));
    assert!(err.contains("nowhere.safetensors"), "{err}");
    // The comparison writes both curves.
    let (code, _, err) = rally(&tiny("rmix.test_interval=4", &["train-rmix", "--compare", "--out", "cmp"]));
    assert_eq!(code, Some(0), "{err}");
    let csv = std::fs::read_to_string(dir.path().join("cmp/curves.csv")).unwrap();
    assert!(csv.lines().any(|l| l.contains(",rmix,")) && csv.lines().any(|l| l.contains(",vdn,")), "{csv}");
    assert!(dir.path().join("cmp/curves.png").is_file());
}

#[test]
fn cihrl_trains_on_goals_and_runs_as_a_policy() {
    let dir = tempfile::tempdir().unwrap();
    let mut cfg = small();
    cfg.cihrl.t_max = 160;
    cfg.cihrl.test_nepisode = 1;
    let s = train(&cfg, dir.path(), ActionKind::Goals, false);
    assert_eq!(s.trainer, "cihrl");
    assert!(s.rows.last().unwrap().updates > 0);
    let mut eval = cfg.clone();
    eval.policy.kind = rally::policy::PolicyKind::Cihrl;
    eval.policy.cihrl_checkpoint = dir.path().join("cihrl.safetensors").display().to_string();
    eval.eval.episodes = 1;
    let r = rally::runner::evaluate(&eval, &rally::runner::EvalOptions { quiet: true }).unwrap();
    assert_eq!(r.policy, "cihrl");
    assert!(r.episodes[0].llm.calls == 0 && r.episodes[0].decisions == 4);
}

#[test]
fn the_shipped_networks_drive_eval_from_the_binary() {
    // No checkpoint path: models/cihrl.safetensors and models/rmix.safetensors built into the binary.
    let mut cfg = Config::default();
    cfg.episode.steps = 100;
    cfg.eval.episodes = 1;
    cfg.policy.kind = rally::policy::PolicyKind::Cihrl;
    let opts = rally::runner::EvalOptions { quiet: true };
    let r = rally::runner::evaluate(&cfg, &opts).unwrap();
    assert!(r.episodes[0].llm.calls == 0 && r.episodes[0].decisions == 2);
    cfg.policy.kind = rally::policy::PolicyKind::Rally;
    cfg.policy.roles_from = rally::policy::RoleSource::Rmix;
    let r = rally::runner::evaluate(&cfg, &opts).unwrap();
    assert_eq!(r.policy, "rally");
    assert!(r.episodes[0].llm.calls == 2 * 2 * cfg.uav.count as u64, "{:?}", r.episodes[0].llm);
}
