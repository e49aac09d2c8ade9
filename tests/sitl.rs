//! `rally sitl` against an independent MAVLink peer (issue 36): tests/sitl/swarm.py starts one
//! PX4-like vehicle stub per UAV, written with pymavlink, which decodes and checks every message
//! rally sends against the MAVLink spec and logs it (tests/sitl/vehicle_stub.py). The stub tests
//! need its venv: `#[ignore = "needs ..."]`, run by tests/run.sh with RALLY_SITL_PYTHON set
//! (`bash tests/sitl-venv.sh | tail -1`). Every test has its own ports, so they may run at once.

use std::fs;
use std::path::{Path, PathBuf};
use std::process::{Child, Command, Stdio};
use std::time::Duration;

use serde_json::Value;

use crate::mock_server::{Behaviour, MockServer, smart_answer};
use crate::support::{command, json, jsonl, need_env, text};

/// The stub swarm of one test.
struct Fleet {
    child: Child,
    logs: PathBuf,
}

impl Fleet {
    /// `count` stubs sending to `base_port + i`, with swarm.py's `--fault` specs.
    fn start(dir: &Path, count: usize, base_port: u16, faults: &[&str]) -> Self {
        let python = need_env(
            "RALLY_SITL_PYTHON",
            "Run tests/run.sh, or set it to `bash tests/sitl-venv.sh | tail -1`.",
        );
        let script = Path::new(env!("CARGO_MANIFEST_DIR")).join("tests/sitl/swarm.py");
        let logs = dir.join("stubs");
        let mut c = Command::new(python);
        c.arg(script).args(["--count", &count.to_string(), "--base-port", &base_port.to_string()]);
        c.arg("--log-dir").arg(&logs);
        for f in faults {
            c.args(["--fault", f]);
        }
        let child = c.stdin(Stdio::null()).stdout(Stdio::null()).stderr(Stdio::null()).spawn().unwrap();
        Self { child, logs }
    }

    /// Stops the stubs (SIGTERM: each writes its summary) and returns each one's log events.
    fn stop(mut self) -> Vec<Vec<Value>> {
        let _ = Command::new("kill").args(["-TERM", &self.child.id().to_string()]).status();
        let _ = self.child.wait();
        let mut logs: Vec<(u64, Vec<Value>)> = fs::read_dir(&self.logs)
            .unwrap()
            .map(|e| {
                let events = jsonl(&e.unwrap().path());
                (events[0]["sysid"].as_u64().unwrap(), events)
            })
            .collect();
        logs.sort_by_key(|l| l.0);
        logs.into_iter().map(|l| l.1).collect()
    }
}

/// `rally sitl` flags for `agents` vehicles from `base_port`, `steps` steps, run dir `run`.
fn sitl_args(agents: usize, base_port: u16, steps: usize, extra: &[&str]) -> Vec<String> {
    let mut a: Vec<String> =
        ["sitl", "--agents", &agents.to_string(), "--out", "run"].map(String::from).to_vec();
    a.extend(["--mavlink".into(), format!("udpin:127.0.0.1:{base_port}")]);
    a.extend(["--set".into(), format!("episode.steps={steps}")]);
    a.extend(extra.iter().map(|s| s.to_string()));
    a
}

/// The events named `name` of a stub log.
fn events<'a>(log: &'a [Value], name: &'a str) -> impl Iterator<Item = &'a Value> + 'a {
    log.iter().filter(move |e| e["event"] == name)
}

/// The setpoints a stub received, with their time.
fn setpoints(log: &[Value]) -> Vec<(f64, &Value)> {
    events(log, "rx")
        .filter(|e| e["msg"] == "SET_POSITION_TARGET_LOCAL_NED")
        .map(|e| (e["t"].as_f64().unwrap(), &e["fields"]))
        .collect()
}

/// The time of the first COMMAND_LONG `command` a stub received.
fn command_at(log: &[Value], command: u64) -> Option<f64> {
    events(log, "rx")
        .find(|e| e["msg"] == "COMMAND_LONG" && e["fields"]["command"] == command)
        .map(|e| e["t"].as_f64().unwrap())
}

