//! The shipped networks against their own baselines, on the 30 evaluation seeds (0-29, 8 UAVs,
//! the default task): each must beat its baseline by a paired margin whose 95% CI excludes 0
//! (models/README.md names the command and commit behind each file).
//!
//! - the PPO pursuer against the greedy one, on the swarm's time in danger (more is better for
//!   the pursuer);
//! - the CIHRL goal network against uniformly random goals, on the episode return;
//! - the RMIX role network against uniformly random roles, on the episode return of `rally`;
//! - the MAPPO goal networks (`mappo`, `cihrl-consensus`) against uniformly random goals, on the
//!   episode return of CIHRL's own scenario (`--scenario cihrl`), which they were trained for.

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

#[test]
fn the_cihrl_goal_network_beats_random_goals() {
    let mut cfg = Config::default();
    cfg.policy.kind = PolicyKind::Cihrl;
    let trained = run(&cfg, shipped);
    let random = run(&cfg, |setup, seed| {
        let net = setup.policies().net().expect("the cihrl policy has a network").clone();
        let rng = substream(seed, Stream::Learn, 77);
        let p = CihrlPolicy::new(net, run_scale(setup.env())).exploring(1.0, rng);
        (Box::new(p), setup.pursuers().make())
    });
    assert_beats("CIHRL network - random goals, return", &paired(&trained, &random, |r| r.reward));
}

#[test]
fn the_rmix_role_network_beats_random_roles() {
    let mut cfg = Config::default();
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

#[test]
fn the_mappo_goal_networks_beat_random_goals_on_the_task_they_were_trained_for() {
    let cihrl = || resolve(&Layers { scenario: Some("cihrl".into()), ..Layers::default() }).unwrap();
    let cases = [
        (cihrl(), PolicyKind::Mappo, MappoMethod::Mappo, "", "mappo"),
        (cihrl(), PolicyKind::CihrlConsensus, MappoMethod::CihrlConsensus, "", "cihrl-consensus"),
        (
            Config::default(),
            PolicyKind::CihrlConsensus,
            MappoMethod::CihrlConsensus,
            "builtin:cihrl-consensus-rally",
            "cihrl-consensus-rally",
        ),
    ];
    for (mut cfg, kind, method, builtin, file) in cases {
        cfg.policy.kind = kind;
        cfg.policy.consensus_checkpoint = builtin.to_string();
        let trained = run(&cfg, shipped);
        // The same network, asked for nothing: uniformly random goals per agent and round.
        let models = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("models");
        let net =
            Arc::new(load_mappo(method, &models.join(format!("{file}.safetensors")), &cfg.env()).unwrap());
        let random = run(&cfg, |setup, seed| {
            let p = MappoPolicy::new(net.clone(), run_scale(setup.env())).random(substream(
                seed,
                Stream::Learn,
                79,
            ));
            (Box::new(p), setup.pursuers().make())
        });
        assert_beats(&format!("{file} - random goals, return"), &paired(&trained, &random, |r| r.reward));
    }
}
