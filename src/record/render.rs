//! Drawing a log with plotters: arena frames (obstacles, targets sized and coloured by urgency,
//! trails, UAVs coloured by role, the pursuer with its enemy radius) as a GIF or as one PNG per
//! decision round. Every output is written to `NAME.partial` and renamed when complete.
//!
//! Text uses DejaVu Sans, embedded from the `dejavu` crate, so rendering needs no system fonts.

use crate::check::config_section;
use std::fs::{self, File};
use std::io::{BufWriter, Write};
use std::path::{Path, PathBuf};
use std::sync::OnceLock;

use plotters::prelude::*;
use plotters::style::FontStyle;

use crate::decision::Role;
use crate::math::Real;

use crate::env::SwarmEnv;

use super::check::return_per_step;
use super::config::RecordConfig;
use super::encode::{EpisodeEncoder, EpisodeMeta};
use super::error::RecordError;
use super::messages::{AgentState, BodyState, EpisodeMessage, TargetState};
use super::raster::Raster;
use super::reader::EpisodeLog;
use super::scene::{role_name, role_rgb, urgency_rgb};
use super::timeline::{Round, timeline};

/// The font family every drawing uses.
pub(crate) const FONT: &str = "sans-serif";

/// Registers the embedded font once; `false` if it could not be (text is then left out).
pub(crate) fn font_ready() -> bool {
    static READY: OnceLock<bool> = OnceLock::new();
    *READY.get_or_init(|| {
        plotters::style::register_font(FONT, FontStyle::Normal, dejavu::sans::regular()).is_ok()
    })
}

/// Smallest and largest image side accepted, in pixels.
pub const SIZE_RANGE: (u32, u32) = (64, 4096);

config_section! {
    /// How to draw arena frames.
    #[derive(Clone, Copy, Debug, PartialEq)]
    pub struct FrameOptions {
        /// Image size (width, height), in pixels. Default 800 x 800.
        pub size: (u32, u32) = (800, 800),
        /// Steps of trail drawn behind each UAV. Default (10 s at dt = 0.1 s).
        pub trail: usize = 100,
        /// GIF only: steps between two frames.
        pub every: usize = 10,
        /// GIF only: playback speed relative to simulated time.
        pub speed: f64 = 10.0,
    }
}

/// Checks an image size against [`SIZE_RANGE`].
pub fn check_size(size: (u32, u32)) -> Result<(), String> {
    let (lo, hi) = SIZE_RANGE;
    if (lo..=hi).contains(&size.0) && (lo..=hi).contains(&size.1) {
        Ok(())
    } else {
        Err(format!("image size {}x{} is outside [{lo}, {hi}] pixels per side", size.0, size.1))
    }
}

/// The swarm at step `step` (0 = before the first step), if the log has it.
fn snapshot(log: &EpisodeLog, step: usize) -> Option<(&[AgentState], BodyState, &[TargetState])> {
    if step == 0 {
        let s = &log.start;
        return Some((&s.initial_agents, s.initial_pursuer, &s.initial_targets));
    }
    log.states.get(step - 1).map(|s| (s.agents.as_slice(), s.pursuer, s.targets.as_slice()))
}

/// Every agent's role after rounds `..=last` (all `None` before the first round).
fn roles_after(rounds: &[Round], agents: usize, last: Option<usize>) -> Vec<Option<Role>> {
    let mut roles = vec![None; agents];
    for r in rounds.iter().take(last.map_or(0, |l| l + 1)) {
        for m in &r.moves {
            if let Some(slot) = roles.get_mut(m.agent) {
                *slot = Some(m.role);
            }
        }
    }
    roles
}

/// The last round in force for the state after step `step`: the last one taken before it (the
/// first one for step 0, which shows the first assignment).
fn round_at(rounds: &[Round], step: usize) -> Option<usize> {
    rounds.iter().rposition(|r| r.step < step).or((!rounds.is_empty() && step == 0).then_some(0))
}

fn rgb(c: [u8; 3]) -> RGBColor {
    RGBColor(c[0], c[1], c[2])
}

fn draw_err(path: &Path) -> impl Fn(String) -> RecordError + '_ {
    move |reason| RecordError::Render { path: path.to_path_buf(), reason }
}

/// Radius of a target's disc at urgency 1, in m (it shrinks linearly with the urgency).
const URGENT_DISC: Real = 1.2;

/// The circle of `radius` about `c` as a closed path, cut at the arena's walls (points outside
/// [-hw, hw]^2 move onto the nearest wall, which traces the circle's intersection with the
/// arena, so nothing is drawn outside it).
fn clipped_circle(c: (Real, Real), radius: Real, hw: Real) -> Vec<(Real, Real)> {
    (0..=72)
        .map(|k| {
            let a = k as Real * std::f64::consts::TAU / 72.0;
            ((c.0 + radius * a.cos()).clamp(-hw, hw), (c.1 + radius * a.sin()).clamp(-hw, hw))
        })
        .collect()
}

