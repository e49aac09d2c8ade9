//! Episode logs: written by a real evaluation, read back (counts per topic, schema names, JSON
//! messages against the schemas the file carries, scenes as Foxglove scene updates), the totals
//! re-checked, damaged files read without panicking, the drawings, the live view, and the CLI.

use std::collections::BTreeMap;
use std::fs;
use std::net::TcpStream;
use std::path::{Path, PathBuf};
use std::process::Stdio;
use std::sync::Arc;
use std::time::{Duration, Instant};

use rally::config::Config;
use rally::decision::{Role, Source};

use rally::record::{
    EpisodeLog, FrameOptions, LiveServer, ReadError, Recorder, Replay, StateMessage, Topic, check,
    decode_scene, plot_rewards, read_messages, render_frames, render_gif, role_rgb, sim_nanos,
};
use rally::runner::{
    EvalOptions, EvalReport, RecordOptions, RecordingObserver, episode_meta, evaluate_with, run_episode,
};

use crate::support::{command, rally, text};

/// A small evaluation: `episodes` episodes of `steps` steps, a decision every 25 steps.
fn config(episodes: usize, steps: usize, scene_every: usize) -> Config {
    let mut cfg = Config { seed: 5, ..Config::default() };
    cfg.episode.steps = steps;
    cfg.episode.decision_interval = 25;
    cfg.eval.episodes = episodes;
    cfg.eval.jobs = 2;
    cfg.record.scene_every = scene_every;
    cfg
}

/// Runs `cfg` recording into `dir`.
fn record(cfg: &Config, dir: &Path) -> EvalReport {
    let rec = RecordOptions {
        dir: Some(dir.to_path_buf()),
        config: cfg.record.clone(),
        ..RecordOptions::default()
    };
    evaluate_with(cfg, &EvalOptions { quiet: true }, &rec).expect("a recorded evaluation runs")
}

/// Scene updates an episode of `steps` steps logs: steps 0, k, 2k, ... and the last one.
fn expected_scenes(steps: usize, every: usize) -> usize {
    (0..=steps).filter(|s| s % every == 0 || *s == steps).count()
}

#[test]
fn an_episode_log_reads_back_with_its_topics_counts_and_schema_names() {
    let dir = tempfile::tempdir().unwrap();
    let cfg = config(2, 110, 4);
    let report = record(&cfg, dir.path());
    assert_eq!(report.logs.len(), 2);
    let names: Vec<String> =
        report.logs.iter().map(|p| p.file_name().unwrap().to_string_lossy().into()).collect();
    assert_eq!(names, vec!["episode-0000-seed-5.mcap", "episode-0001-seed-6.mcap"]);
    let leftovers: Vec<_> = fs::read_dir(dir.path())
        .unwrap()
        .filter_map(|e| e.ok())
        .filter(|e| e.path().extension().is_some_and(|x| x == "partial"))
        .collect();
    assert!(leftovers.is_empty(), "no .partial file is left behind");

    let raw = read_messages(&report.logs[0], &fs::read(&report.logs[0]).unwrap()).unwrap();
    assert!(raw.stop.is_none(), "a finished log reads to its end: {:?}", raw.stop);
    assert!(raw.library.as_deref().is_some_and(|l| l.starts_with("rally ")));
    let rounds = 110usize.div_ceil(25);
    let want = [
        ("/episode", 2, "rally.Episode", "jsonschema", "json"),
        ("/scene", expected_scenes(110, 4), "foxglove.SceneUpdate", "protobuf", "protobuf"),
        ("/state", 110, "rally.State", "jsonschema", "json"),
        ("/decision", 8 * rounds, "rally.Decision", "jsonschema", "json"),
    ];
    assert_eq!(raw.channels.len(), want.len());
    for (topic, n, schema, schema_encoding, encoding) in want {
        let c = &raw.channels[topic];
        assert_eq!((c.messages, c.schema_name.as_str()), (n, schema), "{topic}");
        assert_eq!(
            (c.schema_encoding.as_str(), c.message_encoding.as_str()),
            (schema_encoding, encoding),
            "{topic}"
        );
    }
    // Log times are simulated time: /state k at k dt, in order.
    let times: Vec<u64> = raw.messages.iter().filter(|m| m.topic == "/state").map(|m| m.log_time).collect();
    let expected: Vec<u64> = (1..=110).map(|k| sim_nanos(k, cfg.episode.dt)).collect();
    assert_eq!(times, expected);
}

