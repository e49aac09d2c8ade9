//! Figures of sweeps and training runs, as PNG or SVG (by the file's extension): box plots (one box
//! per arm: quartiles, median, mean, whiskers to the furthest values within 1.5 IQR, the values
//! beyond as circles, and a key saying so) and curves (mean with 95% CI bars against a
//! swept value, or any series of points), written atomically.

use std::path::Path;

use plotters::coord::Shift;
use plotters::prelude::*;

use crate::fsio::write_atomic;

use super::error::RecordError;
use super::plot::compact;
use super::raster::Raster;
use super::render::{FONT, font_ready, write_png};

/// Figure size, in px.
const SIZE: (u32, u32) = (960, 600);

/// The values of one box.
#[derive(Clone, Debug, PartialEq)]
pub struct BoxSeries {
    /// Label under the box.
    pub name: String,
    /// The sample.
    pub values: Vec<f64>,
}

/// One point of a curve with its interval.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct CurvePoint {
    /// x.
    pub x: f64,
    /// The mean (drawn point).
    pub mean: f64,
    /// Lower end of the bar (= mean for none).
    pub low: f64,
    /// Upper end of the bar.
    pub high: f64,
}

/// A named curve.
#[derive(Clone, Debug, PartialEq)]
pub struct CurveSeries {
    /// Legend.
    pub name: String,
    /// Points (sorted by x when drawn).
    pub points: Vec<CurvePoint>,
}

const PALETTE: [RGBColor; 6] = [
    RGBColor(45, 120, 220),
    RGBColor(235, 120, 30),
    RGBColor(40, 160, 80),
    RGBColor(200, 40, 40),
    RGBColor(150, 80, 200),
    RGBColor(90, 90, 90),
];

/// Draws one box per series into `path` (`.png` or `.svg`).
pub fn draw_boxplot(path: &Path, title: &str, y_desc: &str, series: &[BoxSeries]) -> Result<(), RecordError> {
    render(path, &BoxFigure { title, y_desc, series })
}

/// Something drawable on any backend.
trait Figure {
    fn draw<DB: DrawingBackend>(&self, root: &DrawingArea<DB, Shift>) -> Result<(), String>;
}

struct BoxFigure<'a> {
    title: &'a str,
    y_desc: &'a str,
    series: &'a [BoxSeries],
}

impl Figure for BoxFigure<'_> {
    fn draw<DB: DrawingBackend>(&self, root: &DrawingArea<DB, Shift>) -> Result<(), String> {
        let BoxFigure { title, y_desc, series } = *self;
        let text = font_ready();
        let err = |e: DrawingAreaErrorKind<DB::ErrorType>| e.to_string();
        let (lo, hi) = range(series.iter().flat_map(|s| s.values.iter().copied()));
        let n = series.len().max(1) as f64;
        // The key says what each mark is; it gets a strip of its own under the chart.
        let (root, key) =
            root.split_vertically(root.dim_in_pixel().1.saturating_sub(if text { 28 } else { 0 }));
        let mut chart = ChartBuilder::on(&root);
        chart.margin(15).x_label_area_size(if text { 40 } else { 0 }).y_label_area_size(if text {
            80
        } else {
            0
        });
        if text {
            chart.caption(title, (FONT, 22).into_font());
        }
        let mut chart = chart.build_cartesian_2d(-0.5..n - 0.5, lo..hi).map_err(err)?;
        if text {
            let names: Vec<&str> = series.iter().map(|s| s.name.as_str()).collect();
            chart
                .configure_mesh()
                .disable_x_mesh()
                .x_labels(series.len().max(1))
                .y_desc(y_desc)
                .y_label_formatter(&compact)
                .x_label_formatter(&|v: &f64| {
                    let k = v.round();
                    let at = (v - k).abs() < 1e-6 && k >= 0.0;
                    if at {
                        names.get(k as usize).map_or_else(String::new, |s| s.to_string())
                    } else {
                        String::new()
                    }
                })
                .label_style((FONT, 15))
                .draw()
                .map_err(err)?;
        }
        for (k, s) in series.iter().enumerate() {
            let mut v: Vec<f64> = s.values.iter().copied().filter(|v| v.is_finite()).collect();
            if v.is_empty() {
                continue;
            }
            v.sort_by(f64::total_cmp);
            let b = BoxStats::of(&v);
            let c = PALETTE[k % PALETTE.len()];
            let x = k as f64;
            let (half, cap) = (0.18, 0.09);
            let line = |pts: Vec<(f64, f64)>| PathElement::new(pts, c.stroke_width(2));
            let a = chart.plotting_area();
            a.draw(&Rectangle::new([(x - half, b.q1), (x + half, b.q3)], c.mix(0.12).filled()))
                .map_err(err)?;
            a.draw(&Rectangle::new([(x - half, b.q1), (x + half, b.q3)], c.stroke_width(2))).map_err(err)?;
            a.draw(&PathElement::new(vec![(x - half, b.median), (x + half, b.median)], c.stroke_width(3)))
                .map_err(err)?;
            // Both whiskers alike: to the furthest values within 1.5 IQR of the box, with caps.
            for (from, to) in [(b.q3, b.high), (b.q1, b.low)] {
                a.draw(&line(vec![(x, from), (x, to)])).map_err(err)?;
                a.draw(&line(vec![(x - cap, to), (x + cap, to)])).map_err(err)?;
            }
            for &o in v.iter().filter(|&&o| o < b.low || o > b.high) {
                a.draw(&Circle::new((x, o), 3, c.stroke_width(1))).map_err(err)?;
            }
            // The mean, a diamond.
            let d = (hi - lo) * 0.012;
            let w = 0.05;
            let diamond = vec![(x, b.mean + d), (x + w, b.mean), (x, b.mean - d), (x - w, b.mean)];
            a.draw(&Polygon::new(diamond, BLACK.filled())).map_err(err)?;
        }
        if text {
            let key_text = "box: quartiles, bar: median, diamond: mean, whiskers: furthest values within 1.5 IQR, circles: beyond";
            key.draw_text(key_text, &(FONT, 14).into_font().color(&RGBColor(80, 80, 80)), (95, 4))
                .map_err(err)?;
        }
        Ok(())
    }
}