/// Draws the arena at `step` into an RGB buffer of `opts.size`. `goals` overrides the goals
/// drawn as lines (a decision frame shows the new ones).
fn draw_frame(
    log: &EpisodeLog,
    step: usize,
    roles: &[Option<Role>],
    goals: Option<&[usize]>,
    opts: &FrameOptions,
    now: Option<(usize, Real)>,
) -> Result<Vec<u8>, String> {
    let (w, h) = opts.size;
    let mut buf = vec![255u8; w as usize * h as usize * 3];
    let start = &log.start;
    let (agents, pursuer, targets) =
        snapshot(log, step).ok_or_else(|| format!("step {step} is not in the log"))?;
    let text = font_ready();
    {
        let root = Raster(BitMapBackend::with_buffer(&mut buf, (w, h))).into_drawing_area();
        let e = |e: DrawingAreaErrorKind<_>| e.to_string();
        let title_h = if text { (h / 16).clamp(18, 40) } else { 0 };
        let legend_h = title_h;
        let (title_area, rest) = root.split_vertically(title_h);
        let (body, legend_area) = rest.split_vertically(h - title_h - legend_h);
        let (bw, bh) = body.dim_in_pixel();
        let side = bw.min(bh).saturating_sub(8).max(16);
        let (mx, my) = ((bw - side.min(bw)) / 2, (bh - side.min(bh)) / 2);
        let square = body.margin(my, bh - side - my, mx, bw - side - mx);
        let hw = start.half_width;
        let px = |m: Real| (m * side as Real / (2.0 * hw)).round() as i32;
        let chart = ChartBuilder::on(&square).build_cartesian_2d(-hw..hw, -hw..hw).map_err(e)?;
        let plot = chart.plotting_area();
        plot.draw(&Rectangle::new([(-hw, -hw), (hw, hw)], RGBColor(90, 90, 90).stroke_width(2)))
            .map_err(e)?;

        let small = (side / 60).clamp(9, 16);
        for (g, p) in start.goal_points.iter().enumerate() {
            plot.draw(&Cross::new((p.x, p.y), 4, RGBColor(170, 170, 170).stroke_width(1))).map_err(e)?;
            if text {
                let c = RGBColor(150, 150, 150);
                let st = TextStyle::from((FONT, small).into_font()).color(&c);
                plot.draw(&Text::new(format!("g{g}"), (p.x + 0.25, p.y - 0.25), st)).map_err(e)?;
            }
        }
        for t in targets {
            let c = rgb(urgency_rgb(t.urgency));
            // The cover zone as a thin outline, a disc that shrinks with the urgency, both cut at
            // the walls; the urgency label sits outside the largest formation's ring.
            let zone = clipped_circle((t.x, t.y), start.cover_radius, hw);
            plot.draw(&PathElement::new(zone, c.mix(0.5).stroke_width(1))).map_err(e)?;
            let disc = clipped_circle((t.x, t.y), URGENT_DISC * t.urgency.clamp(0.05, 1.0), hw);
            plot.draw(&Polygon::new(disc.clone(), c.mix(0.25).filled())).map_err(e)?;
            plot.draw(&PathElement::new(disc, c.stroke_width(2))).map_err(e)?;
            if text {
                let st = TextStyle::from((FONT, small + 2).into_font()).color(&c);
                let dx = if t.x > hw * 0.5 { -2.9 } else { 1.6 };
                let dy = if t.y > hw * 0.7 { -1.9 } else { 1.6 };
                plot.draw(&Text::new(format!("{:.2}", t.urgency), (t.x + dx, t.y + dy), st)).map_err(e)?;
            }
        }
        for o in &start.obstacles {
            plot.draw(&Circle::new(
                (o.center.x, o.center.y),
                px(o.radius).max(2),
                RGBColor(100, 100, 100).filled(),
            ))
            .map_err(e)?;
        }
        if start.pursuer_active {
            let p = pursuer;
            let reach = clipped_circle((p.x, p.y), start.enemy_radius, hw);
            plot.draw(&Polygon::new(reach.clone(), RGBColor(200, 40, 40).mix(0.08).filled())).map_err(e)?;
            plot.draw(&PathElement::new(reach, RGBColor(200, 40, 40).mix(0.6).stroke_width(1))).map_err(e)?;
        }
        // Trails: the last `trail` positions of each UAV.
        let first = step.saturating_sub(opts.trail);
        for (i, role) in roles.iter().enumerate() {
            let c = rgb(role_rgb(*role));
            let pts: Vec<(Real, Real)> = (first..=step)
                .filter_map(|s| snapshot(log, s).and_then(|(a, _, _)| a.get(i)).map(|a| (a.x, a.y)))
                .collect();
            if pts.len() > 1 {
                plot.draw(&PathElement::new(pts, c.mix(0.55).stroke_width(2))).map_err(e)?;
            }
        }
        let shown_goals: Vec<usize> =
            goals.map_or_else(|| agents.iter().map(|a| a.goal).collect(), <[usize]>::to_vec);
        for (i, a) in agents.iter().enumerate() {
            let c = rgb(role_rgb(roles.get(i).copied().flatten()));
            if let Some(g) = shown_goals.get(i).and_then(|&g| start.goal_points.get(g)) {
                plot.draw(&PathElement::new(vec![(a.x, a.y), (g.x, g.y)], c.mix(0.25).stroke_width(1)))
                    .map_err(e)?;
            }
        }
        let ur = px(start.uav_radius).max(4);
        for (i, a) in agents.iter().enumerate() {
            let c = rgb(role_rgb(roles.get(i).copied().flatten()));
            plot.draw(&Circle::new((a.x, a.y), ur, c.filled())).map_err(e)?;
            plot.draw(&Circle::new((a.x, a.y), ur, BLACK.stroke_width(1))).map_err(e)?;
            if text {
                let st = TextStyle::from((FONT, small).into_font()).color(&BLACK);
                plot.draw(&Text::new(format!("{i}"), (a.x + 0.2, a.y + 0.2), st)).map_err(e)?;
            }
        }
        if start.pursuer_active {
            let p = pursuer;
            plot.draw(&Circle::new(
                (p.x, p.y),
                px(start.pursuer_radius).max(5),
                RGBColor(25, 25, 25).filled(),
            ))
            .map_err(e)?;
        }
        if text {
            // + 0.0 turns the empty sum, -0.0, into 0.
            let (shown, reward) = now.unwrap_or_else(|| {
                let sum: Real = log.states.iter().take(step).map(|s| s.reward.total).sum::<Real>();
                (step, sum * return_per_step(log) + 0.0)
            });
            let title = format!(
                "seed {}  step {shown}/{}  t {:.1} s  return {reward:.1}",
                start.seed,
                start.steps,
                shown as Real * start.dt
            );
            let ts = TextStyle::from((FONT, title_h * 6 / 10).into_font()).color(&BLACK);
            title_area.draw_text(&title, &ts, (8, (title_h / 5) as i32)).map_err(e)?;
            let ls = TextStyle::from((FONT, legend_h * 5 / 10).into_font()).color(&BLACK);
            let mut x = 8i32;
            let step_w = (w as i32 / 5).max(60);
            for role in
                [Some(Role::Commander), Some(Role::Coordinator), Some(Role::Executor), Some(Role::Decoy)]
            {
                let y = (legend_h / 2) as i32;
                legend_area.draw(&Circle::new((x + 6, y), 6, rgb(role_rgb(role)).filled())).map_err(e)?;
                legend_area
                    .draw_text(role_name(role), &ls, (x + 16, y - (legend_h / 4) as i32))
                    .map_err(e)?;
                x += step_w;
            }
            legend_area
                .draw(&Circle::new((x + 6, (legend_h / 2) as i32), 6, RGBColor(25, 25, 25).filled()))
                .map_err(e)?;
            legend_area.draw_text("pursuer", &ls, (x + 16, (legend_h / 4) as i32)).map_err(e)?;
        }
        root.present().map_err(e)?;
    }
    Ok(buf)
}

