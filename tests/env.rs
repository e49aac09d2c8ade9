//! SwarmEnv on hand-built and seeded scenes: determinism, scene independence from the policy,
//! coverage and urgency, each reward component by hand, observation masking, contact events.

use rally::config::Config;
use rally::control::ideal_shape;
use rally::env::{
    AgentSum, DangerTime, EnemyForm, EnvConfig, EpisodeReturn, IdlePursuer, Navigation, StepOutcome,
    SwarmEnv, collision_penalty,
};
use rally::math::{Vec2, vec2};
use rally::policy::{Decision, make_policy, make_pursuer};
use rally::runner::{EpisodeObserver, run_episode};
use rally::world::{CoverRule, DecayPer, PursuerKind};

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
    // Three agents on the triangle: one formation of 3 members, -3 x 0.003 per step.
    form(&mut env, goal, 3);
    let out = env.step(&mut IdlePursuer);
    assert!((env.world().targets().active()[0].urgency - 0.991).abs() < 1e-12);
    assert_eq!(env.world().targets().active()[1].urgency, 1.0, "the other target is not covered");
    assert_eq!(out.completed, 0);
    // Distort the triangle beyond 1 m of Hausdorff error: no longer covering.
    let centre = env.goal_points()[goal];
    env.place_agent(0, centre + vec2(0.0, 2.5), Vec2::zeros());
    let u = env.world().targets().active()[0].urgency;
    env.step(&mut IdlePursuer);
    assert!(env.plan().groups.iter().any(|g| g.members.len() == 3), "still one group");
    assert_eq!(env.world().targets().active()[0].urgency, u);
    // Back in shape, hold it until the target completes: 1 / 0.009 -> 112 covered steps in all.
    form(&mut env, goal, 3);
    let mut steps = 1;
    while env.step(&mut IdlePursuer).completed == 0 {
        steps += 1;
        assert!(steps < 400);
    }
    assert_eq!(steps, 111, "0.991 left after the first covered step: 110.1 -> 111 more");
    let fresh = env.world().targets().active()[0];
    assert_eq!(fresh.urgency, 1.0);
    assert_ne!(fresh.goal, goal);
    assert_ne!(fresh.goal, other, "resampled onto the other active target");
    assert_eq!(env.info().targets_completed, 1);
}

#[test]
fn urgency_after_k_steps_of_a_formation_of_m_members_is_one_minus_w_d_m_k() {
    for m in [3, 4] {
        let mut env = SwarmEnv::new(quiet(m), 2);
        let goal = active_goal(&env, 0);
        form(&mut env, goal, m);
        let mut k = 0;
        loop {
            k += 1;
            let out = env.step(&mut IdlePursuer);
            if out.completed > 0 {
                break;
            }
            let want = (1.0 - 0.003 * m as f64 * k as f64).max(0.0);
            assert!((env.world().targets().active()[0].urgency - want).abs() < 1e-9, "m = {m}, k = {k}");
        }
        // CIHRL Eq. 19: a formation of 4 finishes a target in ceil(1 / 0.012) = 84 steps, of 3 in 112.
        assert_eq!(k, if m == 3 { 112 } else { 84 });
        // Per formation instead (decay_per = "formation"): 334 steps whatever its size.
        let mut cfg = quiet(m);
        cfg.world.targets.decay_per = DecayPer::Formation;
        let mut env = SwarmEnv::new(cfg, 2);
        form(&mut env, goal, m);
        let mut k = 1;
        while env.step(&mut IdlePursuer).completed == 0 {
            k += 1;
        }
        assert_eq!(k, 334);
    }
}

#[test]
fn coverage_follows_the_centroid_unless_every_member_must_be_near() {
    // A triangle whose centroid is 2.5 m from the target: its far vertex is 3.3 m away.
    for (rule, covers) in [(CoverRule::Centroid, true), (CoverRule::AllMembers, false)] {
        let mut cfg = quiet(3);
        cfg.world.targets.cover_rule = rule;
        let mut env = SwarmEnv::new(cfg, 3);
        let goal = active_goal(&env, 0);
        let centre = env.goal_points()[goal];
        let away = vec2(if centre.x > 0.0 { -2.5 } else { 2.5 }, 0.0);
        env.set_goals(&[goal; 3]);
        // The triangle's vertices are at angles 90, 210 and 330 deg; one of the lower two points away.
        let shape: Vec<Vec2> = ideal_shape(3, 0.8).collect();
        for (i, s) in shape.iter().enumerate() {
            env.place_agent(i, centre + away + s, Vec2::zeros());
        }
        let far = (0..3).map(|i| (env.world().positions()[i] - centre).norm()).fold(0.0, f64::max);
        assert!(far > 3.0, "a vertex is beyond 3 m: {far}");
        let out = env.step(&mut IdlePursuer);
        assert_eq!(out.terms.completion > 0.0, covers, "{rule:?}");
        let u = env.world().targets().active()[0].urgency;
        assert_eq!(u < 1.0, covers, "{rule:?}: urgency {u}");
    }
}

