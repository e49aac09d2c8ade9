//! Config layering, validation and the shipped files.

use std::collections::BTreeSet;
use std::io::Write as _;
use std::path::{Path, PathBuf};

use rally::config::{
    self, Config, ConfigError, DEFAULT_TOML, Layers, Sugar, resolve, resolve_traced, scenario_names,
};
use rally::env::SwarmEnv;
use rally::world::{PursuerKind, obstacle_count};

/// A temp file holding `text` (kept alive by the returned handle).
fn temp_toml(text: &str) -> tempfile::NamedTempFile {
    let mut f = tempfile::Builder::new().suffix(".toml").tempfile().unwrap();
    f.write_all(text.as_bytes()).unwrap();
    f
}

fn sets(args: &[&str]) -> Layers {
    Layers { sets: args.iter().map(|s| s.to_string()).collect(), ..Layers::default() }
}

fn sugar(flag: &str, key: &str, value: toml::Value) -> Sugar {
    Sugar { flag: flag.into(), key: key.into(), value }
}

/// Resolves and returns the one-line error text, asserting it is one line.
fn err(layers: &Layers) -> String {
    let e = resolve(layers).expect_err("expected a config error");
    let s = e.to_string();
    assert!(!s.contains('\n'), "error is not one line: {s:?}");
    assert!(s.starts_with("config error: "), "{s}");
    s
}

/// All dotted key paths of a TOML table (tables recurse, everything else is a leaf).
fn key_paths(t: &toml::Table, prefix: &str, out: &mut BTreeSet<String>) {
    for (k, v) in t {
        let p = if prefix.is_empty() { k.clone() } else { format!("{prefix}.{k}") };
        out.insert(p.clone());
        if let toml::Value::Table(sub) = v {
            key_paths(sub, &p, out);
        }
    }
}

#[test]
fn default_toml_equals_config_default() {
    let parsed: Config = toml::from_str(DEFAULT_TOML).unwrap();
    assert_eq!(parsed, Config::default());
    let on_disk =
        std::fs::read_to_string(Path::new(env!("CARGO_MANIFEST_DIR")).join("configs/default.toml")).unwrap();
    assert_eq!(on_disk, DEFAULT_TOML);
}

#[test]
fn default_toml_spells_out_every_key() {
    let file: toml::Table = DEFAULT_TOML.parse().unwrap();
    let toml::Value::Table(defaults) = toml::Value::try_from(Config::default()).unwrap() else {
        panic!("not a table")
    };
    let (mut in_file, mut in_struct) = (BTreeSet::new(), BTreeSet::new());
    key_paths(&file, "", &mut in_file);
    key_paths(&defaults, "", &mut in_struct);
    let missing: Vec<_> = in_struct.difference(&in_file).collect();
    let extra: Vec<_> = in_file.difference(&in_struct).collect();
    assert!(
        missing.is_empty() && extra.is_empty(),
        "missing from default.toml: {missing:?}; extra: {extra:?}"
    );
}

#[test]
fn no_layers_resolve_to_the_defaults_all_from_default() {
    let r = resolve_traced(&Layers::default()).unwrap();
    assert_eq!(r.config, Config::default());
    assert!(r.provenance.values().all(|l| l == "default"));
    assert_eq!(r.provenance.get("uav.count").map(String::as_str), Some("default"));
    assert_eq!(r.provenance.get("targets.xs").map(String::as_str), Some("default"));
    assert!(Config::default().validate().is_ok());
}