/// The five marks of one box.
#[derive(Clone, Copy, Debug, PartialEq)]
struct BoxStats {
    q1: f64,
    median: f64,
    q3: f64,
    /// The smallest value >= q1 - 1.5 IQR.
    low: f64,
    /// The largest value <= q3 + 1.5 IQR.
    high: f64,
    mean: f64,
}

impl BoxStats {
    /// Of `sorted` (ascending, finite, not empty); quartiles by linear interpolation.
    fn of(sorted: &[f64]) -> Self {
        let q = |p: f64| {
            let h = p * (sorted.len() - 1) as f64;
            let (i, f) = (h.floor() as usize, h - h.floor());
            sorted[i] + f * (sorted[(i + 1).min(sorted.len() - 1)] - sorted[i])
        };
        let (q1, median, q3) = (q(0.25), q(0.5), q(0.75));
        let iqr = q3 - q1;
        let low = sorted.iter().copied().find(|&v| v >= q1 - 1.5 * iqr).unwrap_or(q1);
        let high = sorted.iter().rev().copied().find(|&v| v <= q3 + 1.5 * iqr).unwrap_or(q3);
        let mean = sorted.iter().sum::<f64>() / sorted.len() as f64;
        Self { q1, median, q3, low, high, mean }
    }
}

/// Draws curves (points joined in x order, with vertical interval bars) into `path`.
pub fn draw_curves(
    path: &Path,
    title: &str,
    x_desc: &str,
    y_desc: &str,
    series: &[CurveSeries],
) -> Result<(), RecordError> {
    render(path, &CurveFigure { title, x_desc, y_desc, series })
}

struct CurveFigure<'a> {
    title: &'a str,
    x_desc: &'a str,
    y_desc: &'a str,
    series: &'a [CurveSeries],
}

