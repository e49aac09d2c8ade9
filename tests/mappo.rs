//! The MAPPO goal policies (`mappo`, `cihrl-consensus`) on CIHRL's scenario: the actor reads only
//! o_i and the messages of the agents in reach (never the global state, which only the critic
//! sees); a short training beats uniformly random goals on the fixed test seeds; `--resume`
//! continues bit for bit; a trained checkpoint drives `eval`, and a mismatched one is refused.

use std::path::Path;
use std::sync::Arc;

use rally::config::{Config, Layers, resolve};
use rally::env::{Navigation, SwarmEnv};
use rally::nn::{Tensor, device};
use rally::policy::{
    DecisionContext, HighLevelPolicy, MappoHeader, MappoMethod, MappoNet, MappoPolicy, PolicyFactory,
    PolicyKind, run_scale,
};
use rally::rng::{Stream, substream};
use rally::runner::{MappoOptions, MappoSummary, mappo_metrics_csv, train_mappo};

use crate::support::reward_v1;

fn cihrl() -> Config {
    resolve(&Layers { scenario: Some("cihrl".into()), ..Layers::default() }).unwrap()
}

/// A small, fast setting of CIHRL's scenario: 10 decisions per episode, 2 episodes per update.
fn tiny(method: MappoMethod) -> Config {
    let mut cfg = cihrl();
    cfg.seed = 3;
    cfg.episode.steps = 100;
    let m = &mut cfg.mappo;
    m.method = method;
    m.episodes_per_update = 2;
    m.epochs = 2;
    m.minibatch = 8;
    m.hidden = vec![16];
    m.message_dim = 8;
    m.test_interval = 2;
    m.test_episodes = 2;
    m.jobs = 2;
    cfg
}

fn train(cfg: &Config, out: &Path, updates: usize, resume: bool) -> MappoSummary {
    let opts = MappoOptions { updates: Some(updates), out: out.to_path_buf(), resume, verbose: false };
    train_mappo(cfg, &opts).unwrap()
}

#[test]
fn the_actor_reads_o_i_and_messages_but_never_the_global_state() {
    let cfg = cihrl();
    let env_cfg = cfg.env();
    let env = SwarmEnv::new(env_cfg.clone(), 11);
    let obs = env.observations();
    let reach: Vec<Vec<usize>> = (0..env.num_agents()).map(|i| env.reachable(i, 1)).collect();
    let mut state = Vec::new();
    env.state_vector(&mut state);
    let header = MappoHeader::for_run(MappoMethod::CihrlConsensus, &env_cfg, &[32], 16, env.state_dim());
    let net = Arc::new(MappoNet::new(header, substream(1, Stream::Learn, 0)).unwrap());
    let zeros = vec![0.0f32; state.len()];
    let mut runs = Vec::new();
    for s in [&state, &zeros] {
        let ctx = DecisionContext {
            step: 0,
            observations: &obs,
            reach: &reach,
            goal_points: env.goal_points(),
            max_formation: 8,
            min_formation: 3,
            half_width: 10.0,
            state: s,
        };
        let mut p =
            MappoPolicy::new(net.clone(), run_scale(&env_cfg)).sampling(substream(2, Stream::Learn, 9));
        let goals: Vec<usize> = p.decide(&ctx).iter().map(|d| d.goal).collect();
        runs.push((goals, p.steps[0].log_probs.clone()));
    }
    assert_eq!(runs[0], runs[1], "the decisions changed with the global state");
    // The critic does read it.
    let v = |s: &[f32]| {
        net.value(&rally::nn::matrix(s, 1, s.len()).unwrap()).unwrap().to_vec1::<f32>().unwrap()[0]
    };
    assert_ne!(v(&state), v(&zeros));
}

#[test]
fn consensus_messages_reach_exactly_the_agents_that_hear_them() {
    let env_cfg = cihrl().env();
    let n = 3;
    for method in [MappoMethod::Mappo, MappoMethod::CihrlConsensus] {
        let header = MappoHeader::for_run(method, &env_cfg, &[16], 8, 36);
        let d = header.spec.dim();
        let net = MappoNet::new(header, substream(4, Stream::Learn, 0)).unwrap();
        // Agent 0 hears agent 1 only; nobody hears agent 2.
        let adjacency = [0.0f32, 1.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0];
        let logits = |f: &[f32]| -> Vec<Vec<f32>> {
            let f = Tensor::from_slice(f, (1, n, d), &device()).unwrap();
            let a = Tensor::from_slice(&adjacency, (1, n, n), &device()).unwrap();
            net.logits(&net.actor_input(&f, &a).unwrap()).unwrap().to_vec2::<f32>().unwrap()
        };
        let base: Vec<f32> = (0..n * d).map(|k| ((k * 7 % 11) as f32) / 11.0).collect();
        let mut from_1 = base.clone();
        from_1[d] += 1.0;
        let mut from_2 = base.clone();
        from_2[2 * d] += 1.0;
        let (l0, l1, l2) = (logits(&base), logits(&from_1), logits(&from_2));
        assert_eq!(l0[0], l2[0], "{method:?}: agent 2's features reached agent 0");
        assert_ne!(l0[2], l2[2], "{method:?}: agent 2's own logits ignore its features");
        let heard = l0[0] != l1[0];
        assert_eq!(
            heard,
            method == MappoMethod::CihrlConsensus,
            "{method:?}: agent 0 heard agent 1: {heard}"
        );
    }
}

