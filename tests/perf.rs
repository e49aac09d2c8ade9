//! Performance guards: no heap allocation in rally's steady-state step code (counted per thread
//! with `allocation-counter`, so tests running in parallel do not disturb it; rapier's own few
//! per-step allocations are bounded), and the memory one environment holds.

use rally::config::Config;
use rally::control::{Planner, SafetyFilter, nominal_command};
use rally::env::{GreedyPursuer, Observation, PursuerPolicy, SwarmEnv};

/// Steps before counting: scratch buffers, rapier's pair tables and the planner's group lists
/// reach their working sizes in the first steps.
const WARM_UP: usize = 200;

fn counting_is_active() {
    let boxed = allocation_counter::measure(|| {
        std::hint::black_box(Box::new(7u64));
    });
    assert_eq!(boxed.count_total, 1, "the counting allocator is not installed: the test would be vacuous");
}

/// Allocations rapier 0.36 makes in every step however it is driven: `PhysicsWorld::step` takes
/// the bodies' modified-list with `mem::take`, so the next velocity update grows a fresh `Vec`
/// (malloc + 2 reallocs for 9 bodies) plus one more list of its own in release (measured: median
/// 4 per step in release, 5 in the test profile, whose validation pass adds its own).
const RAPIER_PER_STEP: u64 = if cfg!(debug_assertions) { 5 } else { 4 };

/// Over `steps` steady-state steps of seed `seed`: the allocations of the whole step (with every
/// agent's observation, as a learner takes them), and those of rally's own per-step work run on
/// the same states: nominal commands, the safety filter with its QP, the formation planner,
/// neighbour queries, range rays, observations and the pursuer. Returns (whole step per step,
/// rally's own in total, QP solves).
fn steady_state(cfg: &Config, seed: u64, steps: usize) -> (Vec<u64>, u64, usize) {
    let ec = cfg.env();
    let mut env = SwarmEnv::new(ec.clone(), seed);
    let mut pursuer = GreedyPursuer::new();
    let mut obs = Observation::default();
    let mut obs2 = Observation::default();
    let mut filter = SafetyFilter::new(ec.safety.clone(), ec.dynamics.point_mass.damping, ec.episode.dt);
    let mut planner = Planner::new(ec.control.clone());
    let mut other = GreedyPursuer::new();
    let mut nb = Vec::new();
    let mut rays = vec![0.0; ec.world.sensors.rays];
    let mut ours = |env: &SwarmEnv| {
        let w = env.world();
        for i in 0..env.num_agents() {
            let seen = env.sees_pursuer(i);
            let slot = env.plan().slot[i];
            let u = nominal_command(&ec.control, w, i, slot, &env.neighbours()[i], seen);
            std::hint::black_box(filter.filter(w, i, u, &env.neighbours()[i], seen));
            w.neighbours(i, ec.world.comm.radius, &mut nb);
            w.ray_scan(w.positions()[i], ec.world.sensors.ray_range, &mut rays);
            env.observe_into(i, &mut obs2);
        }
        planner.plan(w.positions(), env.goals(), env.goal_points(), env.neighbours());
        std::hint::black_box(other.act(&env.pursuer_view()));
    };
    for _ in 0..WARM_UP {
        env.step(&mut pursuer);
        ours(&env);
    }
    let mut whole = Vec::with_capacity(steps);
    let mut own = 0;
    for _ in 0..steps {
        let info = allocation_counter::measure(|| {
            std::hint::black_box(env.step(&mut pursuer));
            for i in 0..env.num_agents() {
                env.observe_into(i, &mut obs);
            }
        });
        whole.push(info.count_total);
        own += allocation_counter::measure(|| ours(&env)).count_total;
    }
    (whole, own, filter.stats().solves)
}

#[test]
fn steady_state_step_with_mid_layer_and_safety_filter_does_not_allocate() {
    counting_is_active();
    // The default scene (8 UAVs, 12 obstacles, greedy pursuer, mid layer, CBF-QP filter on) and
    // the paper's 11 UAVs.
    let mut eleven = Config::default();
    eleven.uav.count = 11;
    let mut solves = 0;
    for (cfg, seed) in [(Config::default(), 7), (Config::default(), 8), (eleven, 3)] {
        assert!(cfg.safety.enabled);
        let (whole, own, s) = steady_state(&cfg, seed, 400);
        assert_eq!(own, 0, "seed {seed}: rally's step code allocated {own} times in 400 steps");
        // rapier's per-step lists, plus its pair tables when bodies come into contact.
        let total: u64 = whole.iter().sum();
        let typical = {
            let mut sorted = whole.clone();
            sorted.sort_unstable();
            sorted[sorted.len() / 2]
        };
        eprintln!("seed {seed}: whole step allocations: median {typical}, total {total} in 400 steps");
        assert!(typical <= RAPIER_PER_STEP, "seed {seed}: median step allocated {typical} times");
        assert!(total <= 400 * (RAPIER_PER_STEP + 1), "seed {seed}: {total} allocations in 400 steps");
        solves += s;
    }
    assert!(solves > 0, "no QP was solved in the window: the solver path went untested");
}

#[test]
fn one_environment_of_11_agents_holds_under_2_mb() {
    counting_is_active();
    let mut cfg = Config::default();
    cfg.uav.count = 11;
    let mut slot = None;
    let info = allocation_counter::measure(|| {
        let mut env = SwarmEnv::new(cfg.env(), 5);
        let mut pursuer = GreedyPursuer::new();
        for _ in 0..300 {
            env.step(&mut pursuer);
        }
        slot = Some(env);
    });
    let held = info.bytes_current as usize + std::mem::size_of::<SwarmEnv>();
    eprintln!(
        "SwarmEnv, 11 agents: {held} bytes held after 300 steps ({} allocations live), peak {} bytes",
        info.count_current, info.bytes_max
    );
    assert!(held < 2 << 20, "{held} bytes per environment");
    // A real environment, not an empty shell: at least its bodies and scratch.
    assert!(held > 10_000, "{held} bytes is implausibly small");
    drop(slot);
}