/// Draws `env` as it is now (no trail; `roles` colour the UAVs, `None` for none), titled with
/// its step and `episode_return`: an RGB buffer of `size` (width x height x 3 bytes), the frame
/// of a live environment (the Python binding's `render()`).
pub fn render_env(
    env: &SwarmEnv,
    roles: &[Option<Role>],
    episode_return: Real,
    size: (u32, u32),
) -> Result<Vec<u8>, RecordError> {
    check_size(size).map_err(RecordError::Frame)?;
    let mut enc = EpisodeEncoder::new(RecordConfig::default());
    let meta = EpisodeMeta { seed: env.seed(), ..EpisodeMeta::default() };
    // The start message of the present state: its "initial" bodies are where they are now.
    let start = match serde_json::from_slice(enc.start(env, &meta)?)? {
        EpisodeMessage::Start(start) => *start,
        EpisodeMessage::End(_) => return Err(RecordError::Frame("no start message".into())),
    };
    let log = EpisodeLog {
        path: PathBuf::new(),
        size: 0,
        channels: Vec::new(),
        start,
        states: Vec::new(),
        decisions: Vec::new(),
        scenes: 0,
        end: None,
        stop: None,
    };
    let opts = FrameOptions { size, trail: 0, ..FrameOptions::default() };
    draw_frame(&log, 0, roles, None, &opts, Some((env.step_index(), episode_return)))
        .map_err(RecordError::Frame)
}

