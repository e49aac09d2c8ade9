//! `rally replay FILE...`: read episode logs back, print each one's per-decision timeline and
//! totals, re-check the totals against `/state`, and optionally draw the episode (`--render`
//! GIF, `--frames` PNG per decision) and its reward components (`--plot`).
//!
//! A file that cannot be replayed (empty, not MCAP, another program's MCAP, malformed, or
//! totals that do not add up) is a one-line error naming it and exit code 2; a truncated rally
//! log is replayed as far as it reads, with a note saying where it stops.

use std::io::{self, Write};
use std::path::PathBuf;

use anyhow::{Context, bail};
use clap::Args;
use serde_json::json;

use crate::record::{EpisodeLog, FrameOptions, Replay, check_size, plot_rewards, render_frames, render_gif};

/// An image size, `WIDTHxHEIGHT` in pixels.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct Size(pub u32, pub u32);

/// Parses `WIDTHxHEIGHT` (e.g. `800x600`), each side within [`crate::record::SIZE_RANGE`].
fn parse_size(s: &str) -> Result<Size, String> {
    let (w, h) =
        s.split_once(['x', 'X']).ok_or_else(|| format!("`{s}` is not WIDTHxHEIGHT, e.g. 800x800"))?;
    let side =
        |v: &str| v.trim().parse::<u32>().map_err(|_| format!("`{s}` is not WIDTHxHEIGHT, e.g. 800x800"));
    let size = (side(w)?, side(h)?);
    check_size(size)?;
    Ok(Size(size.0, size.1))
}

fn positive(s: &str) -> Result<usize, String> {
    match s.trim().parse::<usize>() {
        Ok(0) | Err(_) => Err(format!("`{s}` is not a whole number of at least 1")),
        Ok(n) => Ok(n),
    }
}

fn speed(s: &str) -> Result<f64, String> {
    match s.trim().parse::<f64>() {
        Ok(v) if v.is_finite() && v > 0.0 => Ok(v),
        _ => Err(format!("`{s}` is not a positive number")),
    }
}

/// `rally replay`: print, check and draw episode logs.
#[derive(Clone, Debug, Args)]
pub struct ReplayArgs {
    /// Episode logs (.mcap, as `rally eval --record` writes them; a `.mcap.partial` file of an
    /// interrupted run replays as far as it reads).
    #[arg(required = true, value_name = "FILE")]
    pub files: Vec<PathBuf>,
    /// Print the replays as JSON instead of text: an array with one object per FILE.
    #[arg(long)]
    pub json: bool,
    /// Draw the episode as an animated GIF (one FILE only).
    #[arg(long, value_name = "OUT.gif")]
    pub render: Option<PathBuf>,
    /// Draw one PNG per decision round into DIR (one FILE only).
    #[arg(long, value_name = "DIR")]
    pub frames: Option<PathBuf>,
    /// Plot the reward components over time as a PNG (one FILE only).
    #[arg(long, value_name = "OUT.png")]
    pub plot: Option<PathBuf>,
    /// Size of the GIF and of the frames, WIDTHxHEIGHT in pixels.
    #[arg(long, value_name = "WxH", default_value = "800x800", value_parser = parse_size)]
    pub size: Size,
    /// Size of the reward plot, WIDTHxHEIGHT in pixels.
    #[arg(long, value_name = "WxH", default_value = "1000x600", value_parser = parse_size)]
    pub plot_size: Size,
    /// GIF: steps between two frames.
    #[arg(long, value_name = "STEPS", default_value_t = 10, value_parser = positive)]
    pub every: usize,
    /// GIF: playback speed, in multiples of simulated time.
    #[arg(long, value_name = "X", default_value_t = 10.0, value_parser = speed)]
    pub speed: f64,
    /// Steps of trail drawn behind each UAV.
    #[arg(long, value_name = "STEPS", default_value_t = 100)]
    pub trail: usize,
}

/// Runs `rally replay`.
pub fn run(args: ReplayArgs) -> anyhow::Result<()> {
    let drawing = args.render.is_some() || args.frames.is_some() || args.plot.is_some();
    if drawing && args.files.len() != 1 {
        bail!(
            "--render, --frames and --plot draw one episode: give exactly one FILE (got {})",
            args.files.len()
        );
    }
    let single = args.files.len() == 1;
    let mut out = io::stdout().lock();
    let mut err = io::stderr().lock();
    let mut json_items = Vec::new();
    let mut failed = Vec::new();
    for file in &args.files {
        let log = match EpisodeLog::read(file) {
            Ok(log) => log,
            Err(e) if single => return Err(e.into()),
            Err(e) => {
                let _ = writeln!(err, "rally: {}", crate::check::one_line(&e.to_string()));
                json_items.push(
                    json!({ "file": file.display().to_string(), "error": crate::check::one_line(&e.to_string()) }),
                );
                failed.push(file.display().to_string());
                continue;
            }
        };
        let replay = Replay::of(&log);
        if args.json {
            json_items.push(serde_json::to_value(&replay).context("cannot serialise the replay")?);
        } else {
            out.write_all(replay.render_text(&log).as_bytes()).context("cannot write to stdout")?;
            if !single {
                out.write_all(b"\n").context("cannot write to stdout")?;
            }
        }
        if let Some(t) = &replay.truncated {
            let _ = writeln!(err, "rally: warning: {}", replay.truncation_text(t));
        }
        if drawing {
            draw(&args, &log, &mut err)?;
        }
        if !replay.check.ok() {
            let msg = format!("{}: {}", replay.file, replay.check_line().trim_start_matches("check: "));
            if single {
                flush_json(&mut out, args.json, &json_items)?;
                bail!(msg);
            }
            let _ = writeln!(err, "rally: {msg}");
            failed.push(replay.file.clone());
        }
    }
    flush_json(&mut out, args.json, &json_items)?;
    out.flush().context("cannot write to stdout")?;
    if !failed.is_empty() {
        bail!("{} of {} files could not be replayed: {}", failed.len(), args.files.len(), failed.join(", "));
    }
    Ok(())
}

fn flush_json(out: &mut impl Write, json: bool, items: &[serde_json::Value]) -> anyhow::Result<()> {
    if json {
        let text = serde_json::to_string_pretty(items).context("cannot serialise the replay")?;
        writeln!(out, "{text}").context("cannot write to stdout")?;
    }
    Ok(())
}

fn draw(args: &ReplayArgs, log: &EpisodeLog, err: &mut impl Write) -> anyhow::Result<()> {
    let opts = FrameOptions {
        size: (args.size.0, args.size.1),
        trail: args.trail,
        every: args.every,
        speed: args.speed,
    };
    if let Some(path) = &args.render {
        let frames = render_gif(log, path, &opts)?;
        let _ = writeln!(
            err,
            "replay: wrote {} ({frames} frames, {}x{})",
            path.display(),
            opts.size.0,
            opts.size.1
        );
    }
    if let Some(dir) = &args.frames {
        let files = render_frames(log, dir, &opts)?;
        let _ = writeln!(err, "replay: wrote {} decision frames to {}", files.len(), dir.display());
    }
    if let Some(path) = &args.plot {
        plot_rewards(log, path, (args.plot_size.0, args.plot_size.1))?;
        let _ = writeln!(err, "replay: wrote {}", path.display());
    }
    Ok(())
}