#[test]
fn json_messages_validate_against_the_schema_the_file_carries() {
    let dir = tempfile::tempdir().unwrap();
    let report = record(&config(1, 60, 10), dir.path());
    let raw = read_messages(&report.logs[0], &fs::read(&report.logs[0]).unwrap()).unwrap();
    let mut validated = 0;
    for topic in ["/state", "/decision", "/episode"] {
        let c = &raw.channels[topic];
        let schema: serde_json::Value = serde_json::from_slice(&c.schema_data).unwrap();
        let validator = jsonschema::validator_for(&schema).expect("the schema compiles");
        for m in raw.messages.iter().filter(|m| m.topic == topic) {
            let msg: serde_json::Value = serde_json::from_slice(&m.data).unwrap();
            let errors: Vec<String> = validator.iter_errors(&msg).map(|e| e.to_string()).collect();
            assert!(errors.is_empty(), "{topic}: {errors:?}\n{msg}");
            validated += 1;
        }
        // The validator is not a rubber stamp: a message with a field removed fails.
        let first = raw.messages.iter().find(|m| m.topic == topic).unwrap();
        let mut broken: serde_json::Value = serde_json::from_slice(&first.data).unwrap();
        broken.as_object_mut().unwrap().remove("seed");
        broken.as_object_mut().unwrap().remove("step");
        assert!(!validator.is_valid(&broken), "{topic} accepts a message without its required keys");
    }
    assert_eq!(validated, 2 + 60 + 8 * 3);
}

#[test]
fn scene_updates_decode_as_foxglove_scenes_with_roles_goals_and_obstacles() {
    let dir = tempfile::tempdir().unwrap();
    let cfg = config(1, 50, 25);
    let report = record(&cfg, dir.path());
    let raw = read_messages(&report.logs[0], &fs::read(&report.logs[0]).unwrap()).unwrap();
    let log = EpisodeLog::read(&report.logs[0]).unwrap();
    let scenes: Vec<_> = raw.messages.iter().filter(|m| m.topic == "/scene").collect();
    assert_eq!(scenes.len(), 3, "steps 0, 25 and 50");
    for m in &scenes {
        let update = decode_scene(&m.data).expect("a SceneUpdate");
        let by_id: BTreeMap<&str, _> = update.entities.iter().map(|e| (e.id.as_str(), e)).collect();
        assert!(update.entities.iter().all(|e| e.frame_id == "world"));
        assert_eq!(by_id["obstacles"].cylinders.len(), log.start.obstacles.len());
        assert_eq!(by_id["arena"].texts.len(), log.start.goal_points.len());
        assert!(by_id.contains_key("pursuer") && by_id.contains_key("target/0"));
        let step = (m.log_time as f64 / 1e9 / cfg.episode.dt).round() as usize;
        // The roles and goals of the round taken at this step (scenes of a decision step come
        // after the decisions).
        for i in 0..8 {
            let uav = by_id[format!("uav/{i}").as_str()];
            assert_eq!(uav.timestamp.unwrap().total_nanos(), m.log_time);
            let d = log.decisions.iter().rfind(|d| d.agent == i && d.step <= step).unwrap();
            let c = uav.spheres[0].color.unwrap();
            let rgb = [c.r, c.g, c.b].map(|v| (v * 255.0).round() as u8);
            assert_eq!(rgb, role_rgb(Some(d.role)), "uav {i} at step {step}");
            let label = &uav.texts[0].text;
            assert!(label.ends_with(&format!("g{}", d.goal)) && label.contains(d.role.name()), "{label}");
            let p = match step {
                0 => log.start.initial_agents[i].position(),
                s => log.states[s - 1].agents[i].position(),
            };
            let q = uav.spheres[0].pose.unwrap().position.unwrap();
            assert!((q.x - p.x).abs() < 1e-4 && (q.y - p.y).abs() < 1e-4, "sphere at the logged position");
        }
    }
}