#[test]
fn layers_apply_in_order_scenario_file_set_sugar() {
    let a = temp_toml("[targets]\nxs = [-5.0, 5.0]\n[uav]\ncount = 9\nradius = 0.12\n");
    let b = temp_toml("[uav]\ncount = 10\n");
    let mut layers = Layers { scenario: Some("grid2x4".into()), ..Layers::default() };
    let c = resolve(&layers).unwrap();
    assert_eq!(c.targets.xs, vec![-7.5, -2.5, 2.5, 7.5]);
    assert_eq!(c.targets.ys, vec![-4.0, 4.0]);

    // A file overrides the scenario key-wise (ys stays the scenario's); a later file wins over an earlier one.
    layers.files = vec![a.path().to_path_buf(), b.path().to_path_buf()];
    let r = resolve_traced(&layers).unwrap();
    assert_eq!(r.config.targets.xs, vec![-5.0, 5.0]);
    assert_eq!(r.config.targets.ys, vec![-4.0, 4.0]);
    assert_eq!(r.config.uav.count, 10);
    assert_eq!(r.config.uav.radius, 0.12);
    assert_eq!(r.provenance["targets.ys"], "scenario grid2x4");
    assert_eq!(r.provenance["targets.xs"], a.path().display().to_string());
    assert_eq!(r.provenance["uav.count"], b.path().display().to_string());
    assert_eq!(r.provenance["uav.max_speed"], "default");

    // --set overrides files, later --set wins.
    layers.sets = vec!["uav.count=7".into(), "uav.count=6".into()];
    let r = resolve_traced(&layers).unwrap();
    assert_eq!(r.config.uav.count, 6);
    assert_eq!(r.provenance["uav.count"], "--set uav.count=6");

    // Sugar overrides everything.
    layers.sugar = vec![sugar("--agents", "uav.count", toml::Value::Integer(11))];
    let r = resolve_traced(&layers).unwrap();
    assert_eq!(r.config.uav.count, 11);
    assert_eq!(r.provenance["uav.count"], "--agents");
    assert_eq!(r.config.uav.radius, 0.12);
}

#[test]
fn unknown_key_in_a_file_names_file_line_and_key() {
    let f = temp_toml("# a comment\n[uav]\ncout = 3\n");
    let path = f.path().display().to_string();
    let s = err(&Layers { files: vec![f.path().into()], ..Layers::default() });
    assert!(s.contains(&format!("{path}:3:")), "{s}");
    assert!(s.contains("unknown key `uav.cout`"), "{s}");
    assert!(s.contains("count") && s.contains("radius"), "should list the expected keys: {s}");

    // Dotted keys in a nested section and unknown sections are named in full too.
    let f = temp_toml("seed = 1\n\n[reward]\nweights.formatoin = 1.0\n");
    let s = err(&Layers { files: vec![f.path().into()], ..Layers::default() });
    assert!(s.contains(":4:") && s.contains("`reward.weights.formatoin`"), "{s}");
    let f = temp_toml("[uavs]\ncount = 3\n");
    let s = err(&Layers { files: vec![f.path().into()], ..Layers::default() });
    assert!(s.contains(":1:") && s.contains("`uavs`"), "{s}");
}

#[test]
fn wrong_type_in_a_file_names_file_line_and_key() {
    let f = temp_toml("[uav]\nradius = 0.1\ncount = \"abc\"\n");
    let path = f.path().display().to_string();
    let s = err(&Layers { files: vec![f.path().into()], ..Layers::default() });
    assert!(s.contains(&format!("{path}:3:")), "{s}");
    assert!(s.contains("`uav.count`") && s.contains("abc"), "{s}");

    let f = temp_toml("[pursuer]\nkind = \"fast\"\n");
    let s = err(&Layers { files: vec![f.path().into()], ..Layers::default() });
    assert!(s.contains(":2:") && s.contains("`pursuer.kind`") && s.contains("greedy"), "{s}");
}

#[test]
fn a_toml_syntax_error_names_file_and_line() {
    let f = temp_toml("seed = 1\n[uav\ncount = 3\n");
    let s = err(&Layers { files: vec![f.path().into()], ..Layers::default() });
    assert!(s.contains(&format!("{}:2:", f.path().display())) && s.contains("invalid TOML"), "{s}");
}

#[test]
fn a_bad_layer_is_blamed_even_when_a_later_layer_would_fix_it() {
    let f = temp_toml("[uav]\ncount = -1\n");
    let layers =
        Layers { files: vec![f.path().into()], sets: vec!["uav.count=8".into()], ..Layers::default() };
    let s = err(&layers);
    assert!(s.contains(&f.path().display().to_string()) && s.contains("`uav.count`"), "{s}");
}

#[test]
fn unreadable_file_says_cannot_read() {
    let s = err(&Layers { files: vec![PathBuf::from("configs/nope.toml")], ..Layers::default() });
    assert!(s.starts_with("config error: cannot read configs/nope.toml: "), "{s}");
    assert!(s.contains("os error 2"), "{s}");
}

