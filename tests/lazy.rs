//! No lazy optimum (issue 33): on the default task the reward must not pay a swarm for not
//! trying. Two named policies that do not try, each against the rules reasoner on the 30
//! evaluation seeds (0-29, 8 UAVs, the shipped pursuer), paired by seed; the rules reasoner must
//! score clearly above both (the paired 95% CI of rules - lazy excludes 0):
//!
//! - `nearest-grid`: every agent to the grid point nearest its first position, for good (once,
//!   under navigation to the own goal, a learned policy found this and beat every LLM arm);
//! - `flee`: every agent to the grid point farthest from the pursuer, targets ignored.
//!
//! Each also reports the terms, so a failure says which part of the reward pays the lazy policy.

use rally::config::Config;
use rally::policy::PolicyKind;
use rally::runner::{EpisodeResult, MetricSummary, RunSetup};

const SEEDS: u64 = 30;

fn episodes(kind: PolicyKind) -> Vec<EpisodeResult> {
    let mut cfg = Config::default();
    cfg.policy.kind = kind;
    let setup = RunSetup::new(&cfg, 0, "test").unwrap();
    setup.pool().install(|| {
        use rayon::prelude::*;
        (0..SEEDS).into_par_iter().map(|seed| setup.run(seed, &mut ())).collect()
    })
}

fn mean(rs: &[EpisodeResult], f: impl Fn(&EpisodeResult) -> f64) -> f64 {
    rs.iter().map(f).sum::<f64>() / rs.len() as f64
}

fn rules_beat(lazy: PolicyKind) {
    let rules = episodes(PolicyKind::Rules);
    let other = episodes(lazy);
    let name = lazy.name();
    for (who, rs) in [("rules", &rules), (name, &other)] {
        println!(
            "{who}: return {:.0}, navigation {:.0}, enemy {:.0}, completion {:.0}, targets {:.2}, s in danger {:.1}",
            mean(rs, |r| r.reward),
            mean(rs, |r| -r.weighted.navigation),
            mean(rs, |r| -r.weighted.enemy),
            mean(rs, |r| r.weighted.completion),
            mean(rs, |r| r.info.targets_completed as f64),
            mean(rs, |r| r.info.threat_time),
        );
    }
    let d: Vec<f64> = rules.iter().zip(&other).map(|(a, b)| a.reward - b.reward).collect();
    let s = MetricSummary::of("difference", &d);
    let (lo, hi) = (s.ci95_low.unwrap(), s.ci95_high.unwrap());
    println!("rules - {name}: {:.0} [{lo:.0}, {hi:.0}]", s.mean);
    assert!(lo > 0.0, "rules - {name}, return: the paired 95% CI [{lo:.0}, {hi:.0}] does not exclude 0");
}

#[test]
fn staying_at_the_nearest_grid_point_scores_below_the_rules_reasoner() {
    rules_beat(PolicyKind::NearestGrid);
}

#[test]
fn only_fleeing_the_pursuer_scores_below_the_rules_reasoner() {
    rules_beat(PolicyKind::Flee);
}
