//! The step-by-step environment of outside learners (`runner::GymEnv`, the Python binding's
//! core) against the episode loop of `rally eval`: the same seed and the baseline's goals give
//! the same return, bit for bit; the window rewards add up to it; the parts add up to each
//! reward; bad actions are errors that name the agent; the low level flies what it is told.

use rally::config::Config;
use rally::env::EpisodeReturn;
use rally::llm::BackendKind;
use rally::policy::PolicyKind;
use rally::runner::{ActionError, GymEnv, Level, RunSetup};

use crate::support::small_config;

fn config(kind: PolicyKind) -> Config {
    let mut c = small_config(40, 6, 160, kind);
    c.llm.backend = BackendKind::Rules;
    c
}

/// Drives a whole episode with the baseline's goals; returns (sum of window rewards, return).
fn baseline_episode(g: &mut GymEnv) -> (f64, f64, usize) {
    let (mut sum, mut windows) = (0.0, 0);
    while !g.done() {
        let goals: Vec<i64> = g.baseline_goals().iter().map(|&x| x as i64).collect();
        let s = g.step_goals(&goals).unwrap();
        let parts =
            s.parts.formation + s.parts.navigation + s.parts.completion + s.parts.enemy + s.parts.collision;
        assert!((parts - s.reward).abs() <= 1e-9 * (1.0 + s.reward.abs()), "{parts} vs {}", s.reward);
        sum += s.reward;
        windows += 1;
    }
    (sum, g.episode_return(), windows)
}

#[test]
fn the_high_level_with_the_baseline_goals_is_rally_evals_episode() {
    for kind in [PolicyKind::Rules, PolicyKind::Rally] {
        let cfg = config(kind);
        let setup = RunSetup::new(&cfg, 1, "test").unwrap();
        let mut g = GymEnv::new(&cfg, Level::High).unwrap();
        for seed in [40, 41] {
            let want = setup.run(seed, &mut ());
            g.reset(seed);
            let (sum, ret, windows) = baseline_episode(&mut g);
            assert_eq!(ret.to_bits(), want.reward.to_bits(), "{kind:?} seed {seed}");
            assert_eq!(sum.to_bits(), want.reward.to_bits(), "{kind:?} seed {seed}: window rewards");
            // 160 steps in windows of 50: 50 + 50 + 50 + 10.
            assert_eq!((windows, want.decisions), (4, 4));
            assert_eq!(g.max_steps(), 4);
            assert_eq!(g.env().info(), &want.info);
        }
    }
}

#[test]
fn step_sums_add_up_the_same_bits_and_observations_have_the_documented_width() {
    let mut cfg = config(PolicyKind::Rules);
    cfg.reward.episode_return = EpisodeReturn::StepSum;
    let want = RunSetup::new(&cfg, 1, "test").unwrap().run(40, &mut ());
    let mut g = GymEnv::new(&cfg, Level::High).unwrap();
    let (_, ret, _) = baseline_episode(&mut g);
    assert_eq!(ret.to_bits(), want.reward.to_bits());
    // own 4 + pursuer 5 + targets 3 x K + rays + neighbour count 1 + |G| one-hot + |G| heard.
    let c = g.config();
    let goals = c.world.targets.xs.len() * c.world.targets.ys.len();
    let dim = 4 + 5 + 3 * c.world.targets.active + c.world.sensors.rays + 1 + 2 * goals;
    assert_eq!((g.obs_dim(), g.num_goals()), (dim, goals));
    g.reset(40);
    let obs = g.observe().to_vec();
    assert_eq!(obs.len(), 6 * dim);
    // Each agent's own goal is one-hot, and the heard shares add up to 1 (or 0 when alone).
    for a in obs.chunks(dim) {
        let hot = &a[dim - 2 * goals..dim - goals];
        assert_eq!(hot.iter().filter(|&&x| x == 1.0).count(), 1);
        let heard: f32 = a[dim - goals..].iter().sum();
        assert!(heard == 0.0 || (heard - 1.0).abs() < 1e-5, "{heard}");
    }
}

