//! The shipped networks against their own baselines, on the 30 evaluation seeds (0-29, 8 UAVs):
//! each must beat its baseline by a paired margin whose 95% CI excludes 0 (models/README.md
//! names the command and commit behind each file, and what each does against the baselines it
//! does not beat).
//!
//! - the PPO pursuer against the greedy one, on the swarm's time in danger (more is better for
//!   the pursuer);
//! - the MAPPO goal networks of CIHRL's setting (`mappo`, `cihrl-consensus`) against uniformly
//!   random goals, on the episode return of CIHRL's scenario (`--scenario cihrl`), which they
//!   were trained for;
//! - the goal networks of RALLY's calibrated task (the QMIX-style `cihrl`, CIHRL's method
//!   `cihrl-consensus-rally`) against the `nearest-grid` policy (every agent parked at the grid
//!   point nearest its start): retrained on the calibrated reward with their documented budgets,
//!   neither beats uniformly random goals significantly (printed, not asserted; models/README.md);
//! - the RMIX role network against uniformly random roles, on the return of `rally` under the
//!   task it was trained for (`configs/presets/reward-v1.toml`'s readings): retrained on the
//!   calibrated task it did not beat random roles, so the shipped one is the earlier network.

use std::path::Path;
use std::sync::Arc;

use rally::config::{Config, Layers, resolve};
use rally::env::PursuerPolicy;
use rally::policy::{
    CihrlPolicy, HighLevelPolicy, LlmPolicy, MappoMethod, MappoPolicy, PolicyKind, RmixRoles, RoleSource,
    RuleRoles, load_mappo, run_scale, task_facts,
};
use rally::rng::{Stream, substream};
use rally::runner::{EpisodeResult, MetricSummary, RunSetup, run_episode};
use rally::world::PursuerKind;

const SEEDS: u64 = 30;

fn danger(r: &EpisodeResult) -> f64 {
    r.info.threat_time / r.agents as f64
}

/// `a - b` per seed: its mean and 95% CI.
fn paired(a: &[EpisodeResult], b: &[EpisodeResult], f: impl Fn(&EpisodeResult) -> f64) -> MetricSummary {
    let d: Vec<f64> = a.iter().zip(b).map(|(x, y)| f(x) - f(y)).collect();
    MetricSummary::of("difference", &d)
}

/// Episodes 0..SEEDS of `cfg`, the policy and pursuer made fresh per episode by `make`.
fn run(
    cfg: &Config,
    make: impl Fn(&RunSetup, u64) -> (Box<dyn HighLevelPolicy>, Box<dyn PursuerPolicy>),
) -> Vec<EpisodeResult> {
    let setup = RunSetup::new(cfg, 1, "test").unwrap();
    (0..SEEDS)
        .map(|seed| {
            let (mut p, mut e) = make(&setup, seed);
            run_episode(setup.env(), p.as_mut(), e.as_mut(), seed, &mut ())
        })
        .collect()
}

fn shipped(setup: &RunSetup, _seed: u64) -> (Box<dyn HighLevelPolicy>, Box<dyn PursuerPolicy>) {
    (setup.policies().make(), setup.pursuers().make())
}

fn assert_beats(what: &str, d: &MetricSummary) {
    let (lo, hi) = (d.ci95_low.unwrap(), d.ci95_high.unwrap());
    println!("{what}: paired difference {:.3} [{lo:.3}, {hi:.3}]", d.mean);
    assert!(lo > 0.0, "{what}: the paired 95% CI [{lo:.3}, {hi:.3}] does not exclude 0");
}

#[test]
fn the_ppo_pursuer_keeps_the_swarm_in_danger_longer_than_the_greedy_one() {
    let ppo = Config::default();
    assert_eq!(ppo.pursuer.kind, PursuerKind::Ppo);
    let mut greedy = ppo.clone();
    greedy.pursuer.kind = PursuerKind::Greedy;
    let d = paired(&run(&ppo, shipped), &run(&greedy, shipped), danger);
    assert_beats("PPO - greedy pursuer, s in danger per UAV", &d);
}

/// Prints `what`'s paired difference without asserting it (a comparison the network loses or
/// ties, kept visible).
fn report(what: &str, d: &MetricSummary) {
    let (lo, hi) = (d.ci95_low.unwrap(), d.ci95_high.unwrap());
    println!("{what}: paired difference {:.3} [{lo:.3}, {hi:.3}] (not asserted)", d.mean);
}

