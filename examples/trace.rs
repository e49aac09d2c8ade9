//! Scratch: trace one episode (developer aid).
use rally::config::Config;
use rally::env::{GreedyPursuer, SwarmEnv};
use rally::policy::{DecisionContext, make_policy};

fn main() {
    let cfg = Config::default();
    let ec = cfg.env();
    let mut env = SwarmEnv::new(ec.clone(), 1);
    let mut pol = make_policy(&cfg.policy);
    let mut pur = GreedyPursuer::new();
    let mut state = vec![];
    println!(
        "obstacles {:?}",
        env.world().obstacles().iter().map(|o| (o.center.x as i32, o.center.y as i32)).collect::<Vec<_>>()
    );
    while !env.done() {
        if env.decision_due() {
            let obs = env.observations();
            let reach: Vec<Vec<usize>> = (0..env.num_agents()).map(|i| env.reachable(i, 1)).collect();
            env.state_vector(&mut state);
            let ctx = DecisionContext {
                step: env.step_index(),
                observations: &obs,
                reach: &reach,
                goal_points: env.goal_points(),
                max_formation: 8,
                min_formation: 3,
                half_width: 10.0,
                state: &state,
            };
            let d = pol.decide(&ctx);
            let goals: Vec<usize> = d.iter().map(|d| d.goal).collect();
            let roles: Vec<String> = d.iter().map(|d| d.role.name()[..2].to_string()).collect();
            let t: Vec<_> =
                env.world().targets().active().iter().map(|t| (t.goal, (t.urgency * 100.0) as i32)).collect();
            println!(
                "t={} targets {:?} goals {:?} roles {:?} groups {:?}",
                env.step_index(),
                t,
                goals,
                roles,
                env.plan().groups.iter().map(|g| g.members.len()).collect::<Vec<_>>()
            );
            env.set_goals(&goals);
        }
        let out = env.step(&mut pur);
        if env.step_index().is_multiple_of(25) {
            let p = env.world().positions();
            let pe = env.world().pursuer_position();
            let dmin = p.iter().map(|q| (q - pe).norm()).fold(f64::INFINITY, f64::min);
            let cen = p.iter().fold(rally::math::Vec2::zeros(), |a, b| a + b) / p.len() as f64;
            println!(
                "  t={} pe=({:.1},{:.1}) cen=({:.1},{:.1}) dmin={:.2} F={:.2} N={:.2} C={:.2} E={:.2} K={:.2} seen={}",
                env.step_index(),
                pe.x,
                pe.y,
                cen.x,
                cen.y,
                dmin,
                out.terms.formation,
                out.terms.navigation,
                out.terms.completion,
                out.terms.enemy,
                out.terms.collision,
                (0..p.len()).filter(|&i| env.sees_pursuer(i)).count()
            );
        }
    }
    println!("{:?}", env.info());
}