#[test]
fn recomputed_totals_equal_the_recorded_ones_and_the_runner_s() {
    let dir = tempfile::tempdir().unwrap();
    let report = record(&config(3, 200, 50), dir.path());
    for (path, result) in report.logs.iter().zip(&report.episodes) {
        let log = EpisodeLog::read(path).unwrap();
        assert!(log.is_complete() && log.stop.is_none());
        let c = check(&log);
        assert!(c.ok(), "{:?} {:?}", c.mismatches, c.step_mismatches);
        assert_eq!(c.compared, 14);
        // Independent of the log's own totals: the runner's result, bit for bit.
        assert_eq!(c.recomputed.reward.to_bits(), result.reward.to_bits());
        assert_eq!(c.recomputed.terms, result.terms);
        assert_eq!(c.recomputed.coverage_steps, result.info.coverage_steps);
        assert_eq!(c.recomputed.collisions, result.info.collisions);
        assert_eq!(c.recomputed.decisions, result.decisions);
        assert_eq!(c.recomputed.goal_changes, result.goal_changes);
        assert_eq!(log.end.as_ref().unwrap().reward.to_bits(), result.reward.to_bits());
    }
}

#[test]
fn a_tampered_log_fails_the_check_naming_what_differs() {
    let dir = tempfile::tempdir().unwrap();
    let report = record(&config(1, 80, 40), dir.path());
    let mut log = EpisodeLog::read(&report.logs[0]).unwrap();
    log.states[10].reward.enemy += 1e-9;
    let c = check(&log);
    assert!(c.step_mismatches.iter().any(|m| m.what == "step 11 R"), "{:?}", c.step_mismatches);
    assert!(c.mismatches.iter().any(|m| m.what == "terms.enemy"), "{:?}", c.mismatches);
    let mut log = EpisodeLog::read(&report.logs[0]).unwrap();
    log.states.pop();
    let c = check(&log);
    let whats: Vec<&str> = c.mismatches.iter().map(|m| m.what.as_str()).collect();
    assert!(whats.contains(&"steps") && whats.contains(&"reward"), "{whats:?}");
}

#[test]
fn the_same_seed_gives_byte_identical_logs_whatever_the_thread_count() {
    let (a, b) = (tempfile::tempdir().unwrap(), tempfile::tempdir().unwrap());
    let mut cfg = config(3, 120, 5);
    cfg.eval.jobs = 1;
    let one = record(&cfg, a.path());
    cfg.eval.jobs = 2;
    let two = record(&cfg, b.path());
    for (x, y) in one.logs.iter().zip(&two.logs) {
        assert_eq!(fs::read(x).unwrap(), fs::read(y).unwrap(), "{} differs", x.display());
    }
}

/// Cut points of a file of `len` bytes: the first bytes, a spread through it, and the end.
fn cuts(len: usize) -> Vec<usize> {
    let mut v: Vec<usize> =
        [0, 1, 4, 7, 8, 9, 17, 30, 64, 200, 1000].into_iter().filter(|&c| c < len).collect();
    v.extend((1..40).map(|k| len * k / 40));
    v.extend([len - 200, len - 30, len - 9, len - 1]);
    v
}

