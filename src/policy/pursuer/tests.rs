//! Unit tests of the PPO pursuer: plain forward = candle forward, checkpoint round trips and
//! the errors of checkpoints that do not fit.

use super::*;
use crate::math::vec2;
use crate::nn::{matrix, scalar};
use crate::world::PursuerConfig;

fn net(seed: u64, hidden: Vec<usize>) -> PursuerNet {
    let cfg = PursuerNetConfig { hidden, ..PursuerNetConfig::default() };
    PursuerNet::new(&cfg, substream(seed, Stream::Learn, 0)).unwrap()
}

fn config_text(cfg: &PursuerNetConfig) -> String {
    #[derive(serde::Serialize)]
    struct Ppo<'a> {
        net: &'a PursuerNetConfig,
    }
    #[derive(serde::Serialize)]
    struct Root<'a> {
        ppo: Ppo<'a>,
    }
    toml::to_string(&Root { ppo: Ppo { net: cfg } }).unwrap()
}

fn save(net: &PursuerNet, dir: &Path) -> PathBuf {
    let path = dir.join("p.safetensors");
    net.save(&path).unwrap();
    std::fs::write(checkpoint_config_path(&path), config_text(net.config())).unwrap();
    path
}

fn obs(d: usize, k: usize) -> Vec<f32> {
    (0..d).map(|i| ((i * 7 + k * 3) % 11) as f32 / 11.0 - 0.5).collect()
}

fn views_actions(p: &mut PpoPursuer) -> Vec<[f32; 2]> {
    let cfg = PursuerConfig::default();
    let uavs = [vec2(1.0, 2.0), vec2(1.5, 2.0), vec2(1.0, 2.5), vec2(-4.0, 0.0)];
    (0..5)
        .map(|k| {
            let view = PursuerView {
                position: vec2(-3.0 + k as f64, 1.0),
                velocity: vec2(0.2, -0.1),
                uav_positions: &uavs,
                uav_velocities: &[Vec2::zeros(); 4],
                obstacles: &[],
                half_width: 10.0,
                config: &cfg,
            };
            p.mean_action(&view)
        })
        .collect()
}

#[test]
fn plain_forward_matches_candle_forward() {
    let n = net(3, vec![64, 64]);
    let d = n.config().obs_dim();
    let dense = n.dense().unwrap();
    let mut scratch = Default::default();
    for k in 0..4 {
        let x = obs(d, k);
        let t = matrix(&x, 1, d).unwrap();
        let mean = n.mean(&t).unwrap().flatten_all().unwrap().to_vec1::<f32>().unwrap();
        let value = scalar(&n.value(&t).unwrap()).unwrap() as f32;
        let m = dense.mean(&x, &mut scratch);
        assert!((m[0] - mean[0]).abs() < 1e-6 && (m[1] - mean[1]).abs() < 1e-6, "{m:?} vs {mean:?}");
        assert!((dense.value(&x, &mut scratch) - value).abs() < 1e-5);
    }
}

#[test]
fn save_then_load_gives_identical_actions() {
    let dir = tempfile::tempdir().unwrap();
    let trained = net(5, vec![16, 16]);
    let path = save(&trained, dir.path());
    let mut a = PursuerCheckpoint::from_net(&trained).unwrap().pursuer();
    let mut b = PursuerCheckpoint::load(path.to_str().unwrap()).unwrap().pursuer();
    let (xa, xb) = (views_actions(&mut a), views_actions(&mut b));
    assert_eq!(xa, xb);
    // A different network acts differently, so the equality above is not vacuous.
    let mut c = PursuerCheckpoint::from_net(&net(6, vec![16, 16])).unwrap().pursuer();
    assert_ne!(views_actions(&mut c), xa);
}

#[test]
fn a_checkpoint_of_another_shape_names_the_tensor() {
    let dir = tempfile::tempdir().unwrap();
    let path = save(&net(1, vec![16, 16]), dir.path());
    // The config beside it now claims another width.
    std::fs::write(checkpoint_config_path(&path), config_text(&PursuerNetConfig::default())).unwrap();
    let err = PursuerCheckpoint::load(path.to_str().unwrap()).unwrap_err().to_string();
    assert!(
        err.contains("p.safetensors")
            && err.contains("`actor.0.bias` has shape [16], the network expects [64]"),
        "{err}"
    );
}

#[test]
fn corrupted_or_incomplete_checkpoints_fail_clearly() {
    let dir = tempfile::tempdir().unwrap();
    let path = save(&net(1, vec![16]), dir.path());
    let mut bytes = std::fs::read(&path).unwrap();
    bytes.truncate(bytes.len() / 2);
    std::fs::write(&path, &bytes).unwrap();
    let err = PursuerCheckpoint::load(path.to_str().unwrap()).unwrap_err().to_string();
    assert!(err.contains("is not a valid safetensors file"), "{err}");

    std::fs::remove_file(checkpoint_config_path(&path)).unwrap();
    let err = PursuerCheckpoint::load(path.to_str().unwrap()).unwrap_err().to_string();
    assert!(err.contains("cannot read its config") && err.contains("p.toml"), "{err}");

    let err = PursuerCheckpoint::load("/nonexistent/x.safetensors").unwrap_err().to_string();
    assert!(err.contains("/nonexistent/x.safetensors"), "{err}");
}

#[test]
fn the_builtin_checkpoint_loads_and_acts() {
    let mut p = PursuerCheckpoint::load("builtin").unwrap().pursuer();
    let acts = views_actions(&mut p);
    assert!(acts.iter().all(|a| a.iter().all(|x| x.is_finite())));
}

#[test]
fn the_shipped_pursuer_carries_the_header_its_run_config_implies() {
    let text = super::BUILTIN_CONFIG;
    let header = text.split("\n[checkpoint.net]").nth(1).expect("a [checkpoint.net] header");
    let run_part = text.replace(&format!("\n[checkpoint.net]{header}"), "");
    let path = std::path::Path::new("pursuer.toml");
    assert_eq!(super::net_config_of(text, path).unwrap(), super::net_config_of(&run_part, path).unwrap());
    assert_ne!(run_part, text);
}