/// The `/sitl/link` messages of a run's log.
fn link_messages(run: &Path) -> Vec<Value> {
    let logs: Vec<PathBuf> = fs::read_dir(run.join("episodes")).unwrap().map(|e| e.unwrap().path()).collect();
    assert_eq!(logs.len(), 1, "{logs:?}");
    let bytes = fs::read(&logs[0]).unwrap();
    let raw = rally::record::read_messages(&logs[0], &bytes).unwrap();
    assert!(raw.stop.is_none(), "the log reads to its end");
    raw.messages
        .iter()
        .filter(|m| m.topic == "/sitl/link")
        .map(|m| serde_json::from_slice(&m.data).unwrap())
        .collect()
}

const SET_MODE: u64 = 176;
const ARM: u64 = 400;
const LAND: u64 = 21;
/// afx, afy and z used (MAVLink POSITION_TARGET_TYPEMASK: bits 0-1, 3-5, 8, 10, 11 ignore).
const ACCEL_MASK: u64 = 0b1101_0011_1011;
/// x, y, z used.
const POSITION_MASK: u64 = 0b1101_1111_1000;

#[test]
#[ignore = "needs RALLY_SITL_PYTHON (the pymavlink venv: tests/sitl-venv.sh; tests/run.sh sets it)"]
fn four_stub_vehicles_fly_a_whole_episode_through_the_handshake_and_cover_a_target() {
    let tmp = tempfile::tempdir().unwrap();
    let fleet = Fleet::start(tmp.path(), 4, 14640, &[]);
    // Seed 1 covers a target within 200 steps in simulation (84 coverage steps, 1 completed).
    let out = command(tmp.path(), sitl_args(4, 14640, 200, &["--seed", "1"])).output().unwrap();
    let logs = fleet.stop();
    assert!(out.status.success(), "{}", text(&out.stderr));
    let report = json(&tmp.path().join("run/results.json"));
    assert_eq!(report["finished"], true);
    assert_eq!(report["steps"], 200);
    assert_eq!(report["lost"].as_array().unwrap().len(), 0);
    let info = &report["result"]["info"];
    assert!(info["coverage_steps"].as_u64().unwrap() > 0, "{info}");
    assert!(info["targets_completed"].as_u64().unwrap() >= 1, "{info}");

    let link = link_messages(&tmp.path().join("run"));
    assert_eq!(link.len(), 200, "one /sitl/link per step");
    let schema: Value = serde_json::from_str(rally::record::LINK_SCHEMA).unwrap();
    let validator = jsonschema::validator_for(&schema).unwrap();
    assert!(link.iter().all(|m| validator.is_valid(m)));

    assert_eq!(logs.len(), 4);
    for (i, log) in logs.iter().enumerate() {
        let sysid = i as u64 + 1;
        let summary = events(log, "summary").next().expect("a summary");
        assert_eq!(summary["violations"], 0, "vehicle {i}: the stub found setpoints against the spec");
        // The handshake in order: a setpoint stream of more than 1 s at more than 2 Hz, then
        // OFFBOARD asked and accepted, then arm, then the climb, then the steps, then the landing.
        let sp = setpoints(log);
        let first = sp[0].0;
        let set_mode = command_at(log, SET_MODE).unwrap();
        let arm = command_at(log, ARM).unwrap();
        let land = command_at(log, LAND).unwrap();
        assert!(
            set_mode - first > 1.0,
            "vehicle {i}: OFFBOARD asked {:.2} s into the stream",
            set_mode - first
        );
        let before: Vec<f64> = sp.iter().map(|s| s.0).take_while(|&t| t <= set_mode).collect();
        assert!(before.windows(2).all(|w| w[1] - w[0] < 0.5), "vehicle {i}: a gap in the warm-up stream");
        let accepted: Vec<&Value> =
            events(log, "ack").filter(|a| a["result_name"] == "MAV_RESULT_ACCEPTED").collect();
        let order: Vec<u64> = accepted.iter().map(|a| a["command"].as_u64().unwrap()).collect();
        assert_eq!(order, [SET_MODE, ARM, LAND], "vehicle {i}");
        assert!(set_mode < arm && arm < land);
        let mode = events(log, "mode").next().unwrap();
        assert_eq!((mode["to"].as_str(), mode["why"].as_str()), (Some("OFFBOARD"), Some("DO_SET_MODE")));
        // Every setpoint: LOCAL_NED, to this vehicle's autopilot; before the steps the position
        // mask (the ground, then 5 m up: z = -5), during them xy acceleration with z held at -5.
        let steps: Vec<&Value> = sp.iter().map(|s| s.1).filter(|f| f["type_mask"] == ACCEL_MASK).collect();
        assert!(steps.len() >= 200, "vehicle {i}: {} step setpoints", steps.len());
        for (_, f) in &sp {
            assert_eq!((f["coordinate_frame"].as_u64(), f["target_system"].as_u64()), (Some(1), Some(sysid)));
            assert_eq!(f["target_component"], 1);
            let mask = f["type_mask"].as_u64().unwrap();
            assert!(mask == ACCEL_MASK || mask == POSITION_MASK, "vehicle {i}: mask {mask:#x}");
        }
        assert!(sp.iter().any(|(_, f)| f["type_mask"] == POSITION_MASK && f["z"] == -5.0), "no climb");
        let first_step = sp.iter().position(|(_, f)| f["type_mask"] == ACCEL_MASK).unwrap();
        assert!(
            sp[first_step..].iter().all(|(_, f)| f["type_mask"] == ACCEL_MASK),
            "vehicle {i}: a hold amid the steps"
        );
        // The values the stub decoded are the ones rally logged as sent (as f32, exactly).
        let f32_of = |v: &Value| v.as_f64().unwrap() as f32;
        let mut decoded: Vec<[f32; 2]> =
            steps.iter().map(|f| [f32_of(&f["afx"]), f32_of(&f["afy"])]).collect();
        let mut logged: Vec<[f32; 2]> = link
            .iter()
            .map(|m| {
                let s = &m["vehicles"][i]["setpoint"];
                [f32_of(&s[0]), f32_of(&s[1])]
            })
            .collect();
        // A first decision round that outlasts the stream period streams zeros (nothing has been
        // commanded yet): zeros are left out of both.
        for v in [&mut decoded, &mut logged] {
            v.retain(|a| *a != [0.0, 0.0]);
            v.sort_by(|a, b| a.partial_cmp(b).unwrap());
            v.dedup();
        }
        assert_eq!(decoded, logged, "vehicle {i}: decoded setpoints differ from the logged ones");
        assert!(steps.iter().all(|f| f["z"] == -5.0 && f["afz"] == 0.0));
        // PX4's tilt limit at 45 degrees: g tan 45.
        assert!(decoded.iter().all(|a| f64::from(a[0]).hypot(f64::from(a[1])) <= 9.80665 + 1e-4));
    }
    // The log replays as a simulated one does.
    let out = command(tmp.path(), ["replay", "run/episodes/episode-0000-seed-1.mcap"]).output().unwrap();
    assert!(out.status.success(), "{}", text(&out.stderr));
    assert!(text(&out.stdout).contains("/sitl/link 200"), "{}", text(&out.stdout));
}

