//! Figures of sweeps and training runs, as PNG or SVG (by the file's extension): box plots (one box
//! per arm: median, quartiles, whiskers at 1.5 IQR) and curves (mean with 95% CI bars against a
//! swept value, or any series of points), written atomically.

use std::path::Path;

use plotters::coord::Shift;
use plotters::prelude::*;

use crate::fsio::write_atomic;

use super::error::RecordError;
use super::plot::compact;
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
        let names: Vec<String> = series.iter().map(|s| s.name.clone()).collect();
        let (lo, hi) = range(series.iter().flat_map(|s| s.values.iter().copied()));
        let mut chart = ChartBuilder::on(root);
        chart.margin(15).x_label_area_size(if text { 40 } else { 0 }).y_label_area_size(if text {
            80
        } else {
            0
        });
        if text {
            chart.caption(title, (FONT, 22).into_font());
        }
        let mut chart = chart
            .build_cartesian_2d(names[..].into_segmented(), lo as f32..hi as f32)
            .map_err(|e| e.to_string())?;
        if text {
            chart
                .configure_mesh()
                .disable_x_mesh()
                .y_desc(y_desc)
                .y_label_formatter(&|v: &f32| compact(&f64::from(*v)))
                .x_label_formatter(&|v: &SegmentValue<&String>| match v {
                    SegmentValue::CenterOf(s) => s.to_string(),
                    _ => String::new(),
                })
                .label_style((FONT, 15))
                .draw()
                .map_err(|e| e.to_string())?;
        }
        for (k, s) in series.iter().enumerate() {
            let finite: Vec<f64> = s.values.iter().copied().filter(|v| v.is_finite()).collect();
            if finite.is_empty() {
                continue;
            }
            let q = Quartiles::new(&finite);
            let color = PALETTE[k % PALETTE.len()];
            let boxed = Boxplot::new_vertical(SegmentValue::CenterOf(&names[k]), &q)
                .width(40)
                .style(color.stroke_width(2));
            chart.draw_series(std::iter::once(boxed)).map_err(|e| e.to_string())?;
        }
        Ok(())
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
                let root = BitMapBackend::with_buffer(&mut buf, SIZE).into_drawing_area();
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