#[test]
fn the_formation_term_carries_the_lag_of_the_last_step() {
    // An exact triangle has HD 0; with one vertex 0.4 m further out it has HD ~0.27.
    let mut env = SwarmEnv::new(quiet(3), 3);
    let goal = active_goal(&env, 0);
    form(&mut env, goal, 3);
    assert!(env.step(&mut IdlePursuer).terms.formation.abs() < 1e-9);
    let c = env.goal_points()[goal];
    let shape: Vec<Vec2> = ideal_shape(3, 0.8).collect();
    let scene = |env: &mut SwarmEnv| {
        for (i, s) in shape.iter().enumerate() {
            env.place_agent(i, c + s * if i == 0 { 1.5 } else { 1.0 }, Vec2::zeros());
        }
    };
    scene(&mut env);
    let hd = {
        let p = env.world().positions();
        let centroid = (p[0] + p[1] + p[2]) / 3.0;
        let rel: Vec<Vec2> = p.iter().map(|q| q - centroid).collect();
        rally::math::hausdorff(&rel, &shape)
    };
    let f1 = env.step(&mut IdlePursuer).terms.formation;
    scene(&mut env);
    let f2 = env.step(&mut IdlePursuer).terms.formation;
    // F(t) = HD(t) - 0.3 F(t-1), F before the distortion 0. The bodies move a little in one step
    // (the PD pulls them to their slots), so HD is recomputed after each step within 2 cm.
    assert!((f1 - hd).abs() < 0.02, "F1 = {f1}, HD = {hd}");
    assert!((f2 - (hd - 0.3 * f1)).abs() < 0.02, "F2 = {f2}, want {}", hd - 0.3 * f1);
    assert!(hd > 0.2, "HD = {hd}");
}

#[test]
fn the_episode_return_is_the_per_step_sum_over_the_decision_interval() {
    #[derive(Default)]
    struct Sum(f64, usize);
    impl EpisodeObserver for Sum {
        fn on_step(&mut self, _env: &SwarmEnv, out: &StepOutcome) {
            self.0 += out.reward;
            self.1 += 1;
        }
    }
    let cfg = Config::default();
    let mut c = cfg.env();
    c.episode.steps = 200;
    let run = |c: &EnvConfig| {
        let mut p = make_policy(&cfg.policy).unwrap();
        let mut e = make_pursuer(&cfg.pursuer).unwrap();
        let mut sum = Sum::default();
        let r = run_episode(c, p.as_mut(), e.as_mut(), 4, &mut sum);
        (r, sum)
    };
    let (r, sum) = run(&c);
    assert_eq!(sum.1, 200);
    assert!((r.reward - sum.0 / 50.0).abs() < 1e-9 * sum.0.abs(), "{} vs {}", r.reward, sum.0 / 50.0);
    let w = &c.reward.weights;
    assert!((r.terms.total(w) - r.reward).abs() < 1e-9 * r.reward.abs(), "components add up to the return");
    c.reward.episode_return = EpisodeReturn::StepSum;
    let (r2, sum2) = run(&c);
    assert_eq!(r2.reward.to_bits(), sum2.0.to_bits());
}

