//! Scratch: run one default episode and print its result.
use rally::config::Config;
use rally::policy::make_policy;
use rally::runner::{make_pursuer, run_episode};

fn main() {
    let mut cfg = Config::default();
    if let Some(n) = std::env::args().nth(1) {
        cfg.uav.count = n.parse().unwrap();
    }
    for seed in 0..4 {
        let t = std::time::Instant::now();
        let mut pol = make_policy(&cfg.policy);
        let mut pur = make_pursuer(cfg.pursuer.kind);
        let r = run_episode(&cfg.env(), pol.as_mut(), pur.as_mut(), seed, &mut ());
        println!("{:?} {:.1} ms", r, t.elapsed().as_secs_f64() * 1e3);
    }
}
