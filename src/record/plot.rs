//! `--plot`: the reward components over time, from `/state`. The top panel has each weighted
//! component per step (-wf F, -wn N, +wc C, -we E, -wk K) and their sum R, with the legend in a
//! column of its own beside the data; the bottom panel has the episode return so far as the run's
//! `reward.episode_return` adds it up (by default the step sum over the decision interval, which
//! equals the sum of the windows' mean steps at every window's end), so it ends at the episode's
//! `reward` and one picture shows what dominates the reward and when.

use std::path::Path;

use plotters::prelude::*;
use plotters::style::text_anchor::{HPos, Pos, VPos};

use crate::math::Real;

use super::check::return_per_step;
use super::error::RecordError;
use super::raster::Raster;
use super::reader::EpisodeLog;
use super::render::{FONT, check_size, font_ready, write_png};

/// One plotted series: its legend, colour and values per step.
struct Series {
    name: String,
    color: RGBColor,
    values: Vec<Real>,
}

fn series(log: &EpisodeLog) -> Vec<Series> {
    let w = &log.start.weights;
    let pick = |f: fn(&super::messages::StepReward) -> Real, k: Real| -> Vec<Real> {
        log.states.iter().map(|s| k * f(&s.reward)).collect()
    };
    vec![
        Series {
            name: format!("-{} x F (formation)", w.formation),
            color: RGBColor(45, 120, 220),
            values: pick(|r| r.formation, -w.formation),
        },
        Series {
            name: format!("-{} x N (navigation)", w.navigation),
            color: RGBColor(235, 160, 30),
            values: pick(|r| r.navigation, -w.navigation),
        },
        Series {
            name: format!("+{} x C (completion)", w.completion),
            color: RGBColor(40, 160, 80),
            values: pick(|r| r.completion, w.completion),
        },
        Series {
            name: format!("-{} x E (enemy)", w.enemy),
            color: RGBColor(200, 40, 40),
            values: pick(|r| r.enemy, -w.enemy),
        },
        Series {
            name: format!("-{} x K (collision)", w.collision),
            color: RGBColor(150, 80, 200),
            values: pick(|r| r.collision, -w.collision),
        },
        Series { name: "R (total)".to_string(), color: RGBColor(20, 20, 20), values: pick(|r| r.total, 1.0) },
    ]
}

/// A short axis label: `-250k`, `1.5M`, `-400`, `0.25`.
pub(crate) fn compact(v: &Real) -> String {
    let a = v.abs();
    if a >= 1e6 {
        format!("{:.1}M", v / 1e6)
    } else if a >= 1e4 {
        format!("{:.0}k", v / 1e3)
    } else if a >= 10.0 || *v == 0.0 {
        format!("{v:.0}")
    } else {
        format!("{v:.2}")
    }
}

/// A y range that holds `values` with a little room, never empty.
fn range(values: impl Iterator<Item = Real>) -> (Real, Real) {
    let (lo, hi) =
        values.filter(|v| v.is_finite()).fold((0.0f64, 0.0f64), |(lo, hi), v| (lo.min(v), hi.max(v)));
    let pad = ((hi - lo) * 0.05).max(1e-6);
    (lo - pad, hi + pad)
}

/// Plots the reward components of `log` over time into a PNG of `size` at `path` (atomically).
pub fn plot_rewards(log: &EpisodeLog, path: &Path, size: (u32, u32)) -> Result<(), RecordError> {
    let fail = |reason: String| RecordError::Render { path: path.to_path_buf(), reason };
    check_size(size).map_err(fail)?;
    if log.states.is_empty() {
        return Err(fail("the log has no /state messages to plot".into()));
    }
    let text = font_ready();
    let (w, h) = size;
    let mut buf = vec![255u8; w as usize * h as usize * 3];
    let all = series(log);
    let dt = log.start.dt;
    let t_end = log.states.len() as Real * dt;
    let per = return_per_step(log);
    let mut sum = 0.0;
    let cumulative: Vec<Real> = log
        .states
        .iter()
        .map(|s| {
            sum += s.reward.total;
            sum * per
        })
        .collect();
    {
        let root = Raster(BitMapBackend::with_buffer(&mut buf, (w, h))).into_drawing_area();
        let e = |e: DrawingAreaErrorKind<_>| fail(e.to_string());
        root.fill(&WHITE).map_err(e)?;
        let (top, bottom) = root.split_vertically(h * 65 / 100);
        // The legend gets a column of its own, so it never hides the data.
        let legend_w = if text { (w / 5).clamp(150, 260) } else { 0 };
        let (top, legend) = top.split_horizontally(w - legend_w);
        let (bottom, _) = bottom.split_horizontally(w - legend_w);
        let font = |px: u32| (FONT, px).into_font();
        let label_px = (h / 50).clamp(10, 18);
        let area = if text { (h / 14).clamp(24, 60) } else { 0 };

        let (lo, hi) = range(all.iter().flat_map(|s| s.values.iter().copied()));
        let mut chart = ChartBuilder::on(&top);
        chart.margin(10).x_label_area_size(area).y_label_area_size(area + 20);
        if text {
            chart.caption(format!("reward per step, seed {}", log.start.seed), font(label_px + 4));
        }
        let mut chart = chart.build_cartesian_2d(0.0..t_end, lo..hi).map_err(e)?;
        if text {
            chart
                .configure_mesh()
                .x_desc("t (s)")
                .y_desc("weighted term per step")
                .y_label_formatter(&compact)
                .label_style(font(label_px))
                .draw()
                .map_err(e)?;
        }
        for s in &all {
            let points = s.values.iter().enumerate().map(|(k, &v)| ((k + 1) as Real * dt, v));
            chart.draw_series(LineSeries::new(points, s.color.stroke_width(2))).map_err(e)?;
        }
        if text {
            let row = (label_px * 2) as i32;
            let y0 = (area as i32).max(row);
            for (k, s) in all.iter().enumerate() {
                let y = y0 + k as i32 * row;
                legend.draw(&PathElement::new(vec![(4, y), (26, y)], s.color.stroke_width(3))).map_err(e)?;
                let style = font(label_px).into_text_style(&legend).pos(Pos::new(HPos::Left, VPos::Center));
                legend.draw(&Text::new(s.name.clone(), (32, y), style)).map_err(e)?;
            }
        }

        let (lo, hi) = range(cumulative.iter().copied());
        let mut chart = ChartBuilder::on(&bottom);
        chart.margin(10).x_label_area_size(area).y_label_area_size(area + 20);
        let mut chart = chart.build_cartesian_2d(0.0..t_end, lo..hi).map_err(e)?;
        if text {
            chart
                .configure_mesh()
                .x_desc("t (s)")
                .y_desc("episode return so far")
                .y_label_formatter(&compact)
                .label_style(font(label_px))
                .draw()
                .map_err(e)?;
        }
        let points = cumulative.iter().enumerate().map(|(k, &v)| ((k + 1) as Real * dt, v));
        chart.draw_series(LineSeries::new(points, BLACK.stroke_width(2))).map_err(e)?;
        root.present().map_err(e)?;
    }
    write_png(path, size, &buf)
}
