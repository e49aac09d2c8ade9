//! SwarmEnv on hand-built and seeded scenes: determinism, scene independence from the policy,
//! coverage and urgency, each reward component by hand, observation masking, contact events.

use rally::config::Config;
use rally::control::ideal_shape;
use rally::env::{EnvConfig, IdlePursuer, SwarmEnv, collision_penalty};
use rally::math::{Vec2, vec2};
use rally::policy::{Decision, make_policy, make_pursuer};
use rally::runner::{EpisodeObserver, run_episode};
use rally::world::PursuerKind;

/// A quiet scene: no obstacles, pursuer parked, no repulsions, so bodies placed exactly on their
/// slots with zero velocity stay put and every term can be computed by hand.
fn quiet(agents: usize) -> EnvConfig {
    let mut c = Config::default();
    c.safety.enabled = false;
    c.uav.count = agents;
    c.obstacles.density = 0.0;
    c.pursuer.kind = PursuerKind::None;
    c.control.obstacle_range = 0.0;
    c.control.separation_range = 0.0;
    c.control.pursuer_gain = 0.0;
    c.env()
}

/// Puts agents `0..m` exactly on the `m`-gon slots around grid point `goal`, the rest far apart
/// in the arena's bottom row heading nowhere.
fn form(env: &mut SwarmEnv, goal: usize, m: usize) {
    let n = env.num_agents();
    let centre = env.goal_points()[goal];
    let mut goals = env.goals().to_vec();
    for g in goals.iter_mut().take(m) {
        *g = goal;
    }
    env.set_goals(&goals);
    let shape: Vec<Vec2> = ideal_shape(m, 0.8).collect();
    for i in 0..n {
        let p = shape.get(i).map_or_else(|| vec2(-9.0 + 4.0 * (i - m) as f64, -9.5), |s| centre + s);
        env.place_agent(i, p, Vec2::zeros());
    }
    // The optimal assignment puts agent k on vertex k again (each sits exactly on one).
    for (slot, s) in env.plan().slot.iter().zip(&shape) {
        assert_eq!(*slot, centre + s);
    }
}

fn active_goal(env: &SwarmEnv, k: usize) -> usize {
    env.world().targets().active()[k].goal
}

#[test]
fn same_seed_gives_bit_identical_episodes() {
    let cfg = Config::default();
    let run = |seed| {
        let mut p = make_policy(&cfg.policy).unwrap();
        let mut e = make_pursuer(&cfg.pursuer).unwrap();
        let mut c = cfg.env();
        c.episode.steps = 300;
        run_episode(&c, p.as_mut(), e.as_mut(), seed, &mut ())
    };
    let (a, b, c) = (run(5), run(5), run(6));
    assert_eq!(a.reward.to_bits(), b.reward.to_bits());
    assert_eq!(format!("{a:?}"), format!("{b:?}"));
    assert_ne!(a.reward.to_bits(), c.reward.to_bits());
}

/// Spawn positions, obstacle centres, active target goals and the pursuer's position.
type SceneRecord = (Vec<Vec2>, Vec<Vec2>, Vec<usize>, Vec2);

/// Records the scene at the first decision.
#[derive(Default)]
struct Scene(Option<SceneRecord>);

impl EpisodeObserver for Scene {
    fn on_decision(&mut self, env: &SwarmEnv, _d: &[Decision]) {
        if self.0.is_none() {
            let w = env.world();
            let obstacles = w.obstacles().iter().map(|o| o.center).collect();
            let targets = w.targets().active().iter().map(|t| t.goal).collect();
            self.0 = Some((w.positions().to_vec(), obstacles, targets, w.pursuer_position()));
        }
    }
}

#[test]
fn changing_the_policy_does_not_change_the_scene() {
    let mut a = Config::default();
    let mut b = Config::default();
    b.policy.roles = 1;
    b.policy.rules.threat_weight = 0.0;
    a.episode.steps = 60;
    b.episode.steps = 60;
    let scene = |cfg: &Config| {
        let mut s = Scene::default();
        let mut p = make_policy(&cfg.policy).unwrap();
        let mut e = make_pursuer(&cfg.pursuer).unwrap();
        let r = run_episode(&cfg.env(), p.as_mut(), e.as_mut(), 11, &mut s);
        (s.0.unwrap(), r)
    };
    let (sa, ra) = scene(&a);
    let (sb, rb) = scene(&b);
    assert_eq!(sa, sb, "spawn, obstacles, first targets and pursuer must not depend on the policy");
    assert_ne!(format!("{:?}", ra.terms), format!("{:?}", rb.terms), "the policies should differ in effect");
    // Nor does the obstacle field depend on the swarm size.
    let mut c = a.clone();
    c.uav.count = 11;
    let env8 = SwarmEnv::new(a.env(), 11);
    let env11 = SwarmEnv::new(c.env(), 11);
    assert_eq!(env8.world().obstacles(), env11.world().obstacles());
    assert_eq!(env8.world().targets().active(), env11.world().targets().active());
}

