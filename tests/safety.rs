//! The CBF-QP safety filter: hand-built encounters (head-on, obstacle, wall, a squeeze too narrow
//! to pass), seeded episodes without a single collision, and the same scenes colliding with the
//! filter off, so the tests can fail.

use rally::config::Config;
use rally::control::SafetyFilter;
use rally::env::{IdlePursuer, SwarmEnv};
use rally::math::{Real, Vec2, vec2};
use rally::runner::{EvalOptions, evaluate};
use rally::world::PursuerKind;

/// A scene with only what a test puts in: no random obstacles, no pursuer, no nominal
/// repulsions (so only the filter can keep bodies apart), goals on the x axis at -8 and 8.
fn bare(agents: usize, safety: bool) -> Config {
    let mut c = Config::default();
    c.uav.count = agents;
    c.obstacles.density = 0.0;
    c.pursuer.kind = PursuerKind::None;
    c.control.obstacle_range = 0.0;
    c.control.separation_range = 0.0;
    c.targets.xs = vec![-8.0, 8.0];
    c.targets.ys = vec![0.0];
    c.safety.enabled = safety;
    c
}

fn goal_at(env: &SwarmEnv, x: Real) -> usize {
    env.goal_points().iter().position(|p| p.x == x).unwrap()
}

/// Runs `steps` steps, returning the smallest free gap between agent 0 and anything it can hit.
fn run(env: &mut SwarmEnv, steps: usize) -> Real {
    let mut gap = Real::INFINITY;
    for _ in 0..steps {
        env.step(&mut IdlePursuer);
        gap = gap.min(env.world().static_clearance(0));
        for j in 1..env.num_agents() {
            let d = (env.world().positions()[0] - env.world().positions()[j]).norm() - 0.2;
            gap = gap.min(d);
        }
    }
    gap
}

fn head_on(safety: bool) -> (SwarmEnv, Real) {
    let mut env = SwarmEnv::new(bare(2, safety).env(), 0);
    let (left, right) = (goal_at(&env, -8.0), goal_at(&env, 8.0));
    env.set_goals(&[right, left]);
    env.place_agent(0, vec2(-3.0, 0.0), Vec2::zeros());
    env.place_agent(1, vec2(3.0, 0.0), Vec2::zeros());
    let gap = run(&mut env, 150);
    (env, gap)
}

#[test]
fn two_agents_flying_head_on_do_not_touch() {
    let (env, gap) = head_on(true);
    assert_eq!(env.info().collisions, 0);
    assert!(gap > 0.0, "closest free gap {gap}");
    assert!(env.info().safety.interventions > 0);
    // Without the filter the same scene is a collision.
    let (env, _) = head_on(false);
    assert!(env.info().collisions >= 1, "{:?}", env.info());
}

fn into_obstacle(safety: bool, obstacles: &[[Real; 3]]) -> (SwarmEnv, Real, Real) {
    let mut cfg = bare(1, safety);
    cfg.obstacles.extra = obstacles.to_vec();
    let mut env = SwarmEnv::new(cfg.env(), 0);
    env.set_goals(&[goal_at(&env, 8.0)]);
    env.place_agent(0, vec2(0.0, 0.0), Vec2::zeros());
    let mut max_x = Real::NEG_INFINITY;
    let mut gap = Real::INFINITY;
    for _ in 0..200 {
        env.step(&mut IdlePursuer);
        max_x = max_x.max(env.world().positions()[0].x);
        gap = gap.min(env.world().obstacle_gap(0));
    }
    (env, max_x, gap)
}

#[test]
fn an_agent_commanded_into_an_obstacle_stops_short_of_it() {
    let (env, max_x, gap) = into_obstacle(true, &[[3.0, 0.0, 0.4]]);
    assert_eq!(env.info().collisions, 0);
    assert!(gap > 0.0 && max_x < 3.0 - 0.4 - 0.1, "gap {gap}, max x {max_x}");
    let (env, _, _) = into_obstacle(false, &[[3.0, 0.0, 0.4]]);
    assert!(env.info().collisions >= 1);
}

