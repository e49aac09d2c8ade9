//! Scratch: run a few default episodes and print mean metrics (developer tuning aid).
use rally::config::Config;
use rally::policy::make_policy;
use rally::runner::{make_pursuer, run_episode};

fn main() {
    let mut cfg = Config::default();
    let args: Vec<String> = std::env::args().skip(1).collect();
    for a in &args {
        let (k, v) = a.split_once('=').unwrap();
        let v: f64 = v.parse().unwrap();
        match k {
            "n" => cfg.uav.count = v as usize,
            "sep" => cfg.control.separation_range = v,
            "sepg" => cfg.control.separation_gain = v,
            "obs" => cfg.control.obstacle_range = v,
            "obsg" => cfg.control.obstacle_gain = v,
            "kp" => cfg.control.kp = v,
            "kd" => cfg.control.kd = v,
            "pg" => cfg.control.pursuer_gain = v,
            "thr" => cfg.policy.rules.threat_weight = v,
            "r" => cfg.control.formation_radius = v,
            "range" => cfg.safety.range = v,
            "rows" => cfg.safety.max_rows = v as usize,
            "safety" => cfg.safety.enabled = v > 0.0,
            "k" => {
                cfg.safety.k0 = v * v;
                cfg.safety.k1 = 2.0 * v;
            }
            _ => panic!("{k}"),
        }
    }
    let t = std::time::Instant::now();
    let n = 8;
    let mut sum = [0.0f64; 9];
    for seed in 0..n {
        let mut pol = make_policy(&cfg.policy);
        let mut pur = make_pursuer(cfg.pursuer.kind);
        let r = run_episode(&cfg.env(), pol.as_mut(), pur.as_mut(), seed, &mut ());
        let v = [
            r.reward,
            r.terms.formation,
            r.terms.navigation,
            r.terms.completion,
            r.terms.enemy,
            r.terms.collision,
            r.info.targets_completed as f64,
            r.info.collisions as f64,
            r.info.threat_time,
        ];
        if seed == 0 {
            println!("{:?}", r.info.safety);
        }
        for k in 0..9 {
            sum[k] += v[k] / n as f64;
        }
    }
    println!(
        "R {:.0} F {:.0} N {:.0} C {:.0} E {:.0} K {:.0} done {:.2} coll {:.1} threat {:.0}   ({:.2} s)",
        sum[0],
        sum[1],
        sum[2],
        sum[3],
        sum[4],
        sum[5],
        sum[6],
        sum[7],
        sum[8],
        t.elapsed().as_secs_f64()
    );
}