#[test]
fn urgency_decays_only_under_a_valid_formation_and_resamples_to_an_inactive_point() {
    let mut env = SwarmEnv::new(quiet(5), 2);
    let goal = active_goal(&env, 0);
    let other = active_goal(&env, 1);
    // Two agents are not a formation: no decay.
    form(&mut env, goal, 2);
    env.step(&mut IdlePursuer);
    assert_eq!(env.world().targets().active()[0].urgency, 1.0);
    // Three agents on the triangle: one formation, -0.003 per step.
    form(&mut env, goal, 3);
    let out = env.step(&mut IdlePursuer);
    assert!((env.world().targets().active()[0].urgency - 0.997).abs() < 1e-12);
    assert_eq!(env.world().targets().active()[1].urgency, 1.0, "the other target is not covered");
    assert_eq!(out.completed, 0);
    // Distort the triangle beyond 1 m of Hausdorff error: no longer covering.
    let centre = env.goal_points()[goal];
    env.place_agent(0, centre + vec2(0.0, 2.5), Vec2::zeros());
    let u = env.world().targets().active()[0].urgency;
    env.step(&mut IdlePursuer);
    assert!(env.plan().groups.iter().any(|g| g.members.len() == 3), "still one group");
    assert_eq!(env.world().targets().active()[0].urgency, u);
    // Back in shape, hold it until the target completes: 1 / 0.003 -> 334 covered steps in all.
    form(&mut env, goal, 3);
    let mut steps = 1;
    while env.step(&mut IdlePursuer).completed == 0 {
        steps += 1;
        assert!(steps < 400);
    }
    assert_eq!(steps, 333, "0.997 left after the first covered step: 332.3 -> 333 more");
    let fresh = env.world().targets().active()[0];
    assert_eq!(fresh.urgency, 1.0);
    assert_ne!(fresh.goal, goal);
    assert_ne!(fresh.goal, other, "resampled onto the other active target");
    assert_eq!(env.info().targets_completed, 1);
}

#[test]
fn reward_components_match_hand_computed_values() {
    // Three agents on the triangle around the first target, a fourth far away heading for it too.
    let mut env = SwarmEnv::new(quiet(4), 3);
    let goal = active_goal(&env, 0);
    let centre = env.goal_points()[goal];
    form(&mut env, goal, 3);
    let mut goals = env.goals().to_vec();
    goals[3] = goal;
    env.set_goals(&goals);
    let far = centre + vec2(if centre.x > 0.0 { -6.0 } else { 6.0 }, 0.0);
    // Agent 3 must be out of everyone's 3 m reach so it is its own group.
    env.place_agent(3, far, Vec2::zeros());
    let out = env.step(&mut IdlePursuer);
    let t = out.terms;
    assert!(t.formation.abs() < 1e-9, "exact triangle: F = 0, got {}", t.formation);
    // N: three agents 0.8 m from the goal, one at 6 m, urgency 1, over half width 10 m.
    // Agent 3 is lone, so it moved one step towards the goal: 6 - 0.1 * v'.
    let d3 = (env.world().positions()[3] - centre).norm();
    assert!((t.navigation - (3.0 * 0.8 + d3) / 10.0).abs() < 1e-9, "N = {}", t.navigation);
    assert!((d3 - (6.0 - 0.1 * 0.3)).abs() < 1e-9, "from rest, v' = a_max dt = 0.3 m/s");
    // C: one covering formation of 3 with urgency 1 (urgency before this step's decay).
    assert!((t.completion - 3.0).abs() < 1e-12);
    assert_eq!(t.enemy, 0.0);
    assert_eq!(t.collision, 0.0);
    let w = &env.config().reward.weights;
    assert!((out.reward - (-w.navigation * t.navigation + w.completion * 3.0)).abs() < 1e-9);
}