#[test]
fn a_short_training_beats_random_goals_and_its_checkpoint_drives_eval() {
    // 25 updates of 8 CIHRL episodes (200 episodes): measured -3494 on the 8 test seeds against
    // -6003 for uniformly random goals and -7825 untrained (greedy, all agents on one anchor),
    // under reward-v1's readings (navigation over all targets), whose signal 25 updates follow.
    let mut cfg = reward_v1(cihrl(), Navigation::AllTargets);
    cfg.mappo.test_interval = 25;
    cfg.mappo.test_episodes = 8;
    let dir = tempfile::tempdir().unwrap();
    let s = train(&cfg, dir.path(), 25, false);
    // Rewards are negative; "beats" = at least 20% less negative than random goals.
    let margin = 0.2 * s.random_return.abs();
    assert!(
        s.final_return > s.random_return + margin && s.final_return > s.initial_return,
        "greedy {:.0} vs random goals {:.0} (margin {margin:.0}), untrained {:.0}",
        s.final_return,
        s.random_return,
        s.initial_return
    );
    let entropy: Vec<f64> = s.rows.iter().map(|r| r.entropy).collect();
    assert!(entropy.last() < entropy.first(), "the policy did not sharpen: {entropy:?}");
    // The checkpoint drives the policy of the same name; the other method refuses it.
    let mut eval = cfg.clone();
    eval.policy.kind = PolicyKind::Mappo;
    eval.policy.mappo_checkpoint = dir.path().join("mappo.safetensors").display().to_string();
    let f = PolicyFactory::new(&eval.policy, &eval.llm, &eval.env()).unwrap();
    assert_eq!(f.make().name(), "mappo");
    eval.policy.kind = PolicyKind::CihrlConsensus;
    eval.policy.consensus_checkpoint = eval.policy.mappo_checkpoint.clone();
    let e = PolicyFactory::new(&eval.policy, &eval.llm, &eval.env()).unwrap_err().to_string();
    assert!(e.contains("mappo.safetensors") && e.contains("not a cihrl-consensus"), "{e}");
    // A built-in name that does not exist is refused with the names that do.
    eval.policy.consensus_checkpoint = "builtin:nope".into();
    let e = PolicyFactory::new(&eval.policy, &eval.llm, &eval.env()).unwrap_err().to_string();
    assert!(e.contains("models/nope.safetensors") && e.contains("cihrl-consensus-rally"), "{e}");
    // Another goal grid is refused, naming the key.
    eval.policy.kind = PolicyKind::Mappo;
    eval.targets.xs = vec![-8.0, 8.0];
    eval.targets.sites.clear();
    let e = PolicyFactory::new(&eval.policy, &eval.llm, &eval.env()).unwrap_err().to_string();
    assert!(e.contains("goal grid size"), "{e}");
}

#[test]
fn a_resumed_run_continues_bit_for_bit() {
    for method in [MappoMethod::Mappo, MappoMethod::CihrlConsensus] {
        let cfg = tiny(method);
        let (whole, part) = (tempfile::tempdir().unwrap(), tempfile::tempdir().unwrap());
        let a = train(&cfg, whole.path(), 4, false);
        train(&cfg, part.path(), 2, false);
        let b = train(&cfg, part.path(), 4, true);
        // (Rows between tests hold NaN test returns, which `==` never matches: compare the CSV.)
        assert_eq!(mappo_metrics_csv(&a.rows), mappo_metrics_csv(&b.rows), "{method:?}");
        let name = format!("{}.safetensors", method.name());
        let read = |d: &Path| std::fs::read(d.join(&name)).unwrap();
        assert_eq!(read(whole.path()), read(part.path()), "{method:?}: the weights differ");
        assert!(b.rows.iter().any(|r| r.consensus_loss > 0.0) == (method == MappoMethod::CihrlConsensus));
    }
}

#[test]
fn the_binary_trains_resumes_and_evaluates_a_network() {
    use crate::support::{json, ok};
    let tmp = tempfile::tempdir().unwrap();
    let small = [
        "--scenario",
        "cihrl",
        "--set",
        "episode.steps=40",
        "--set",
        "mappo.episodes_per_update=2",
        "--set",
        "mappo.test_episodes=2",
        "--set",
        "mappo.test_interval=1",
        "--set",
        "mappo.hidden=[16]",
        "--set",
        "mappo.message_dim=4",
    ];
    let run = |extra: &[&str]| {
        let mut args = vec!["train-mappo", "--method", "cihrl-consensus", "--out", "tm", "--quiet"];
        args.extend_from_slice(&small);
        args.extend_from_slice(extra);
        ok(tmp.path(), &args)
    };
    let out = run(&["--updates", "1"]);
    assert!(out.contains("cihrl-consensus: test return") && out.contains("1 updates, 2 episodes"), "{out}");
    let out = run(&["--updates", "2", "--resume"]);
    assert!(out.contains("2 updates, 4 episodes"), "{out}");
    let csv = std::fs::read_to_string(tmp.path().join("tm/metrics.csv")).unwrap();
    assert_eq!(csv.lines().count(), 3, "{csv}");
    assert!(tmp.path().join("tm/curve.png").is_file());
    let ckpt = format!(
        "policy.consensus_checkpoint=\"{}\"",
        tmp.path().join("tm/cihrl-consensus.safetensors").display()
    );
    let mut args = vec![
        "eval",
        "--policy",
        "cihrl-consensus",
        "--episodes",
        "2",
        "--out",
        "ev",
        "--quiet",
        "--set",
        &ckpt,
    ];
    args.extend_from_slice(&small[..4]);
    ok(tmp.path(), &args);
    let results = json(&tmp.path().join("ev/results.json"));
    assert_eq!(results["policy"], "cihrl-consensus", "{results}");
}
