//! `rally sitl`: one episode in real time with rally's high and mid layers and the bodies out
//! there, one MAVLink vehicle per UAV ([`crate::sitl::Swarm`]).
//!
//! Every `episode.dt` of wall clock: the mid layer's commands (formation controller and safety
//! filter, from the last reported states) go to the vehicles as accelerations (as the point mass
//! realises them, [`SwarmEnv::autopilot_setpoints`]), the step waits out
//! its dt, the vehicles' reported states come back and the world's UAV bodies are placed there;
//! the pursuer, obstacles and targets stay simulated, and the step is scored as a simulated one.
//! A decision round runs on its own thread while the setpoints keep streaming, so a slow LLM
//! does not starve PX4's offboard stream. A vehicle that is lost is held and taken out of the
//! swarm ([`SwarmEnv::take_out`]); the others go on. The episode is recorded like any other,
//! plus `/sitl/link` after every step.

use std::sync::atomic::{AtomicBool, Ordering};
use std::time::{Duration, Instant};

use anyhow::{Context, anyhow};
use serde::Serialize;

use crate::config::Config;
use crate::env::{ReturnAccumulator, SwarmEnv};
use crate::math::Vec2;
use crate::sitl::{Swarm, VehicleStats};

use super::run::episode::{EpisodeObserver, EpisodeResult, apply_round, decide_round_with};
use super::run::recording::RecordingObserver;
use super::run::setup::RunSetup;

/// A vehicle dropped during the episode.
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct LostVehicle {
    /// UAV index.
    pub vehicle: usize,
    /// Steps taken when it was dropped.
    pub step: usize,
    /// Why.
    pub reason: String,
}

/// What a `rally sitl` episode did.
#[derive(Clone, Debug, Serialize)]
pub struct SitlReport {
    /// The episode as a simulated one reports it (return, terms, statistics).
    pub result: EpisodeResult,
    /// Steps flown.
    pub steps: usize,
    /// Whether the episode reached its step limit (false: Ctrl-C, or every vehicle lost).
    pub finished: bool,
    /// Why it stopped early ("" when finished).
    pub stopped: String,
    /// Every vehicle's link figures at the end.
    pub vehicles: Vec<VehicleStats>,
    /// The vehicles dropped, in order.
    pub lost: Vec<LostVehicle>,
    /// Steps whose commands went out more than half a step late (a long decision round): each
    /// was then given a whole dt from its commands.
    pub overruns: usize,
    /// The latest a step's commands went out after the step's start, s.
    pub max_overrun: f64,
    /// Vehicles that did not acknowledge the landing, with what they answered.
    pub land_failed: Vec<(usize, String)>,
}

/// The `/sitl/link` message of a step.
#[derive(Serialize)]
struct LinkMessage<'a> {
    step: usize,
    time: f64,
    wall: f64,
    overrun: f64,
    vehicles: &'a [VehicleStats],
}

/// Flies episode `seed` of `setup` through the vehicles of `cfg.sitl`, recording into `recorder`
/// if given; `stop` (Ctrl-C) ends it early. The vehicles are landed whatever happens after the
/// handshake. `say` gets one line per event (a vehicle lost, the landing).
pub fn run_sitl(
    cfg: &Config,
    setup: &RunSetup,
    seed: u64,
    mut recorder: Option<&mut RecordingObserver>,
    stop: &AtomicBool,
    say: &mut dyn FnMut(&str),
) -> anyhow::Result<SitlReport> {
    let mut env = SwarmEnv::new(setup.env().clone(), seed);
    let mut policy = setup.policies().make();
    let mut pursuer = setup.pursuers().make();
    policy.reset(seed);
    pursuer.reset(seed);
    let spawn = env.world().positions().to_vec();
    let mut swarm = Swarm::start(&cfg.sitl, &spawn).context("sitl handshake")?;
    say(&format!("{} vehicles in OFFBOARD at {} m; the episode starts", swarm.len(), cfg.sitl.altitude));
    let flown =
        fly(cfg, &mut env, &mut swarm, policy.as_mut(), pursuer.as_mut(), &mut recorder, stop, say, seed);
    let land_failed = swarm.land();
    for (i, why) in &land_failed {
        say(&format!("vehicle {i} did not acknowledge MAV_CMD_NAV_LAND: {why}"));
    }
    let mut report = flown?;
    report.land_failed = land_failed;
    report.result.llm = policy.llm_stats().cloned().unwrap_or_default();
    Ok(report)
}