#[test]
fn set_values_parse_as_toml_with_bare_string_fallback() {
    let c = resolve(&sets(&[
        "uav.count=11",
        "obstacles.density=0.05",
        "pursuer.kind=none",
        "policy.kind=\"rules\"",
        "targets.xs=[-5, 5]",
        "reward.weights.enemy = 50",
        "seed=7",
    ]))
    .unwrap();
    assert_eq!(c.uav.count, 11);
    assert_eq!(c.obstacles.density, 0.05);
    assert_eq!(c.pursuer.kind, PursuerKind::None);
    assert_eq!(c.targets.xs, vec![-5.0, 5.0]);
    assert_eq!(c.reward.weights.enemy, 50.0);
    assert_eq!(c.seed, 7);
    // Everything else stays at its default.
    assert_eq!(c.reward.weights.collision, 100.0);
    assert_eq!(c.targets.ys, Config::default().targets.ys);

    let (key, value) = config::parse_set("a.b=true").unwrap();
    assert_eq!((key, value), (vec!["a".to_string(), "b".to_string()], toml::Value::Boolean(true)));
    let (key, value) = config::parse_set(" pursuer.kind = none ").unwrap();
    assert_eq!(
        (key, value),
        (vec!["pursuer".to_string(), "kind".to_string()], toml::Value::String("none".into()))
    );
    let (_, value) = config::parse_set("policy.note=a=b").unwrap();
    assert_eq!(value, toml::Value::String("a=b".into()));
}

#[test]
fn malformed_set_arguments_are_errors_naming_the_argument() {
    let s = err(&sets(&["uav.count"]));
    assert!(s.contains("--set uav.count") && s.contains("key.path=value"), "{s}");
    let s = err(&sets(&["=3"]));
    assert!(s.contains("--set =3") && s.contains("empty key"), "{s}");
    let s = err(&sets(&["uav..count=3"]));
    assert!(s.contains("empty segment"), "{s}");
    let s = err(&sets(&["uav.count=abc"]));
    assert!(s.contains("--set uav.count=abc") && s.contains("`uav.count`"), "{s}");
    let s = err(&sets(&["uav.cout=3"]));
    assert!(s.contains("--set uav.cout=3") && s.contains("unknown key `uav.cout`"), "{s}");
    let s = err(&sets(&["uav=3"]));
    assert!(s.contains("--set uav=3") && s.contains("`uav`"), "{s}");
}

#[test]
fn out_of_range_values_name_key_range_and_layer() {
    let s = err(&Layers {
        sugar: vec![sugar("--agents", "uav.count", toml::Value::Integer(0))],
        ..Layers::default()
    });
    assert_eq!(s, "config error: uav.count = 0 (from --agents) must be in [1, 4096]");

    let s = err(&sets(&["obstacles.density=0.5"]));
    assert!(
        s.contains("obstacles.density = 0.5 (from --set obstacles.density=0.5)") && s.contains("[0, 0.2]"),
        "{s}"
    );

    let f = temp_toml("[dynamics.point_mass]\ndamping = 1.0\n");
    let s = err(&Layers { files: vec![f.path().into()], ..Layers::default() });
    assert!(s.contains("dynamics.point_mass.damping = 1") && s.contains("[0, 1)"), "{s}");
    assert!(s.contains(&format!("(from {})", f.path().display())), "{s}");

    let s = err(&sets(&["targets.active=10"]));
    assert!(s.contains("targets.active = 10") && s.contains("[1, 9]"), "{s}");
    let s = err(&sets(&["targets.min_members=9"]));
    assert!(s.contains("targets.min_members = 9") && s.contains("[1, 8]"), "{s}");
    let s = err(&sets(&["targets.xs=[-8, 10]"]));
    assert!(s.contains("targets.xs") && s.contains("(-10, 10)"), "{s}");
    let s = err(&sets(&["targets.ys=[]"]));
    assert!(s.contains("targets.ys") && s.contains("non-empty"), "{s}");
    let s = err(&sets(&["episode.dt=0"]));
    assert!(s.contains("episode.dt = 0") && s.contains("> 0"), "{s}");
    let s = err(&sets(&["reward.weights.enemy=-1"]));
    assert!(s.contains("reward.weights.enemy = -1") && s.contains(">= 0"), "{s}");
    let s = err(&sets(&["uav.spawn_half_width=9.95"]));
    assert!(s.contains("uav.spawn_half_width") && s.contains("9.9"), "{s}");
    let s = err(&sets(&["policy.roles=5"]));
    assert!(s.contains("policy.roles = 5") && s.contains("[1, 4]"), "{s}");
    let s = err(&sets(&["pursuer.max_speed=nan"]));
    assert!(s.contains("pursuer.max_speed = NaN") && s.contains("finite"), "{s}");
    let s = err(&sets(&["eval.episodes=0"]));
    assert!(s.contains("eval.episodes = 0") && s.contains("[1, "), "{s}");

    // validate() alone has no layer to name.
    let mut c = Config::default();
    c.uav.count = 0;
    let e = c.validate().unwrap_err();
    assert!(matches!(&e, ConfigError::Invalid { key, from: None, .. } if key == "uav.count"));
    assert_eq!(e.to_string(), "config error: uav.count = 0 must be in [1, 4096]");
}