#[test]
fn bad_actions_name_the_agent_and_a_finished_episode_refuses_steps() {
    let cfg = config(PolicyKind::Rules);
    let mut g = GymEnv::new(&cfg, Level::High).unwrap();
    let n = g.num_goals() as i64;
    assert_eq!(g.step_goals(&[0; 5]).unwrap_err(), ActionError::Count { expected: 6, got: 5 });
    let e = g.step_goals(&[0, 0, n, 0, 0, 0]).unwrap_err();
    assert_eq!(e.to_string(), format!("agent 2: goal {n} is outside 0..{n}"));
    assert!(matches!(g.step_goals(&[0, 0, 0, 0, 0, -1]), Err(ActionError::Goal { agent: 5, .. })));
    while !g.done() {
        g.step_goals(&[0; 6]).unwrap();
    }
    assert_eq!(g.step_goals(&[0; 6]).unwrap_err(), ActionError::Done);
    let mut low = GymEnv::new(&cfg, Level::Low).unwrap();
    let e =
        low.step_accel(&[[0.0, 0.0], [f64::NAN, 0.0], [0.0; 2], [0.0; 2], [0.0; 2], [0.0; 2]]).unwrap_err();
    assert!(e.to_string().starts_with("agent 1: acceleration"), "{e}");
}

#[test]
fn the_low_level_flies_the_given_accelerations_within_the_uav_limit() {
    let mut cfg = config(PolicyKind::Rules);
    cfg.safety.enabled = false;
    cfg.pursuer.kind = rally::world::PursuerKind::None;
    let mut g = GymEnv::new(&cfg, Level::Low).unwrap();
    assert_eq!(g.max_steps(), 160);
    let (dt, amax, vmax) = (cfg.episode.dt, cfg.uav.max_accel, cfg.uav.max_speed);
    let p0 = g.env().world().positions()[0];
    // +x at the limit for UAV 0, twice the limit (clipped) for UAV 1, nothing for the rest.
    let mut accel = vec![[0.0, 0.0]; 6];
    accel[0] = [amax, 0.0];
    accel[1] = [2.0 * amax, 0.0];
    let mut total = 0.0;
    for _ in 0..5 {
        let s = g.step_accel(&accel).unwrap();
        total += s.reward;
    }
    let v = g.env().world().velocities();
    assert!(v[0].x > 0.0 && v[0].x <= vmax + 1e-9 && v[0].x <= 5.0 * amax * dt + 1e-9, "{:?}", v[0]);
    assert!((v[1].x - v[0].x).abs() < 1e-9, "the command is clipped to max_accel: {:?} vs {:?}", v[1], v[0]);
    assert!(g.env().world().positions()[0].x > p0.x);
    assert_eq!(total.to_bits(), g.episode_return().to_bits());
}

#[test]
fn a_frame_of_the_live_environment_shows_the_swarm_where_it_is() {
    let cfg = config(PolicyKind::Rules);
    let mut g = GymEnv::new(&cfg, Level::High).unwrap();
    let (w, h) = (200u32, 160u32);
    let first = g.render((w, h)).unwrap();
    assert_eq!(first.len(), (w * h * 3) as usize);
    let white = first.chunks(3).filter(|p| p == &[255, 255, 255]).count() as f64 / (w * h) as f64;
    assert!(0.5 < white && white < 0.999, "{white}");
    let goals: Vec<i64> = g.baseline_goals().iter().map(|&x| x as i64).collect();
    g.step_goals(&goals).unwrap();
    assert_ne!(g.render((w, h)).unwrap(), first, "the swarm moved");
    let e = g.render((10, 10)).unwrap_err().to_string();
    assert!(e.starts_with("cannot render the frame: image size 10x10"), "{e}");
}