#[test]
#[ignore = "needs RALLY_SITL_PYTHON (the pymavlink venv: tests/sitl-venv.sh; tests/run.sh sets it)"]
fn a_vehicle_that_stalls_and_one_that_leaves_offboard_are_held_and_dropped_while_the_others_go_on() {
    let tmp = tempfile::tempdir().unwrap();
    // 6 and 9 s into OFFBOARD (the take-off takes about 2.5 s of it).
    let faults = ["2:stall-after=6", "3:leave-offboard-after=9"];
    let fleet = Fleet::start(tmp.path(), 4, 14650, &faults);
    let out = command(tmp.path(), sitl_args(4, 14650, 120, &[])).output().unwrap();
    let logs = fleet.stop();
    assert!(out.status.success(), "{}", text(&out.stderr));
    let stderr = text(&out.stderr);
    let report = json(&tmp.path().join("run/results.json"));
    assert_eq!(report["finished"], true, "the episode goes on");
    let lost = report["lost"].as_array().unwrap();
    let who: Vec<u64> = lost.iter().map(|l| l["vehicle"].as_u64().unwrap()).collect();
    assert_eq!(who, [1, 2], "{stderr}");
    assert!(lost[0]["reason"].as_str().unwrap().starts_with("no position"), "{}", lost[0]);
    assert!(lost[1]["reason"].as_str().unwrap().starts_with("left OFFBOARD"), "{}", lost[1]);
    // 3 s apart (30 steps), the stall seen after sitl.position_timeout (0.5 s), the mode change
    // at the next heartbeat (1 Hz).
    let step = |k: usize| lost[k]["step"].as_i64().unwrap();
    assert!(step(0) > 0 && (15..=40).contains(&(step(1) - step(0))), "{lost:?}");
    assert!(stderr.contains("vehicle 1 lost") && stderr.contains("vehicle 2 lost"), "{stderr}");
    let vehicles = report["vehicles"].as_array().unwrap();
    for (i, v) in vehicles.iter().enumerate() {
        let dropped = !v["lost"].as_str().unwrap().is_empty();
        assert_eq!(dropped, i == 1 || i == 2, "{v}");
    }
    // rally's own count: a dropped vehicle gets one command (the Hold) and no setpoint after
    // its step; the others stream to the end.
    let link = link_messages(&tmp.path().join("run"));
    for (k, &i) in who.iter().enumerate() {
        let i = i as usize;
        // `step` is the steps taken when it was dropped: at the end of step `step` + 1.
        let at = |step: i64, what: &str| link[step as usize - 1]["vehicles"][i][what].as_u64().unwrap();
        let end = link.len() as i64;
        assert_eq!(
            at(end, "setpoints"),
            at(step(k) + 1, "setpoints"),
            "vehicle {i}: setpoints after its drop"
        );
        assert_eq!(at(end, "commands"), at(step(k), "commands") + 1, "vehicle {i}: not one Hold");
    }
    // The stalled stub hears nothing; the one that left OFFBOARD logged the Hold (DO_SET_MODE,
    // PX4's AUTO.LOITER: main 4, sub 3) and no setpoint after it; the two others streamed until
    // the landing.
    for (i, log) in logs.iter().enumerate() {
        let sp = setpoints(log);
        let last = sp.last().unwrap().0;
        let hold = events(log, "rx").find(|e| {
            let f = &e["fields"];
            e["msg"] == "COMMAND_LONG" && f["command"] == SET_MODE && f["param2"] == 4.0 && f["param3"] == 3.0
        });
        match i {
            1 => assert!(events(log, "fault").any(|f| f["kind"] == "stall")),
            2 => {
                let hold = hold.unwrap_or_else(|| panic!("vehicle {i} got no Hold"))["t"].as_f64().unwrap();
                assert!(last <= hold, "vehicle {i}: a setpoint {:.2} s after its Hold", last - hold);
                assert!(events(log, "mode").any(|m| m["to"] == "AUTO.LOITER" && m["why"] == "DO_SET_MODE"));
            }
            _ => {
                assert!(hold.is_none(), "vehicle {i} was held");
                let land = command_at(log, LAND).unwrap();
                assert!(
                    land - last < 0.5,
                    "vehicle {i}: its stream stopped {:.2} s before the landing",
                    land - last
                );
            }
        }
    }
}