impl Figure for CurveFigure<'_> {
    fn draw<DB: DrawingBackend>(&self, root: &DrawingArea<DB, Shift>) -> Result<(), String> {
        let CurveFigure { title, x_desc, y_desc, series } = *self;
        let text = font_ready();
        let all = || series.iter().flat_map(|s| s.points.iter());
        let (x0, x1) = range(all().map(|p| p.x));
        let (y0, y1) = range(all().flat_map(|p| [p.low, p.high, p.mean]));
        let mut chart = ChartBuilder::on(root);
        chart.margin(15).x_label_area_size(if text { 40 } else { 0 }).y_label_area_size(if text {
            80
        } else {
            0
        });
        if text {
            chart.caption(title, (FONT, 22).into_font());
        }
        let mut chart = chart.build_cartesian_2d(x0..x1, y0..y1).map_err(|e| e.to_string())?;
        if text {
            chart
                .configure_mesh()
                .x_desc(x_desc)
                .y_desc(y_desc)
                .x_label_formatter(&compact)
                .y_label_formatter(&compact)
                .label_style((FONT, 15))
                .draw()
                .map_err(|e| e.to_string())?;
        }
        for (k, s) in series.iter().enumerate() {
            let color = PALETTE[k % PALETTE.len()];
            let mut pts = s.points.clone();
            pts.sort_by(|a, b| a.x.total_cmp(&b.x));
            let line = chart
                .draw_series(LineSeries::new(pts.iter().map(|p| (p.x, p.mean)), color.stroke_width(2)))
                .map_err(|e| e.to_string())?;
            if text {
                line.label(s.name.clone())
                    .legend(move |(x, y)| PathElement::new(vec![(x, y), (x + 20, y)], color.stroke_width(3)));
            }
            let bars = pts
                .iter()
                .filter(|p| p.high > p.low)
                .map(|p| ErrorBar::new_vertical(p.x, p.low, p.mean, p.high, color.filled(), 8));
            chart.draw_series(bars).map_err(|e| e.to_string())?;
            chart
                .draw_series(pts.iter().map(|p| Circle::new((p.x, p.mean), 4, color.filled())))
                .map_err(|e| e.to_string())?;
        }
        if text && series.len() > 1 {
            chart
                .configure_series_labels()
                .label_font((FONT, 15))
                .background_style(WHITE.mix(0.85))
                .border_style(BLACK)
                .draw()
                .map_err(|e| e.to_string())?;
        }
        Ok(())
    }
}

/// Renders with `draw` on a PNG or SVG backend chosen by the extension of `path`.
fn render(path: &Path, figure: &impl Figure) -> Result<(), RecordError> {
    let fail = |reason: String| RecordError::Render { path: path.to_path_buf(), reason };
    let (w, h) = SIZE;
    match path.extension().and_then(|e| e.to_str()) {
        Some("svg") => {
            let mut svg = String::new();
            {
                let root = SVGBackend::with_string(&mut svg, SIZE).into_drawing_area();
                root.fill(&WHITE).map_err(|e| fail(e.to_string()))?;
                figure.draw(&root).map_err(fail)?;
                root.present().map_err(|e| fail(e.to_string()))?;
            }
            write_atomic(path, svg.as_bytes()).map_err(|e| fail(format!("cannot write: {e}")))
        }
        Some("png") => {
            let mut buf = vec![255u8; w as usize * h as usize * 3];
            {
                let root = Raster(BitMapBackend::with_buffer(&mut buf, SIZE)).into_drawing_area();
                root.fill(&WHITE).map_err(|e| fail(e.to_string()))?;
                figure.draw(&root).map_err(fail)?;
                root.present().map_err(|e| fail(e.to_string()))?;
            }
            write_png(path, SIZE, &buf)
        }
        _ => Err(fail("the figure file must end in .png or .svg".into())),
    }
}

/// A range that holds the finite `values` with 5% room, never empty.
fn range(values: impl Iterator<Item = f64>) -> (f64, f64) {
    let (lo, hi) = values
        .filter(|v| v.is_finite())
        .fold((f64::INFINITY, f64::NEG_INFINITY), |(lo, hi), v| (lo.min(v), hi.max(v)));
    if lo > hi {
        return (0.0, 1.0);
    }
    let pad = ((hi - lo) * 0.05).max(1e-6 * (1.0 + lo.abs()));
    (lo - pad, hi + pad)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn box_marks_by_hand() {
        // 1..=9 and an outlier 40: quartiles by interpolation over 10 values: q1 = 3.25,
        // median 5.5, q3 = 7.75; IQR 4.5, so the whiskers end at 1 and 9 and 40 lies beyond.
        let mut v: Vec<f64> = (1..=9).map(f64::from).collect();
        v.push(40.0);
        let b = BoxStats::of(&v);
        assert_eq!((b.q1, b.median, b.q3), (3.25, 5.5, 7.75));
        assert_eq!((b.low, b.high), (1.0, 9.0));
        assert_eq!(b.mean, 8.5);
        let one = BoxStats::of(&[2.0]);
        assert_eq!((one.q1, one.median, one.q3, one.low, one.high, one.mean), (2.0, 2.0, 2.0, 2.0, 2.0, 2.0));
    }
}