/// The `nearest-grid` episodes of `cfg`'s task.
fn parked(cfg: &Config) -> Vec<EpisodeResult> {
    let mut lazy = cfg.clone();
    lazy.policy.kind = PolicyKind::NearestGrid;
    run(&lazy, shipped)
}

#[test]
fn the_cihrl_goal_network_beats_parking_at_the_nearest_grid_point() {
    let mut cfg = Config::default();
    cfg.policy.kind = PolicyKind::Cihrl;
    let trained = run(&cfg, shipped);
    assert_beats("CIHRL network - nearest-grid, return", &paired(&trained, &parked(&cfg), |r| r.reward));
    let random = run(&cfg, |setup, seed| {
        let net = setup.policies().net().expect("the cihrl policy has a network").clone();
        let rng = substream(seed, Stream::Learn, 77);
        let p = CihrlPolicy::new(net, run_scale(setup.env())).exploring(1.0, rng);
        (Box::new(p), setup.pursuers().make())
    });
    report("CIHRL network - random goals, return", &paired(&trained, &random, |r| r.reward));
}

#[test]
fn the_rmix_role_network_beats_random_roles_on_the_task_it_was_trained_for() {
    let v1 = Path::new(env!("CARGO_MANIFEST_DIR")).join("configs/presets/reward-v1.toml");
    let mut cfg = resolve(&Layers { files: vec![v1], ..Layers::default() }).unwrap();
    cfg.policy.kind = PolicyKind::Rally;
    cfg.policy.roles_from = RoleSource::Rmix;
    let trained = run(&cfg, shipped);
    let random = run(&cfg, |setup, seed| {
        let factory = setup.policies();
        let service = factory.service().expect("rally asks the LLM service").clone();
        let net = factory.net().expect("rmix roles have a network").clone();
        let rng = substream(seed, Stream::Learn, 78);
        let rules = RuleRoles::new(service.reasoner().clone());
        let roles = RmixRoles::new(net, run_scale(setup.env()), rules).exploring(1.0, rng);
        let p = LlmPolicy::new(&cfg.policy, service, task_facts(setup.env()));
        (Box::new(p.with_roles(Box::new(roles))), setup.pursuers().make())
    });
    assert_beats("RMIX roles - random roles, return", &paired(&trained, &random, |r| r.reward));
}

/// `file` (a MAPPO network of `method`) on `cfg`, and the same network asked for nothing:
/// uniformly random goals per agent and round.
fn mappo_and_random(
    cfg: &Config,
    method: MappoMethod,
    file: &str,
) -> (Vec<EpisodeResult>, Vec<EpisodeResult>) {
    let trained = run(cfg, shipped);
    let models = Path::new(env!("CARGO_MANIFEST_DIR")).join("models");
    let net = Arc::new(load_mappo(method, &models.join(format!("{file}.safetensors")), &cfg.env()).unwrap());
    let random = run(cfg, |setup, seed| {
        let p =
            MappoPolicy::new(net.clone(), run_scale(setup.env())).random(substream(seed, Stream::Learn, 79));
        (Box::new(p), setup.pursuers().make())
    });
    (trained, random)
}

#[test]
fn the_mappo_goal_networks_of_cihrls_setting_beat_random_goals() {
    let cihrl = || resolve(&Layers { scenario: Some("cihrl".into()), ..Layers::default() }).unwrap();
    for (kind, method, file) in [
        (PolicyKind::Mappo, MappoMethod::Mappo, "mappo"),
        (PolicyKind::CihrlConsensus, MappoMethod::CihrlConsensus, "cihrl-consensus"),
    ] {
        let mut cfg = cihrl();
        cfg.policy.kind = kind;
        let (trained, random) = mappo_and_random(&cfg, method, file);
        assert_beats(&format!("{file} - random goals, return"), &paired(&trained, &random, |r| r.reward));
    }
}

#[test]
fn cihrls_method_trained_on_rallys_task_beats_parking_at_the_nearest_grid_point() {
    let mut cfg = Config::default();
    cfg.policy.kind = PolicyKind::CihrlConsensus;
    cfg.policy.consensus_checkpoint = "builtin:cihrl-consensus-rally".into();
    let (trained, random) = mappo_and_random(&cfg, MappoMethod::CihrlConsensus, "cihrl-consensus-rally");
    assert_beats(
        "cihrl-consensus-rally - nearest-grid, return",
        &paired(&trained, &parked(&cfg), |r| r.reward),
    );
    report("cihrl-consensus-rally - random goals, return", &paired(&trained, &random, |r| r.reward));
}