#[allow(clippy::too_many_arguments)]
fn fly(
    cfg: &Config,
    env: &mut SwarmEnv,
    swarm: &mut Swarm,
    policy: &mut dyn crate::policy::HighLevelPolicy,
    pursuer: &mut dyn crate::env::PursuerPolicy,
    recorder: &mut Option<&mut RecordingObserver>,
    stop: &AtomicBool,
    say: &mut dyn FnMut(&str),
    seed: u64,
) -> anyhow::Result<SitlReport> {
    let dt = cfg.episode.dt;
    let stream = Duration::from_secs_f64(1.0 / cfg.sitl.stream_hz);
    let mut ages = Vec::new();
    let mut lost = Vec::new();
    let mut result = EpisodeResult { seed, agents: env.num_agents(), ..EpisodeResult::default() };
    let mut ret = ReturnAccumulator::new(cfg.reward.episode_return, cfg.episode.decision_interval);
    let (mut state, mut goals) = (Vec::new(), Vec::new());
    let (mut overruns, mut max_overrun) = (0, 0.0f64);
    let mut nothing = ();
    let mut last_sent = vec![Vec2::zeros(); env.num_agents()];

    // The bodies start where the vehicles are.
    let (bodies, _) = swarm.read(&mut ages);
    for (i, b) in bodies.iter().enumerate() {
        env.place_agent(i, b.position, b.velocity);
    }
    if let Some(r) = recorder.as_deref_mut() {
        r.on_start(env);
    }
    let t0 = Instant::now();
    // The end of the present step. A step whose commands go out more than half a step late (a
    // long decision round) is given a whole dt from then: the schedule restarts instead of
    // running late steps back to back to catch up.
    let mut due = t0 + Duration::from_secs_f64(dt);
    let mut stopped = String::new();
    while !env.done() {
        if stop.load(Ordering::Relaxed) {
            stopped = "stopped (Ctrl-C)".into();
            break;
        }
        let step_start = Instant::now();
        if env.decision_due() {
            let last = last_sent.clone();
            let decisions = decide_round_with(env, &mut state, |ctx| {
                std::thread::scope(|s| {
                    let round = s.spawn(|| policy.decide(ctx));
                    // PX4 leaves OFFBOARD when the stream pauses (COM_OF_LOSS_T), so the last
                    // commands keep going out, every `stream`, while the round runs; the round is
                    // polled every millisecond so a quick one costs the step nothing.
                    let mut sent = Instant::now();
                    while !round.is_finished() {
                        if sent.elapsed() >= stream {
                            swarm.command(&last)?;
                            sent = Instant::now();
                        }
                        std::thread::sleep(Duration::from_millis(1));
                    }
                    round.join().map_err(|_| anyhow!("the decision round panicked"))
                })
            })?;
            let observer: &mut dyn EpisodeObserver = match recorder.as_deref_mut() {
                Some(r) => r,
                None => &mut nothing,
            };
            apply_round(env, &decisions, policy.last_calls(), &mut goals, &mut result, observer);
        }
        env.plan_commands();
        let commands = env.autopilot_setpoints();
        swarm.command(&commands)?;
        last_sent.clone_from(&commands);
        let sent = Instant::now();
        let late = sent.saturating_duration_since(due - Duration::from_secs_f64(dt)).as_secs_f64();
        max_overrun = max_overrun.max(late);
        if late > 0.5 * dt {
            overruns += 1;
            due = sent + Duration::from_secs_f64(dt);
        }
        // Wait out the step, streaming at least every `stream`.
        loop {
            let now = Instant::now();
            if now >= due {
                break;
            }
            std::thread::sleep((due - now).min(stream));
            if Instant::now() < due {
                swarm.command(&commands)?;
            }
        }
        due += Duration::from_secs_f64(dt);
        let (states, dropped) = swarm.read(&mut ages);
        for (i, reason) in dropped {
            say(&format!(
                "vehicle {i} lost at step {}: {reason}; held and taken out of the swarm",
                env.step_index()
            ));
            env.take_out(i);
            lost.push(LostVehicle { vehicle: i, step: env.step_index(), reason });
        }
        let bodies: Vec<(Vec2, Vec2)> = states.iter().map(|b| (b.position, b.velocity)).collect();
        let out = env.step_reported(pursuer, &bodies);
        ret.push(out.reward, &out.terms);
        if let Some(r) = recorder.as_deref_mut() {
            r.on_step(env, &out);
            let vehicles = swarm.stats(&ages);
            let wall = t0.elapsed().as_secs_f64();
            let overrun = (step_start.elapsed().as_secs_f64() - dt).max(0.0);
            r.link(
                env,
                &LinkMessage {
                    step: env.step_index(),
                    time: env.step_index() as f64 * dt,
                    wall,
                    overrun,
                    vehicles: &vehicles,
                },
            );
        }
        if (0..swarm.len()).all(|i| !swarm.flying(i)) {
            stopped = "every vehicle was lost".into();
            break;
        }
    }
    result.set_return(&ret, env.config());
    result.info = env.info().clone();
    if let Some(r) = recorder.as_deref_mut() {
        r.on_finish(env, &result);
    }
    Ok(SitlReport {
        steps: env.step_index(),
        finished: env.done(),
        stopped,
        vehicles: swarm.stats(&ages),
        lost,
        overruns,
        max_overrun,
        land_failed: Vec::new(),
        result,
    })
}