#[test]
#[ignore = "needs RALLY_SITL_PYTHON (the pymavlink venv: tests/sitl-venv.sh; tests/run.sh sets it)"]
fn a_refused_arm_is_one_line_naming_the_vehicle_and_the_result() {
    let tmp = tempfile::tempdir().unwrap();
    let fleet = Fleet::start(tmp.path(), 2, 14660, &["2:reject=400"]);
    let out = command(tmp.path(), sitl_args(2, 14660, 50, &[])).output().unwrap();
    let logs = fleet.stop();
    assert_eq!(out.status.code(), Some(2));
    let stderr = text(&out.stderr);
    let lines: Vec<&str> = stderr.trim().lines().collect();
    assert_eq!(lines.len(), 1, "{stderr}");
    let error = lines[0];
    assert!(
        error.starts_with("rally: ")
            && error.contains("vehicle 1 (udpin:127.0.0.1:14661)")
            && error.contains("MAV_CMD_COMPONENT_ARM_DISARM (arm) was answered MAV_RESULT_DENIED"),
        "{stderr}"
    );
    assert!(!tmp.path().join("run/results.json").exists());
    assert_eq!(fs::read_dir(tmp.path().join("run/episodes")).unwrap().count(), 0, "a log of nothing flown");
    // The refused vehicle was never armed; both were asked to land all the same.
    assert!(events(&logs[1], "armed").next().is_none());
    assert!(logs.iter().all(|l| command_at(l, LAND).is_some()));
}