#[test]
fn truncated_and_corrupted_copies_never_panic_and_replay_what_is_readable() {
    let dir = tempfile::tempdir().unwrap();
    let mut cfg = config(1, 400, 5);
    cfg.record.chunk_kib = 16;
    let report = record(&cfg, dir.path());
    let buf = fs::read(&report.logs[0]).unwrap();
    let full = EpisodeLog::from_bytes(&report.logs[0], &buf).unwrap();
    let path = Path::new("cut.mcap");
    let mut readable = 0;
    for cut in cuts(buf.len()) {
        match EpisodeLog::from_bytes(path, &buf[..cut]) {
            Ok(log) => {
                assert_eq!(
                    log.states[..],
                    full.states[..log.states.len()],
                    "cut {cut}: a prefix of the episode"
                );
                assert!(log.stop.is_some(), "cut {cut}: the damage is noticed");
                let replay = Replay::of(&log);
                let text = replay.render_text(&log);
                if log.is_complete() {
                    // Cut after the episode's last message: only the summary is missing.
                    assert!(text.contains("note: cut.mcap ends early"), "cut {cut}: {text}");
                } else {
                    assert!(text.contains("truncated: cut.mcap stops after step"), "cut {cut}: {text}");
                }
                assert!(replay.check.ok(), "what is readable is consistent");
                readable += usize::from(!log.states.is_empty());
            }
            Err(ReadError::Empty { .. }) => assert_eq!(cut, 0),
            Err(e @ ReadError::TooShort { .. }) => {
                assert!(e.to_string().starts_with("cut.mcap: truncated at"))
            }
            Err(e) => panic!("cut {cut}: unexpected {e}"),
        }
    }
    assert!(readable >= 30, "most cuts replay something ({readable})");
    // Flipped bytes anywhere: an error or a shorter read, never a panic.
    for k in 0..60 {
        let mut bad = buf.clone();
        let at = 8 + (k * 7919) % (buf.len() - 8);
        bad[at] ^= 0x5a;
        let _ = EpisodeLog::from_bytes(path, &bad).map(|log| Replay::of(&log));
    }
}

#[test]
fn rendering_writes_non_empty_images_of_the_asked_size() {
    let dir = tempfile::tempdir().unwrap();
    let report = record(&config(1, 100, 10), dir.path());
    let log = EpisodeLog::read(&report.logs[0]).unwrap();
    let opts = FrameOptions { size: (240, 180), every: 20, ..FrameOptions::default() };
    let gif_path = dir.path().join("out/episode.gif");
    let frames = render_gif(&log, &gif_path, &opts).unwrap();
    assert_eq!(frames, 6, "steps 0, 20, ..., 100");
    let mut decoder = gif::DecodeOptions::new();
    decoder.set_color_output(gif::ColorOutput::RGBA);
    let mut gif = decoder.read_info(fs::File::open(&gif_path).unwrap()).unwrap();
    assert_eq!((gif.width(), gif.height()), (240, 180));
    let mut n = 0;
    let mut commander_seen = false;
    let commander = role_rgb(Some(Role::Commander));
    while let Some(frame) = gif.read_next_frame().unwrap() {
        n += 1;
        commander_seen |=
            frame.buffer.chunks(4).any(|p| p[..3].iter().zip(commander).all(|(&a, b)| a.abs_diff(b) < 12));
    }
    assert_eq!(n, 6);
    assert!(commander_seen || log.decisions.iter().all(|d| d.role != Role::Commander));

    let pngs = render_frames(&log, &dir.path().join("frames"), &opts).unwrap();
    assert_eq!(pngs.len(), 4, "one per decision round (steps 0, 25, 50, 75)");
    for p in &pngs {
        let (size, white) = png_size(p);
        assert_eq!(size, (240, 180));
        assert!(white < 0.97, "something is drawn ({white})");
    }
    let plot = dir.path().join("plot.png");
    plot_rewards(&log, &plot, (500, 300)).unwrap();
    let (size, white) = png_size(&plot);
    assert_eq!(size, (500, 300));
    assert!(white < 0.97);
    let names: Vec<String> = fs::read_dir(dir.path().join("out"))
        .unwrap()
        .map(|e| e.unwrap().file_name().to_string_lossy().into())
        .collect();
    assert_eq!(names, vec!["episode.gif"], "written through a .partial file, renamed");
}

/// The size of a PNG and the share of its pixels that are white.
fn png_size(path: &Path) -> ((u32, u32), f64) {
    let decoder = png::Decoder::new(std::io::BufReader::new(fs::File::open(path).unwrap()));
    let mut reader = decoder.read_info().unwrap();
    let mut buf = vec![0; reader.output_buffer_size().unwrap()];
    let info = reader.next_frame(&mut buf).unwrap();
    let px = &buf[..info.buffer_size()];
    let white = px.chunks(3).filter(|p| p.iter().all(|&v| v == 255)).count() as f64 / (px.len() / 3) as f64;
    ((info.width, info.height), white)
}