#[test]
fn reward_components_match_hand_computed_values() {
    // Three agents on the triangle around the first target, a fourth far away heading for it too.
    // Navigation to the own goal first (the default is every agent to every target, below).
    let mut own = quiet(4);
    own.reward.navigation = Navigation::OwnGoal;
    let mut env = SwarmEnv::new(own, 3);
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
    // N (own goal): three agents 0.8 m from the goal, one at 6 m, urgency 1, in metres.
    // Agent 3 is lone, so it moved one step towards the goal: 6 - 0.1 * v'.
    let d3 = (env.world().positions()[3] - centre).norm();
    assert!((t.navigation - (3.0 * 0.8 + d3)).abs() < 1e-9, "N = {}", t.navigation);
    assert!((d3 - (6.0 - 0.1 * 0.3)).abs() < 1e-9, "from rest, v' = a_max dt = 0.3 m/s");
    // C: one covering formation of 3 with urgency 1 (urgency before this step's decay).
    assert!((t.completion - 3.0).abs() < 1e-12);
    assert_eq!(t.enemy, 0.0);
    assert_eq!(t.collision, 0.0);
    let w = &env.config().reward.weights;
    assert!((out.reward - (-w.navigation * t.navigation + w.completion * 3.0)).abs() < 1e-9);
    // N over every active target (CIHRL Eq. 16) on the same scene: every agent's urgency-weighted
    // distance to both targets, on the post-step positions (where the terms are scored); summed
    // over the targets, or their mean (the default: the sum / 2 for the 2 active targets).
    for (nav, per) in [(Navigation::AllTargets, 1.0), (Navigation::AllTargetsMean, 2.0)] {
        let mut cfg = env.config().clone();
        cfg.reward.navigation = nav;
        let mut all = SwarmEnv::new(cfg, 3);
        all.set_goals(env.goals());
        for (i, q) in env.world().positions().iter().enumerate() {
            all.place_agent(i, *q, Vec2::zeros());
        }
        let targets = all.world().targets().active().to_vec();
        assert_eq!(targets.len(), 2);
        let out = all.step(&mut IdlePursuer);
        let want: f64 = all
            .world()
            .positions()
            .iter()
            .map(|q| targets.iter().map(|t| t.urgency * (q - t.position).norm()).sum::<f64>())
            .sum::<f64>()
            / per;
        assert!(
            (out.terms.navigation - want).abs() < 1e-9,
            "{nav:?}: N = {}, want {want}",
            out.terms.navigation
        );
    }
    assert_eq!(quiet(1).reward.navigation, Navigation::AllTargetsMean);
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
    let mut depth = env.config().clone();
    env.place_pursuer(pe, Vec2::zeros());
    let out = env.step(&mut IdlePursuer);
    // The default reading of Eq. 20: the share of the 3 agents within 2 m.
    let under = p.iter().filter(|q| (*q - pe).norm() < 2.0).count();
    assert!(under >= 1);
    assert!((out.terms.enemy - under as f64 / 3.0).abs() < 1e-12, "E = {}", out.terms.enemy);
    // The depth reading, summed over the agents, on the same scene.
    depth.reward.enemy_form = EnemyForm::Depth;
    depth.reward.enemy_agents = AgentSum::Sum;
    let mut d = SwarmEnv::new(depth, 1);
    form(&mut d, left, 3);
    d.place_pursuer(pe, Vec2::zeros());
    let want_e: f64 = p.iter().map(|q| (2.0 - (q - pe).norm()).max(0.0)).sum();
    assert!((d.step(&mut IdlePursuer).terms.enemy - want_e).abs() < 1e-9);
    assert!(want_e >= 0.5 - 1e-12);
    assert!((out.terms.collision - collision_penalty(gap)).abs() < 1e-9);
    assert!((collision_penalty(gap) - (8.0 * (0.5 - gap) + 1.0)).abs() < 1e-12);
    // Time under threat: agents within 2 m for one step of 0.1 s; CIHRL's E the swarm's total by
    // default, per UAV (/ 3) when asked.
    assert!((env.info().threat_time - under as f64 * 0.1).abs() < 1e-12);
    assert_eq!(env.info().danger_time, Some(env.info().threat_time));
    let mut per = env.config().clone();
    per.reward.danger_time = DangerTime::PerUav;
    let mut e = SwarmEnv::new(per, 1);
    form(&mut e, left, 3);
    e.place_pursuer(pe, Vec2::zeros());
    e.step(&mut IdlePursuer);
    assert!((e.info().danger_time.unwrap() - under as f64 * 0.1 / 3.0).abs() < 1e-12);
}

#[test]
fn the_enemy_is_in_every_observation_by_default() {
    let mut cfg = quiet(2);
    cfg.world.pursuer.kind = PursuerKind::Greedy;
    let mut env = SwarmEnv::new(cfg, 4);
    env.place_agent(0, vec2(0.0, 0.0), Vec2::zeros());
    env.place_agent(1, vec2(-6.0, -6.0), Vec2::zeros());
    env.place_pursuer(vec2(10.0 - 0.2, 0.0), vec2(-0.5, 0.0));
    let o = env.observations();
    let seen = o[0].pursuer.expect("the paper's o_i holds the enemy at 9.8 m");
    assert_eq!(seen.position, vec2(9.8, 0.0));
    assert_eq!(seen.velocity, vec2(-0.5, 0.0));
    assert!(o[1].pursuer.is_some(), "and at 17.4 m");
    // No pursuer: nothing to observe.
    let env = SwarmEnv::new(quiet(1), 4);
    assert!(env.observations()[0].pursuer.is_none());
}

#[test]
fn with_an_enemy_range_the_pursuer_is_observed_only_within_it() {
    let mut cfg = quiet(2);
    cfg.world.pursuer.kind = PursuerKind::Greedy;
    cfg.world.sensors.enemy_range = 3.0;
    let mut env = SwarmEnv::new(cfg, 4);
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