#[test]
#[ignore = "needs RALLY_SITL_PYTHON (the pymavlink venv: tests/sitl-venv.sh; tests/run.sh sets it)"]
fn ctrl_c_lands_every_vehicle_and_keeps_the_log() {
    let tmp = tempfile::tempdir().unwrap();
    let fleet = Fleet::start(tmp.path(), 3, 14670, &[]);
    let mut child =
        command(tmp.path(), sitl_args(3, 14670, 1000, &[])).stderr(Stdio::piped()).spawn().unwrap();
    // Interrupted 3 s after the episode starts.
    let (tx, rx) = std::sync::mpsc::channel();
    let stderr = child.stderr.take().unwrap();
    let reader = std::thread::spawn(move || {
        use std::io::BufRead;
        let mut all = String::new();
        for line in std::io::BufReader::new(stderr).lines().map_while(Result::ok) {
            if line.contains("the episode starts") {
                let _ = tx.send(());
            }
            all.push_str(&line);
            all.push('\n');
        }
        all
    });
    let started = rx.recv_timeout(Duration::from_secs(30)).is_ok();
    std::thread::sleep(Duration::from_secs(3));
    let _ = Command::new("kill").args(["-INT", &child.id().to_string()]).status();
    let status = child.wait().unwrap();
    let stderr = reader.join().unwrap();
    assert!(started, "{stderr}");
    let logs = fleet.stop();
    assert!(status.success(), "{status:?}: {stderr}");
    let report = json(&tmp.path().join("run/results.json"));
    assert_eq!(report["finished"], false);
    assert_eq!(report["stopped"], "stopped (Ctrl-C)");
    let steps = report["steps"].as_u64().unwrap();
    assert!(steps > 0 && steps < 1000, "{steps}");
    assert_eq!(report["land_failed"].as_array().unwrap().len(), 0);
    for (i, log) in logs.iter().enumerate() {
        assert!(command_at(log, LAND).is_some(), "vehicle {i} was not asked to land");
        assert!(events(log, "mode").any(|m| m["to"] == "AUTO.LAND"), "vehicle {i} is not landing");
    }
    let link = link_messages(&tmp.path().join("run"));
    assert_eq!(link.len() as u64, steps);
}