#[test]
fn unknown_scenario_lists_the_known_names() {
    let s = err(&Layers { scenario: Some("gird2x4".into()), ..Layers::default() });
    assert!(s.contains("unknown scenario `gird2x4`"), "{s}");
    for name in scenario_names() {
        assert!(s.contains(name), "{name} missing from {s}");
    }
}

#[test]
fn a_scenario_can_be_a_path() {
    let f = temp_toml("[uav]\ncount = 5\n");
    let r = resolve_traced(&Layers { scenario: Some(f.path().display().to_string()), ..Layers::default() })
        .unwrap();
    assert_eq!(r.config.uav.count, 5);
    assert_eq!(r.provenance["uav.count"], format!("scenario {}", f.path().display()));
    let s = err(&Layers { scenario: Some("nope/missing.toml".into()), ..Layers::default() });
    assert!(s.contains("cannot read nope/missing.toml"), "{s}");
}

#[test]
fn scenario_names_match_the_shipped_files() {
    let dir = Path::new(env!("CARGO_MANIFEST_DIR")).join("configs/scenarios");
    let mut on_disk: Vec<String> = std::fs::read_dir(dir)
        .unwrap()
        .filter_map(|e| e.unwrap().file_name().to_str()?.strip_suffix(".toml").map(str::to_string))
        .collect();
    on_disk.sort();
    let names = scenario_names();
    assert_eq!(names, on_disk);
    assert!(names.windows(2).all(|w| w[0] < w[1]), "not sorted: {names:?}");
    for name in names {
        let text = config::scenario_text(name).unwrap();
        assert!(text.starts_with("# "), "{name} needs a one-line comment header");
    }
}

/// Resolves built-in scenario `name` and builds its world; obstacle placement must find room.
fn scenario(name: &str) -> Config {
    let cfg = resolve(&Layers { scenario: Some(name.into()), ..Layers::default() }).unwrap();
    for seed in 0..3 {
        let env = SwarmEnv::new(cfg.env(), seed);
        assert_eq!(env.world().obstacles().len(), obstacle_count(&cfg.env().world), "{name}, seed {seed}");
    }
    cfg
}

#[test]
fn scenario_grid2x4_builds() {
    let c = scenario("grid2x4");
    assert_eq!((c.targets.xs, c.targets.ys), (vec![-7.5, -2.5, 2.5, 7.5], vec![-4.0, 4.0]));
}

#[test]
fn scenario_grid4x2_builds() {
    let c = scenario("grid4x2");
    assert_eq!((c.targets.xs, c.targets.ys), (vec![-4.0, 4.0], vec![-7.5, -2.5, 2.5, 7.5]));
}

#[test]
fn scenario_grid3x3_is_the_default() {
    assert_eq!(scenario("grid3x3"), Config::default());
}

#[test]
fn scenario_no_pursuer_builds() {
    assert_eq!(scenario("no-pursuer").pursuer.kind, PursuerKind::None);
}

#[test]
fn scenario_dense_builds() {
    let c = scenario("dense");
    assert_eq!(c.obstacles.density, 0.05);
    assert_eq!(obstacle_count(&c.env().world), 20);
}

