//! Env-steps per second of rally's step, for the side-by-side comparison with MPE2 and VMAS
//! (`benches/compare/run.sh`), and the scale sweep (`-- scale`).
//!
//! `cargo bench --bench compare -- [compare|scale] [--agents N] [--obstacles M] [--seconds S]
//! [--clarabel]`
//! prints one JSON line per measurement. Like the peers' loops, every mode computes every
//! agent's observation (neighbours, 8 range rays, pursuer sighting, targets) at every step:
//! - `world`: random accelerations (seeded), point-mass update and the rapier step: what MPE2's
//!   and VMAS's `simple_tag` with random actions do;
//! - `mid`: rally's step with the mid layer (grouping, slots, nominal control), the greedy
//!   pursuer and the reward, safety filter off;
//! - `full`: the same with the CBF-QP safety filter on (rally's default step).
//!
//! Each timing runs single-threaded for at least `--seconds` after a warm-up, on seeded scenes.

#![allow(missing_docs)]

use std::hint::black_box;
use std::time::Instant;

use rally::config::Config;
use rally::control::QpSolver;
use rally::dynamics::PointMass;
use rally::env::{GreedyPursuer, Observation, SwarmEnv};
use rally::math::{Real, vec2};
use rally::rng::{Stream, stream};
use rally::world::World;

use rand::RngExt;

struct Opts {
    agents: usize,
    obstacles: usize,
    seconds: f64,
    /// The safety filter's QP solver (`--clarabel` for the reference interior-point solver).
    solver: QpSolver,
}

/// A config with `agents` UAVs and `obstacles` random obstacles on the default arena (or a larger
/// 40 x 40 m one past 40 obstacles, with a spawn box that keeps the default swarm density).
fn scene(agents: usize, obstacles: usize, solver: QpSolver) -> Config {
    let mut cfg = Config::default();
    cfg.safety.solver = solver;
    cfg.uav.count = agents;
    if obstacles > 40 {
        cfg.arena.half_width = 20.0;
        cfg.uav.spawn_half_width = (2.0 * (agents as Real / 8.0).sqrt()).min(12.0);
    }
    let side = 2.0 * cfg.arena.half_width;
    cfg.obstacles.density = obstacles as Real / (side * side);
    cfg
}

/// Runs `step` (which does `per_call` env-steps) for at least `seconds` after a warm-up and
/// returns env-steps per second.
fn timed(seconds: f64, per_call: usize, mut step: impl FnMut()) -> f64 {
    for _ in 0..50 {
        step();
    }
    let start = Instant::now();
    let mut calls = 0usize;
    loop {
        for _ in 0..16 {
            step();
        }
        calls += 16;
        let t = start.elapsed().as_secs_f64();
        if t >= seconds {
            return (calls * per_call) as f64 / t;
        }
    }
}

fn observe_all(env: &SwarmEnv, obs: &mut Observation) {
    for i in 0..env.num_agents() {
        env.observe_into(i, obs);
        black_box(&obs);
    }
}

fn world_rate(cfg: &Config, seconds: f64) -> f64 {
    let env_cfg = cfg.env();
    let dt = env_cfg.episode.dt;
    let mut world = World::new(&env_cfg.world, dt, 7);
    let u = &env_cfg.world.uav;
    let model = PointMass::new(env_cfg.dynamics.point_mass.damping, u.max_speed, u.max_accel);
    let pursuer_model = PointMass::new(env_cfg.dynamics.point_mass.damping, 0.75, u.max_accel);
    let mut rng = stream(7, Stream::Policy);
    let a = u.max_accel;
    let (rays, range, comm) =
        (env_cfg.world.sensors.rays, env_cfg.world.sensors.ray_range, env_cfg.world.comm.radius);
    let mut scan = vec![0.0; rays];
    let mut nb = Vec::new();
    let mut steps = 0usize;
    timed(seconds, 1, || {
        if steps == env_cfg.episode.steps {
            world = World::new(&env_cfg.world, dt, 7);
            steps = 0;
        }
        for i in 0..world.num_uavs() {
            let acc = vec2(rng.random_range(-a..=a), rng.random_range(-a..=a));
            let v = model.next_velocity(world.velocities()[i], acc, dt);
            world.set_uav_velocity(i, v);
        }
        let acc = vec2(rng.random_range(-a..=a), rng.random_range(-a..=a));
        world.set_pursuer_velocity(pursuer_model.next_velocity(world.pursuer_velocity(), acc, dt));
        world.step();
        for i in 0..world.num_uavs() {
            world.neighbours(i, comm, &mut nb);
            world.ray_scan(world.positions()[i], range, &mut scan);
            black_box((&nb, &scan));
        }
        steps += 1;
    })
}

fn env_rate(cfg: &Config, safety: bool, seconds: f64) -> f64 {
    let mut cfg = cfg.clone();
    cfg.safety.enabled = safety;
    let mut env = SwarmEnv::new(cfg.env(), 7);
    let mut pursuer = GreedyPursuer::new();
    let mut obs = Observation::default();
    timed(seconds, 1, || {
        if env.done() {
            env.reset(7);
        }
        black_box(env.step(&mut pursuer));
        observe_all(&env, &mut obs);
    })
}

fn print(mode: &str, agents: usize, obstacles: usize, rate: f64) {
    println!(
        "{{\"sim\": \"rally\", \"mode\": \"{mode}\", \"batch\": 1, \"good\": {agents}, \"obstacles\": \
         {obstacles}, \"env_steps_per_s\": {rate:.1}, \"us_per_step\": {:.2}}}",
        1e6 / rate
    );
}

fn compare(o: &Opts) {
    let cfg = scene(o.agents, o.obstacles, o.solver);
    print("world", o.agents, o.obstacles, world_rate(&cfg, o.seconds));
    print("mid", o.agents, o.obstacles, env_rate(&cfg, false, o.seconds));
    let full = if o.solver == QpSolver::Clarabel { "full-clarabel" } else { "full" };
    print(full, o.agents, o.obstacles, env_rate(&cfg, true, o.seconds));
}

/// The full step for growing swarms on the 40 x 40 m arena with 100 obstacles.
fn scale(o: &Opts) {
    for n in [8usize, 16, 32, 64, 128, 256] {
        let rate = env_rate(&scene(n, o.obstacles, o.solver), true, o.seconds);
        print("full-scale", n, o.obstacles, rate);
    }
}

fn main() {
    let mut args = std::env::args().skip(1).filter(|a| a != "--bench");
    let mut what = "compare".to_string();
    let mut o = Opts { agents: 8, obstacles: 12, seconds: 2.0, solver: QpSolver::Exact };
    while let Some(a) = args.next() {
        let mut val = || args.next().and_then(|v| v.parse::<f64>().ok()).expect("a number after the flag");
        match a.as_str() {
            "--agents" => o.agents = val() as usize,
            "--obstacles" => o.obstacles = val() as usize,
            "--seconds" => o.seconds = val(),
            "--clarabel" => o.solver = QpSolver::Clarabel,
            "compare" | "scale" => what = a,
            _ => {}
        }
    }
    if what == "scale" {
        if o.obstacles == 12 {
            o.obstacles = 100;
        }
        scale(&o);
    } else {
        compare(&o);
    }
}