/// Reads one WebSocket message, if one comes within the socket's timeout.
fn next_message(ws: &mut tungstenite::WebSocket<TcpStream>) -> Option<tungstenite::Message> {
    ws.read().ok()
}

#[test]
fn the_live_view_streams_scene_and_state_to_a_foxglove_client() {
    let server = Arc::new(LiveServer::start("127.0.0.1", 0).unwrap());
    assert!(server.url().starts_with("ws://127.0.0.1:"));
    let stream = TcpStream::connect(("127.0.0.1", server.port())).unwrap();
    stream.set_read_timeout(Some(Duration::from_secs(5))).unwrap();
    let mut request = tungstenite::client::IntoClientRequest::into_client_request(server.url()).unwrap();
    request.headers_mut().insert("Sec-WebSocket-Protocol", "foxglove.sdk.v1".parse().unwrap());
    let (mut ws, _) = tungstenite::client::client(request, stream).unwrap();
    let mut channels: BTreeMap<String, (u64, String)> = BTreeMap::new();
    while channels.len() < 2 {
        let Some(tungstenite::Message::Text(t)) = next_message(&mut ws) else { panic!("no advertisement") };
        let v: serde_json::Value = serde_json::from_str(t.as_str()).unwrap();
        if v["op"] == "advertise" {
            for c in v["channels"].as_array().unwrap() {
                let schema = c["schemaName"].as_str().unwrap().to_string();
                channels.insert(c["topic"].as_str().unwrap().into(), (c["id"].as_u64().unwrap(), schema));
            }
        }
    }
    assert_eq!(channels["/scene"].1, "foxglove.SceneUpdate");
    assert_eq!(channels["/state"].1, "rally.State");
    let subscribe = serde_json::json!({"op": "subscribe", "subscriptions": [
        {"id": 1, "channelId": channels["/scene"].0}, {"id": 2, "channelId": channels["/state"].0}]});
    ws.send(tungstenite::Message::Text(subscribe.to_string().into())).unwrap();
    // The server takes the subscription in its own time: probe until a message comes through
    // (a probe is a /state message at log time 0, which the episode below never sends).
    ws.get_mut().set_read_timeout(Some(Duration::from_millis(100))).unwrap();
    let mut probe = server.feed(0, 0.0);
    let subscribed = (0..100).any(|_| {
        probe.publish(Topic::State, 0, b"{}");
        matches!(next_message(&mut ws), Some(tungstenite::Message::Binary(_)))
    });
    assert!(subscribed, "the subscription never took effect");
    ws.get_mut().set_read_timeout(Some(Duration::from_secs(5))).unwrap();

    let mut cfg = config(1, 30, 10);
    cfg.seed = 9;
    let feed = server.feed(sim_nanos(1000, cfg.episode.dt), 0.0);
    let mut observer =
        RecordingObserver::new(Recorder::new(cfg.record.clone(), None, Some(feed)), episode_meta(&cfg, 9));
    let mut policy = rally::policy::make_policy(&cfg.policy).unwrap();
    let mut pursuer = rally::policy::make_pursuer(&cfg.pursuer).unwrap();
    run_episode(&cfg.env(), policy.as_mut(), pursuer.as_mut(), 9, &mut observer);
    assert_eq!(observer.finish(None).unwrap(), None, "no file");

    let (mut scenes, mut states) = (0, Vec::new());
    let deadline = Instant::now() + Duration::from_secs(10);
    while (scenes < 4 || states.len() < 30) && Instant::now() < deadline {
        let Some(tungstenite::Message::Binary(b)) = next_message(&mut ws) else { continue };
        assert_eq!(b[0], 1, "message data");
        let sub = u32::from_le_bytes(b[1..5].try_into().unwrap());
        let time = u64::from_le_bytes(b[5..13].try_into().unwrap());
        if time == 0 {
            continue; // a late probe
        }
        match sub {
            1 => {
                decode_scene(&b[13..]).unwrap();
                scenes += 1;
            }
            _ => {
                let s: StateMessage = serde_json::from_slice(&b[13..]).unwrap();
                assert_eq!(
                    time,
                    sim_nanos(1000, cfg.episode.dt) + sim_nanos(s.step, cfg.episode.dt),
                    "offset timeline"
                );
                states.push(s.step);
            }
        }
    }
    assert_eq!(scenes, expected_scenes(30, 10));
    assert_eq!(states, (1..=30).collect::<Vec<_>>());
    let _ = ws.close(None);
    if let Ok(s) = Arc::try_unwrap(server) {
        s.stop();
    }
}