#[test]
fn to_toml_string_round_trips() {
    let d = Config::default();
    assert_eq!(toml::from_str::<Config>(&d.to_toml_string()).unwrap(), d);
    let c = resolve(&Layers {
        scenario: Some("grid2x4".into()),
        sets: vec!["pursuer.kind=none".into(), "uav.radius=0.123456789".into(), "seed=42".into()],
        ..Layers::default()
    })
    .unwrap();
    let text = c.to_toml_string();
    assert_eq!(toml::from_str::<Config>(&text).unwrap(), c);
    // The resolved text is itself a valid single layer.
    let f = temp_toml(&text);
    assert_eq!(resolve(&Layers { files: vec![f.path().into()], ..Layers::default() }).unwrap(), c);
}

#[test]
fn hash_is_stable_and_follows_values() {
    let a = Config::default();
    let h = a.hash();
    assert_eq!(h.len(), 16);
    assert!(h.chars().all(|c| c.is_ascii_hexdigit() && !c.is_ascii_uppercase()), "{h}");
    assert_eq!(a.clone().hash(), h);
    assert_eq!(resolve(&Layers::default()).unwrap().hash(), h);
    assert_eq!(resolve(&Layers { scenario: Some("grid3x3".into()), ..Layers::default() }).unwrap().hash(), h);
    let mut b = a.clone();
    b.uav.count = 9;
    assert_ne!(b.hash(), h);
    let mut c = a.clone();
    c.reward.weights.enemy = 100.000001;
    assert_ne!(c.hash(), h);
}

/// Every shipped scenario leaves room for its largest formation at every grid point: the ring of
/// `control.max_group` slots keeps a UAV's surface more than the 0.5 m alert distance of the
/// collision term from every wall (4x2 once put slots 0.2 m from one).
#[test]
fn every_scenario_fits_the_largest_formation_inside_the_walls() {
    let mut names = vec![None];
    names.extend(scenario_names().into_iter().map(Some));
    for name in names {
        let c = resolve(&Layers { scenario: name.map(|s| s.to_string()), ..Layers::default() }).unwrap();
        let ring = rally::control::ring_radius(&c.control, c.control.max_group);
        let h = c.arena.half_width;
        for &v in c.targets.xs.iter().chain(&c.targets.ys) {
            let gap = h - (v.abs() + ring + c.uav.radius);
            assert!(
                gap > 0.5,
                "{name:?}: a slot around {v} m is {gap:.2} m from the wall (ring {ring:.2} m)"
            );
        }
    }
}

/// issue 37: the scenes that cannot be laid out are refused before any work, naming their keys
/// (they used to abort on an allocation, panic on an empty range or spawn forever).
#[test]
fn a_scene_that_cannot_be_laid_out_is_refused_naming_its_keys() {
    // arena.half_width = 1e9 asked for 1.2e17 obstacles.
    let e = err(&sets(&["arena.half_width=1e9"]));
    assert!(e.contains("arena.half_width") && e.contains("<= 1000 m"), "{e}");
    // At the largest arena the default density asks for 120,000: over the bound, naming both.
    let e = err(&sets(&["arena.half_width=1000.0"]));
    assert!(e.contains("obstacles.density") && e.contains("120000") && e.contains("arena.half_width"), "{e}");
    // The pursuer must fit inside the walls (its spawn range was empty).
    let e = err(&sets(&["pursuer.radius=9.96"]));
    assert!(e.contains("pursuer.radius") && e.contains("< 9.95"), "{e}");
    assert!(resolve(&sets(&["pursuer.radius=9.9"])).is_ok());
    // The swarm must fit at its spawn spacing: pitch 2 x 0.1 + 3 = 3.2 m, 7 x 7 points.
    assert!(resolve(&sets(&["uav.spawn_gap=3.0", "uav.count=49"])).is_ok());
    let e = err(&sets(&["uav.spawn_gap=3.0", "uav.count=50"]));
    assert!(e.contains("uav.count") && e.contains("at most 49") && e.contains("uav.spawn_gap"), "{e}");
    let e = err(&sets(&["uav.spawn_gap=1e9"]));
    assert!(e.contains("uav.count") && e.contains("at most 1"), "{e}");
    // The lattice fallback spawns what the check lets through.
    let r = resolve(&sets(&["uav.spawn_gap=3.0", "uav.count=49"])).unwrap();
    let env = SwarmEnv::new(r.env(), 7);
    assert_eq!(env.world().num_uavs(), 49);
}