#[test]
fn a_squeeze_narrower_than_a_uav_is_refused_not_forced() {
    // Two discs 0.1 m apart (surface to surface) across the path; the UAV is 0.2 m wide.
    let gate = [[3.0, 0.25, 0.2], [3.0, -0.25, 0.2]];
    let (env, max_x, gap) = into_obstacle(true, &gate);
    assert_eq!(env.info().collisions, 0);
    assert!(gap > 0.0, "touched the gate: gap {gap}");
    assert!(max_x < 3.0 - 0.1, "squeezed through: max x {max_x}");
    let (env, _, _) = into_obstacle(false, &gate);
    assert!(env.info().collisions >= 1, "without the filter it is forced into the gate");
}

fn at_wall(safety: bool) -> SwarmEnv {
    let mut cfg = bare(1, safety);
    // The only goal sits 5 cm from the wall: tracking it pushes the disc (radius 0.1 m) into the wall.
    cfg.targets.xs = vec![-8.0, 9.95];
    let mut env = SwarmEnv::new(cfg.env(), 0);
    env.set_goals(&[goal_at(&env, 9.95)]);
    env.place_agent(0, vec2(7.0, 0.0), Vec2::zeros());
    run(&mut env, 200);
    env
}

#[test]
fn an_agent_pushed_at_a_wall_stays_inside() {
    let env = at_wall(true);
    assert_eq!(env.info().collisions, 0);
    assert!(env.info().min_wall_gap > 0.0, "{:?}", env.info());
    assert!(env.world().positions()[0].x < 10.0 - 0.1);
    assert!(at_wall(false).info().collisions >= 1);
}

#[test]
fn a_non_finite_nominal_command_is_rejected_to_braking() {
    let cfg = bare(1, true);
    let mut env = SwarmEnv::new(cfg.env(), 0);
    env.place_agent(0, vec2(0.0, 0.0), vec2(0.5, -0.2));
    let mut f = SafetyFilter::new(cfg.safety.clone(), 0.25, 0.1);
    for bad in [vec2(Real::NAN, 0.0), vec2(0.0, Real::INFINITY)] {
        let u = f.filter(env.world(), 0, bad, &[], false);
        // u = -k v with k = 3: (-1.5, 0.6).
        assert!((u - vec2(-1.5, 0.6)).norm() < 1e-12, "{u:?}");
    }
    assert_eq!(f.stats().invalid_commands, 2);
    // A finite, harmless command passes unchanged and without a solve.
    let u = f.filter(env.world(), 0, vec2(1.0, 1.0), &[], false);
    assert_eq!(u, vec2(1.0, 1.0));
    assert_eq!(f.stats().solves, 0);
}

fn dense_eval(agents: usize, safety: bool) -> (usize, usize) {
    let mut cfg = Config::default();
    cfg.uav.count = agents;
    cfg.obstacles.density = 0.05;
    cfg.safety.enabled = safety;
    cfg.eval.episodes = 100;
    cfg.seed = 1000;
    let report = evaluate(&cfg, &EvalOptions { quiet: true }).unwrap();
    let collisions = report.episodes.iter().map(|e| e.info.collisions).sum();
    let infeasible = report.episodes.iter().map(|e| e.info.safety.infeasible).sum();
    (collisions, infeasible)
}

#[test]
fn a_hundred_dense_episodes_of_8_and_11_agents_have_zero_collisions() {
    for agents in [8, 11] {
        let (collisions, infeasible) = dense_eval(agents, true);
        assert_eq!(
            collisions, 0,
            "{agents} agents: {collisions} collisions ({infeasible} infeasible solves)"
        );
    }
    // The same scenes without the filter do collide, so the assertion above can fail.
    let (collisions, _) = dense_eval(8, false);
    assert!(collisions > 0);
}