#[test]
fn enemy_and_collision_terms_on_a_hand_built_scene() {
    let mut cfg = quiet(3);
    cfg.world.targets.xs = vec![-9.0, 5.0];
    cfg.world.targets.ys = vec![0.0];
    let mut env = SwarmEnv::new(cfg, 1);
    let left = env.goal_points().iter().position(|p| p.x == -9.0).unwrap();
    form(&mut env, left, 3);
    // The triangle's lower-left vertex sits at x = -9 - 0.8 cos(30 deg): 0.2072 m of wall gap.
    let p = env.world().positions().to_vec();
    let gap = 10.0 - (-p[1].x) - 0.1;
    assert!((gap - (10.0 - 9.0 - 0.8 * (30f64).to_radians().cos() - 0.1)).abs() < 1e-12);
    // The pursuer (not moving) 1.5 m right of the top vertex: E = 2 - 1.5 for it, and the others
    // are farther than 2 m.
    let pe = p[0] + vec2(1.5, 0.0);
    env.place_pursuer(pe, Vec2::zeros());
    let out = env.step(&mut IdlePursuer);
    let want_e: f64 = p.iter().map(|q| (2.0 - (q - pe).norm()).max(0.0)).sum();
    assert!((out.terms.enemy - want_e).abs() < 1e-9);
    assert!(want_e >= 0.5 - 1e-12);
    assert!((out.terms.collision - collision_penalty(gap)).abs() < 1e-9);
    assert!((collision_penalty(gap) - (8.0 * (0.5 - gap) + 1.0)).abs() < 1e-12);
    // Time under threat: agents within 2 m for one step of 0.1 s.
    let under = p.iter().filter(|q| (*q - pe).norm() < 2.0).count();
    assert!((env.info().threat_time - under as f64 * 0.1).abs() < 1e-12);
}

#[test]
fn pursuer_is_observed_only_within_three_metres() {
    let mut env = SwarmEnv::new(quiet(2), 4);
    env.place_agent(0, vec2(0.0, 0.0), Vec2::zeros());
    env.place_agent(1, vec2(6.0, 6.0), Vec2::zeros());
    env.place_pursuer(vec2(2.99, 0.0), vec2(0.5, 0.0));
    let o = env.observations();
    let seen = o[0].pursuer.expect("2.99 m is inside the 3 m radius");
    assert_eq!(seen.position, vec2(2.99, 0.0));
    assert_eq!(seen.velocity, vec2(0.5, 0.0));
    assert!(o[1].pursuer.is_none());
    env.place_pursuer(vec2(3.01, 0.0), Vec2::zeros());
    assert!(env.observations()[0].pursuer.is_none());
}

#[test]
fn rays_read_the_distance_to_walls_and_obstacles() {
    let mut env = SwarmEnv::new(quiet(1), 0);
    env.place_agent(0, vec2(8.5, 0.0), Vec2::zeros());
    let o = &env.observations()[0];
    assert_eq!(o.rays.len(), 8);
    assert!((o.rays[0] - 1.5).abs() < 1e-6, "+x ray hits the wall 1.5 m away: {}", o.rays[0]);
    assert_eq!(o.rays[4], 3.0, "-x ray sees nothing within 3 m");
    // With the default obstacle field, some ray of some agent position sees an obstacle.
    let mut env = SwarmEnv::new(Config::default().env(), 0);
    let ob = env.world().obstacles()[0];
    env.place_agent(0, ob.center + vec2(-1.4, 0.0), Vec2::zeros());
    let r = env.observations()[0].rays[0];
    assert!((r - 1.0).abs() < 1e-6, "obstacle surface 1.4 - 0.4 = 1.0 m ahead, got {r}");
}

#[test]
fn contacts_are_counted_from_rapier_events() {
    // No control and no damping: a body keeps its velocity until something stops it.
    let mut cfg = quiet(2);
    cfg.control.kp = 0.0;
    cfg.control.kd = 0.0;
    cfg.dynamics.point_mass.damping = 0.0;
    let mut env = SwarmEnv::new(cfg, 0);
    // Agent 0 flies at full speed into the right wall from 0.3 m away; agent 1 rests far off.
    env.place_agent(0, vec2(9.6, -5.0), vec2(1.0, 0.0));
    env.place_agent(1, vec2(-5.0, -5.0), Vec2::zeros());
    for _ in 0..10 {
        env.step(&mut IdlePursuer);
    }
    assert_eq!(env.info().collisions, 1, "one contact started: {:?}", env.info());
    let x = env.world().positions()[0].x;
    assert!(x <= 10.0 - 0.1 + 0.02, "rapier keeps the disc inside the wall: x = {x}");
    assert_eq!(env.info().min_wall_gap, 0.0);
}
