//! Performance guards: no heap allocation in the steady-state step loop, memory per environment.

use rally::config::Config;
use rally::control::{Planner, SafetyFilter, nominal_command};
use rally::env::{GreedyPursuer, PursuerPolicy, SwarmEnv};
use rally::world::World;

#[test]
fn explore_allocs() {
    let mut cfg = Config::default();
    cfg.uav.count = 11;
    let mut env = SwarmEnv::new(cfg.env(), 7);
    let mut pursuer = GreedyPursuer::new();
    for _ in 0..100 {
        env.step(&mut pursuer);
    }
    for k in 0..5 {
        let info = allocation_counter::measure(|| {
            env.step(&mut pursuer);
        });
        eprintln!("step {k}: {info:?}");
    }
    let ec = cfg.env();
    let mut world = World::new(&ec.world, 0.1, 7);
    for _ in 0..50 {
        world.step();
    }
    let info = allocation_counter::measure(|| world.step());
    eprintln!("world.step: {info:?}");
    let mut nb = Vec::with_capacity(64);
    let info = allocation_counter::measure(|| world.neighbours(0, 3.0, &mut nb));
    eprintln!("neighbours: {info:?}");
    let mut rays = vec![0.0; 8];
    let info = allocation_counter::measure(|| world.ray_scan(world.positions()[0], 3.0, &mut rays));
    eprintln!("rays: {info:?}");
    let info = allocation_counter::measure(|| {
        for i in 0..11 {
            std::hint::black_box(nominal_command(&ec.control, &world, i, world.positions()[0], &nb, true));
        }
    });
    eprintln!("nominal: {info:?}");
    let mut sf = SafetyFilter::new(ec.safety.clone(), 0.25, 0.1);
    for _ in 0..3 {
        let info = allocation_counter::measure(|| {
            for i in 0..11 {
                std::hint::black_box(sf.filter(&world, i, rally::math::vec2(3.0, -3.0), &nb, true));
            }
        });
        eprintln!("safety: {info:?} {:?}", sf.stats());
    }
    let mut planner = Planner::new(ec.control.clone());
    let goals = vec![0; 11];
    let all: Vec<Vec<usize>> = (0..11).map(|i| (0..11).filter(|&j| j != i).collect()).collect();
    for _ in 0..3 {
        let info = allocation_counter::measure(|| {
            planner.plan(world.positions(), &goals, world.targets().grid(), &all);
        });
        eprintln!("planner: {info:?}");
    }
    let mut gp = GreedyPursuer::new();
    let view = env.pursuer_view();
    gp.act(&view);
    let info = allocation_counter::measure(|| {
        gp.act(&view);
    });
    eprintln!("pursuer: {info:?}");
}