/// A minimal MCAP file from "another program": one JSON channel of its own.
fn foreign_mcap(path: &Path) {
    let file = fs::File::create(path).unwrap();
    let mut w =
        mcap::WriteOptions::new().library("someone-else 1.0").create(std::io::BufWriter::new(file)).unwrap();
    let schema = w.add_schema("pose", "jsonschema", br#"{"type":"object"}"#).unwrap();
    let channel = w.add_channel(schema, "/tf", "json", &BTreeMap::new()).unwrap();
    let header =
        mcap::records::MessageHeader { channel_id: channel, sequence: 0, log_time: 1, publish_time: 1 };
    w.write_to_known_channel(&header, br#"{"x":1}"#).unwrap();
    w.finish().unwrap();
}

#[test]
fn replay_of_bad_input_is_a_one_line_error_naming_the_file() {
    let dir = tempfile::tempdir().unwrap();
    let d = dir.path();
    fs::write(d.join("empty.mcap"), b"").unwrap();
    fs::write(d.join("text.mcap"), b"this is not an mcap file at all\n").unwrap();
    foreign_mcap(&d.join("other.mcap"));
    fs::write(d.join("head.mcap"), &mcap::MAGIC[..5]).unwrap();
    let cases = [
        ("empty.mcap", "empty file"),
        ("text.mcap", "not an MCAP file"),
        ("other.mcap", "not a rally episode log (written by someone-else 1.0"),
        ("missing.mcap", "cannot read"),
        ("head.mcap", "truncated at 5 bytes"),
    ];
    for (file, reason) in cases {
        let out = rally(d, &["replay", file]);
        let err = text(&out.stderr);
        assert_eq!(out.status.code(), Some(2), "{file}: {err}");
        assert_eq!(err.lines().count(), 1, "{file}: {err}");
        assert!(err.starts_with(&format!("rally: {file}: ")) && err.contains(reason), "{file}: {err}");
    }
    let out = rally(d, &["replay", "empty.mcap", "text.mcap", "--json"]);
    assert_eq!(out.status.code(), Some(2));
    let v: serde_json::Value = serde_json::from_slice(&out.stdout).unwrap();
    assert!(v[0]["error"].as_str().unwrap().contains("empty file") && v[1]["error"].is_string());
}

#[test]
fn eval_record_and_replay_through_the_cli() {
    let dir = tempfile::tempdir().unwrap();
    let d = dir.path();
    let args = [
        "eval",
        "--episodes",
        "2",
        "--set",
        "episode.steps=120",
        "--set",
        "record.chunk_kib=16",
        "--out",
        "run",
        "--record",
        "-q",
    ];
    let out = rally(d, &args);
    assert!(out.status.success(), "{}", text(&out.stderr));
    let logs: Vec<PathBuf> =
        fs::read_dir(d.join("run/episodes")).unwrap().map(|e| e.unwrap().path()).collect();
    assert_eq!(logs.len(), 2, "--record without DIR writes into the run directory");
    let log = d.join("run/episodes/episode-0001-seed-1.mcap");
    let out = rally(d, &["replay", log.to_str().unwrap()]);
    let stdout = text(&out.stdout);
    assert!(out.status.success(), "{}", text(&out.stderr));
    assert!(stdout.contains("seed 1 | policy rules | agents 8 | steps 120"), "{stdout}");
    assert!(stdout.contains("round 2  step 100"), "{stdout}");
    assert!(
        stdout.contains(
            "check: the totals recomputed from 120 /state and 24 /decision messages equal the recorded ones"
        ),
        "{stdout}"
    );
    let out = rally(d, &["replay", "--json", log.to_str().unwrap()]);
    let v: serde_json::Value = serde_json::from_slice(&out.stdout).unwrap();
    assert_eq!(v[0]["check"]["mismatches"], serde_json::json!([]));
    assert_eq!(v[0]["rounds"].as_array().unwrap().len(), 3);
    let results: serde_json::Value =
        serde_json::from_slice(&fs::read(d.join("run/results.json")).unwrap()).unwrap();
    assert_eq!(v[0]["recorded"]["reward"], results["episodes"][1]["reward"]);

    // A truncated copy replays as far as it reads, says where it stops, and is not an error.
    let buf = fs::read(&log).unwrap();
    fs::write(d.join("cut.mcap"), &buf[..buf.len() / 2]).unwrap();
    let out = rally(d, &["replay", "cut.mcap"]);
    assert!(out.status.success(), "{}", text(&out.stderr));
    assert!(text(&out.stdout).contains("truncated: cut.mcap stops after step"), "{}", text(&out.stdout));
    assert!(text(&out.stderr).starts_with("rally: warning: cut.mcap stops after step"));

    let out = rally(d, &["replay", "cut.mcap", log.to_str().unwrap(), "--render", "x.gif"]);
    assert_eq!(out.status.code(), Some(2));
    assert!(text(&out.stderr).contains("give exactly one FILE"), "{}", text(&out.stderr));
    let out = rally(d, &["replay", "cut.mcap", "--render", "x.gif", "--size", "10x10"]);
    assert_eq!(out.status.code(), Some(2));
    assert!(text(&out.stderr).contains("outside [64, 4096]"), "{}", text(&out.stderr));
}

#[test]
fn a_killed_run_leaves_finished_logs_intact_and_the_partial_one_readable() {
    let dir = tempfile::tempdir().unwrap();
    let d = dir.path();
    let logs = d.join("logs");
    for attempt in 0..3 {
        let _ = fs::remove_dir_all(&logs);
        let mut child =
            command(d, ["eval", "--episodes", "400", "--jobs", "1", "--set", "episode.steps=2000"])
                .args(["--set", "record.chunk_kib=32", "--record", "logs", "--out", "run", "-q"])
                .stdout(Stdio::null())
                .stderr(Stdio::null())
                .spawn()
                .unwrap();
        // Kill once two logs are finished and the third has a chunk or two on disk.
        let deadline = Instant::now() + Duration::from_secs(60);
        let killed = loop {
            let entries: Vec<(PathBuf, u64)> = fs::read_dir(&logs)
                .map(|r| {
                    r.filter_map(|e| e.ok())
                        .map(|e| (e.path(), e.metadata().map_or(0, |m| m.len())))
                        .collect()
                })
                .unwrap_or_default();
            let finished = entries.iter().filter(|(p, _)| p.extension().is_some_and(|x| x == "mcap")).count();
            let partial =
                entries.iter().any(|(p, n)| p.extension().is_some_and(|x| x == "partial") && *n > 60_000);
            if finished >= 2 && partial {
                child.kill().unwrap();
                break true;
            }
            if Instant::now() > deadline || child.try_wait().unwrap().is_some() {
                let _ = child.kill();
                break false;
            }
            std::thread::sleep(Duration::from_millis(1));
        };
        let _ = child.wait();
        assert!(killed, "the run ended before it could be killed");
        let mut partials = Vec::new();
        for e in fs::read_dir(&logs).unwrap() {
            let p = e.unwrap().path();
            if p.extension().is_some_and(|x| x == "partial") {
                partials.push(p);
                continue;
            }
            let log = EpisodeLog::read(&p).unwrap();
            assert!(log.is_complete() && check(&log).ok(), "{} is intact", p.display());
        }
        // A finished log may still wait for its rename (fsync happens in the background):
        // it is complete. The one being written when the kill came is cut short.
        let mut caught = false;
        for partial in &partials {
            match EpisodeLog::read(partial) {
                Ok(log) if log.is_complete() => assert!(check(&log).ok()),
                Ok(log) => {
                    assert!(!log.states.is_empty());
                    let out = rally(d, &["replay", partial.to_str().unwrap()]);
                    assert!(out.status.success(), "{}", text(&out.stderr));
                    assert!(text(&out.stdout).contains("stops after step"));
                    caught = true;
                }
                // The kill landed before the new file's first chunk: try again.
                Err(e) => eprintln!("attempt {attempt}: {e}"),
            }
        }
        if caught {
            return;
        }
    }
    panic!("never caught a partial log with a complete chunk");
}

#[test]
fn an_unwritable_log_directory_is_an_error_naming_it() {
    let dir = tempfile::tempdir().unwrap();
    fs::write(dir.path().join("file"), b"x").unwrap();
    let out = rally(
        dir.path(),
        &["eval", "--episodes", "1", "--set", "episode.steps=10", "--out", "run", "--record", "file/logs"],
    );
    assert_eq!(out.status.code(), Some(2));
    let err = text(&out.stderr);
    assert!(err.starts_with("rally: ") && err.contains("file/logs") && err.lines().count() == 1, "{err}");
}

#[test]
fn eval_live_streams_on_the_given_port_and_a_taken_port_is_an_error() {
    let dir = tempfile::tempdir().unwrap();
    let args = ["eval", "--episodes", "1", "--set", "episode.steps=20", "--out", "run", "-q"];
    let mut live = args.to_vec();
    live.extend(["--live", "0", "--live-speed", "0"]);
    let out = rally(dir.path(), &live);
    assert!(out.status.success(), "{}", text(&out.stderr));
    assert!(
        text(&out.stderr).contains("live: streaming /scene and /state on ws://127.0.0.1:"),
        "{}",
        text(&out.stderr)
    );

    let taken = std::net::TcpListener::bind("127.0.0.1:0").unwrap();
    let port = taken.local_addr().unwrap().port().to_string();
    let mut live = args.to_vec();
    live.extend(["--live", &port]);
    let out = rally(dir.path(), &live);
    let err = text(&out.stderr);
    assert_eq!(out.status.code(), Some(2), "{err}");
    assert!(
        err.starts_with("rally: cannot start the live view on 127.0.0.1:") && err.lines().count() == 1,
        "{err}"
    );
    let out = rally(dir.path(), &["eval", "--live", "no:port:here"]);
    assert_eq!(out.status.code(), Some(2));
    assert!(text(&out.stderr).contains("is not HOST:PORT or PORT"), "{}", text(&out.stderr));
}

#[test]
fn an_llm_policy_logs_every_call_behind_each_decision_and_stays_reproducible() {
    let (a, b) = (tempfile::tempdir().unwrap(), tempfile::tempdir().unwrap());
    let mut cfg = config(1, 60, 20);
    cfg.policy.kind = rally::policy::PolicyKind::Rally;
    let one = record(&cfg, a.path());
    let two = record(&cfg, b.path());
    assert_eq!(
        fs::read(&one.logs[0]).unwrap(),
        fs::read(&two.logs[0]).unwrap(),
        "no wall-clock time in the log"
    );
    let log = EpisodeLog::read(&one.logs[0]).unwrap();
    assert_eq!(log.start.policy, "rally");
    assert_eq!(log.decisions.len(), 8 * 3);
    for d in &log.decisions {
        let stages: Vec<&str> = d.calls.iter().map(|c| c.stage.name()).collect();
        assert_eq!(stages, ["init", "cons"], "agent {} round {}", d.agent, d.round);
        assert_eq!(d.calls[0].reply.as_deref(), Some(d.initial_text.as_str()));
        assert_eq!(d.calls[1].reply.as_deref(), Some(d.consensus_text.as_str()));
        assert!(d.calls.iter().all(|c| c.source == Source::Rules && c.latency_ms.is_none()));
        assert!(d.calls.iter().all(|c| ["parsed", "illegal", "failed"].contains(&c.verdict.name())));
    }
    let raw = read_messages(&one.logs[0], &fs::read(&one.logs[0]).unwrap()).unwrap();
    let schema: serde_json::Value = serde_json::from_slice(&raw.channels["/decision"].schema_data).unwrap();
    let validator = jsonschema::validator_for(&schema).unwrap();
    for m in raw.messages.iter().filter(|m| m.topic == "/decision") {
        let v: serde_json::Value = serde_json::from_slice(&m.data).unwrap();
        assert!(validator.is_valid(&v), "{v}");
    }
    assert!(check(&log).ok());
}
