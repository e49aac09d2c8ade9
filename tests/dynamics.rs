//! The px4 low layer inside the environment, against the point mass on the same seeded scenes.
//!
//! Under the live rules policy the two runs drift apart after a few decisions (a few cm of lag
//! change who is nearest to what, so goals and then paths differ; the pursuer amplifies it), so
//! the comparison replays the point-mass run's goal schedule into both models without a pursuer:
//! the low layer is then the only difference.

use rally::config::Config;
use rally::dynamics::DynamicsKind;
use rally::env::{EpisodeInfo, StepOutcome, SwarmEnv};
use rally::math::{Real, Vec2, hausdorff};
use rally::policy::{Decision, make_policy, make_pursuer};
use rally::runner::{EpisodeObserver, run_episode};
use rally::world::PursuerKind;

const AGENTS: usize = 8;

/// The goals of every decision round.
#[derive(Default)]
struct Goals(Vec<Vec<usize>>);

impl EpisodeObserver for Goals {
    fn on_decision(&mut self, _env: &SwarmEnv, d: &[Decision]) {
        self.0.push(d.iter().map(|d| d.goal).collect());
    }
    fn on_step(&mut self, _env: &SwarmEnv, _o: &StepOutcome) {}
}

fn config(kind: DynamicsKind) -> Config {
    let mut cfg = Config::default();
    cfg.uav.count = AGENTS;
    cfg.pursuer.kind = PursuerKind::None;
    cfg.dynamics.kind = kind;
    cfg
}

/// Episode `seed` under `kind` with the goal schedule `goals`; the statistics and every step's positions.
fn replay(kind: DynamicsKind, seed: u64, goals: &[Vec<usize>]) -> (EpisodeInfo, Vec<Vec<Vec2>>) {
    let cfg = config(kind);
    let mut env = SwarmEnv::new(cfg.env(), seed);
    let mut pursuer = make_pursuer(&cfg.pursuer).unwrap();
    let mut round = 0;
    let mut positions = Vec::new();
    while !env.done() {
        if env.decision_due() {
            if let Some(g) = goals.get(round) {
                env.set_goals(g);
            }
            round += 1;
        }
        env.step(pursuer.as_mut());
        positions.push(env.world().positions().to_vec());
    }
    (env.info().clone(), positions)
}

#[test]
fn point_mass_and_px4_reach_the_same_targets_with_a_bounded_path_difference() {
    for seed in [1u64, 2, 3, 7] {
        let cfg = config(DynamicsKind::PointMass);
        let (mut policy, mut pursuer) =
            (make_policy(&cfg.policy).unwrap(), make_pursuer(&cfg.pursuer).unwrap());
        let mut goals = Goals::default();
        run_episode(&cfg.env(), policy.as_mut(), pursuer.as_mut(), seed, &mut goals);
        let (a, pa) = replay(DynamicsKind::PointMass, seed, &goals.0);
        let (b, pb) = replay(DynamicsKind::Px4, seed, &goals.0);
        let agent_gap = |k: usize| pa[k].iter().zip(&pb[k]).map(|(u, v)| (u - v).norm()).fold(0.0, Real::max);
        let first_round = (0..50).map(agent_gap).fold(0.0, Real::max);
        let mut gaps: Vec<Real> = pa.iter().zip(&pb).map(|(x, y)| hausdorff(x, y)).collect();
        gaps.sort_by(Real::total_cmp);
        let set_gap = gaps[gaps.len() - 1];
        let median = gaps[gaps.len() / 2];
        println!(
            "seed {seed}: targets {} / {}, coverage steps {} / {}, first-round gap {first_round:.3} m, swarm gap {set_gap:.3} m (median {median:.3} m)",
            a.targets_completed, b.targets_completed, a.coverage_steps, b.coverage_steps
        );
        assert_eq!(a.targets_completed, b.targets_completed, "seed {seed}");
        assert!(first_round < 0.5, "seed {seed}: {first_round}");
        // The swarms stay together for most of the episode; late in it a UAV may pass an obstacle
        // on the other side or join the other ring of a split group (several metres, briefly).
        assert!(median < 0.75, "seed {seed}: median swarm gap {median}");
        assert!(set_gap < 8.0, "seed {seed}: {set_gap}");
        assert_eq!(b.collisions, 0, "seed {seed}");
    }
}