/// Writes through `NAME.partial`, then renames to `path`.
fn write_atomically(
    path: &Path,
    write: impl FnOnce(BufWriter<File>) -> Result<(), String>,
) -> Result<(), RecordError> {
    let partial = super::writer::partial_path(path);
    let io = |error| RecordError::Io { path: partial.clone(), error };
    if let Some(dir) = path.parent().filter(|d| !d.as_os_str().is_empty()) {
        fs::create_dir_all(dir).map_err(|error| RecordError::Io { path: dir.to_path_buf(), error })?;
    }
    let file = File::create(&partial).map_err(io)?;
    let done = write(BufWriter::new(file)).map_err(draw_err(path));
    if done.is_err() {
        let _ = fs::remove_file(&partial);
        return done;
    }
    fs::rename(&partial, path).map_err(|error| RecordError::Io { path: path.to_path_buf(), error })
}

fn encode_png(mut out: impl Write, (w, h): (u32, u32), rgb: &[u8]) -> Result<(), String> {
    let mut enc = png::Encoder::new(&mut out, w, h);
    enc.set_color(png::ColorType::Rgb);
    enc.set_depth(png::BitDepth::Eight);
    let mut writer = enc.write_header().map_err(|e| e.to_string())?;
    writer.write_image_data(rgb).map_err(|e| e.to_string())?;
    writer.finish().map_err(|e| e.to_string())?;
    out.flush().map_err(|e| e.to_string())
}

/// Writes an RGB buffer of `size` as a PNG at `path` (atomically).
pub(crate) fn write_png(path: &Path, size: (u32, u32), rgb: &[u8]) -> Result<(), RecordError> {
    write_atomically(path, |out| encode_png(out, size, rgb))
}

/// Renders the log as an animated GIF: a frame every `opts.every` steps (and the last step),
/// played at `opts.speed` times simulated time. Returns the number of frames.
pub fn render_gif(log: &EpisodeLog, path: &Path, opts: &FrameOptions) -> Result<usize, RecordError> {
    check_size(opts.size).map_err(draw_err(path))?;
    let rounds = timeline(log);
    let last = log.states.len();
    let every = opts.every.max(1);
    let mut steps: Vec<usize> = (0..=last).step_by(every).collect();
    if steps.last() != Some(&last) {
        steps.push(last);
    }
    let speed = if opts.speed.is_finite() && opts.speed > 0.0 { opts.speed } else { 1.0 };
    let delay = (every as Real * log.start.dt * 100.0 / speed).round().clamp(2.0, 6000.0) as u16;
    let (w, h) = opts.size;
    let (gw, gh) = (w as u16, h as u16);
    write_atomically(path, |out| {
        let mut enc = gif::Encoder::new(out, gw, gh, &[]).map_err(|e| e.to_string())?;
        enc.set_repeat(gif::Repeat::Infinite).map_err(|e| e.to_string())?;
        for &s in &steps {
            let roles = roles_after(&rounds, log.start.agents, round_at(&rounds, s));
            let rgb = draw_frame(log, s, &roles, None, opts, None)?;
            let mut frame = gif::Frame::from_rgb_speed(gw, gh, &rgb, 20);
            frame.delay = delay;
            enc.write_frame(&frame).map_err(|e| e.to_string())?;
        }
        let mut out = enc.into_inner().map_err(|e| e.to_string())?;
        out.flush().map_err(|e| e.to_string())
    })?;
    Ok(steps.len())
}

/// Renders one PNG per decision round into `dir` (`decision-000-step-0000.png`, ...), each at the
/// moment of the decision with lines to the new goals. Returns the files written.
pub fn render_frames(log: &EpisodeLog, dir: &Path, opts: &FrameOptions) -> Result<Vec<PathBuf>, RecordError> {
    check_size(opts.size).map_err(draw_err(dir))?;
    fs::create_dir_all(dir).map_err(|error| RecordError::Io { path: dir.to_path_buf(), error })?;
    let rounds = timeline(log);
    let mut files = Vec::new();
    for (k, r) in rounds.iter().enumerate().filter(|(_, r)| snapshot(log, r.step).is_some()) {
        let goals: Vec<usize> = r.moves.iter().map(|m| m.goal).collect();
        let path = dir.join(format!("decision-{:03}-step-{:04}.png", r.round, r.step));
        let roles = roles_after(&rounds, log.start.agents, Some(k));
        let rgb = draw_frame(log, r.step, &roles, Some(&goals), opts, None).map_err(draw_err(&path))?;
        write_png(&path, opts.size, &rgb)?;
        files.push(path);
    }
    Ok(files)
}