#[test]
#[ignore = "needs RALLY_SITL_PYTHON (the pymavlink venv: tests/sitl-venv.sh; tests/run.sh sets it)"]
fn a_decision_round_longer_than_px4s_offboard_loss_keeps_the_stream_and_restarts_the_step_clock() {
    // Every LLM call takes 0.7 s: a round of two stages holds the loop 1.4 s, longer than the
    // stubs' offboard-loss timeout (1 s, PX4's COM_OF_LOSS_T).
    let server =
        MockServer::start(|_, req| Behaviour::Stall(Duration::from_millis(700), smart_answer(&req.body)));
    let url = server.url();
    let tmp = tempfile::tempdir().unwrap();
    let fleet = Fleet::start(tmp.path(), 2, 14680, &[]);
    let llm = ["--policy", "rally", "--llm", "openai", "--endpoint", &url, "--llm-cache", "off"];
    let out = command(tmp.path(), sitl_args(2, 14680, 60, &llm)).output().unwrap();
    let logs = fleet.stop();
    assert!(out.status.success(), "{}", text(&out.stderr));
    let report = json(&tmp.path().join("run/results.json"));
    assert_eq!(report["finished"], true);
    assert_eq!(report["lost"].as_array().unwrap().len(), 0, "a vehicle fell out of OFFBOARD: {report}");
    // Two rounds (steps 0 and 50), each late by more than half a step; nothing else late.
    assert_eq!(report["overruns"], 2, "{report}");
    assert!(report["max_overrun"].as_f64().unwrap() >= 1.4, "{report}");
    assert_eq!(report["result"]["decisions"], 2);
    for (i, log) in logs.iter().enumerate() {
        // The stream never paused for PX4's 0.5 s, and no offboard loss happened.
        let t: Vec<f64> = setpoints(log).iter().map(|s| s.0).collect();
        let gap = t.windows(2).map(|w| w[1] - w[0]).fold(0.0, f64::max);
        assert!(gap < 0.5, "vehicle {i}: a {gap:.2} s gap in the setpoint stream");
        assert!(!events(log, "mode").any(|m| m["why"] == "offboard_loss"), "vehicle {i} lost offboard");
    }
}

#[test]
fn no_vehicle_is_one_line_naming_the_endpoint_after_the_connect_timeout() {
    let tmp = tempfile::tempdir().unwrap();
    let args = sitl_args(2, 14690, 10, &["--set", "sitl.connect_timeout=0.5"]);
    let out = command(tmp.path(), args).output().unwrap();
    assert_eq!(out.status.code(), Some(2));
    let stderr = text(&out.stderr);
    assert_eq!(stderr.trim().lines().count(), 1, "{stderr}");
    assert!(
        stderr.starts_with("rally: ")
            && stderr.contains("vehicle 0 (udpin:127.0.0.1:14690): no HEARTBEAT within 0.5 s"),
        "{stderr}"
    );
    // Nothing flew: no results and no log.
    assert!(!tmp.path().join("run/results.json").exists());
    assert_eq!(fs::read_dir(tmp.path().join("run/episodes")).unwrap().count(), 0);
}

#[test]
fn bad_sitl_flags_are_one_line_errors() {
    let tmp = tempfile::tempdir().unwrap();
    for (args, says) in [
        (sitl_args(2, 14690, 10, &["--set", "episode.dt=0.5"]), "episode.dt = 0.5 s is too slow"),
        (sitl_args(2, 65535, 10, &[]), "past 65535"),
        (
            sitl_args(2, 14690, 10, &["--set", "sitl.endpoints=[\"udpin:127.0.0.1:1\"]"]),
            "lists 1 endpoints for uav.count = 2",
        ),
        (sitl_args(2, 14690, 10, &["--episodes", "3"]), "do not apply to `rally sitl`"),
    ] {
        let out = command(tmp.path(), &args).output().unwrap();
        let stderr = text(&out.stderr);
        assert_eq!(out.status.code(), Some(2), "{args:?}: {stderr}");
        assert!(stderr.trim().lines().count() == 1 && stderr.contains(says), "{args:?}: {stderr}");
    }
    let out = command(tmp.path(), ["sitl", "--mavlink", "tcp:1.2.3.4"]).output().unwrap();
    assert_eq!(out.status.code(), Some(2));
    assert!(text(&out.stderr).contains("--mavlink tcp:1.2.3.4: not udpin:HOST:PORT"));
}
