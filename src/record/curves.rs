//! Learning curves: named (x, y) series as lines in one PNG (training metrics of `train-rmix`,
//! RMIX vs VDN convergence), with the same fonts and atomic PNG writing as the episode plots.

use std::path::Path;

use plotters::prelude::*;

use super::error::RecordError;
use super::raster::Raster;
use super::render::{FONT, check_size, font_ready, write_png};

/// One line of a [`plot_curves`] chart.
#[derive(Clone, Debug, PartialEq)]
pub struct Curve {
    /// Legend.
    pub name: String,
    /// Points in x order.
    pub points: Vec<(f64, f64)>,
}

const COLORS: [RGBColor; 6] = [
    RGBColor(45, 120, 220),
    RGBColor(200, 40, 40),
    RGBColor(40, 160, 80),
    RGBColor(235, 160, 30),
    RGBColor(150, 80, 200),
    RGBColor(20, 20, 20),
];

/// Draws `curves` into a PNG of `size` at `path` (atomically); panels are stacked, one per
/// `(title, y label, curves)` entry, sharing the x label.
pub fn plot_curves(
    path: &Path,
    x_desc: &str,
    panels: &[(String, String, Vec<Curve>)],
    size: (u32, u32),
) -> Result<(), RecordError> {
    let fail = |reason: String| RecordError::Render { path: path.to_path_buf(), reason };
    check_size(size).map_err(fail)?;
    if panels.is_empty() {
        return Err(fail("nothing to plot".into()));
    }
    let text = font_ready();
    let (w, h) = size;
    let mut buf = vec![255u8; w as usize * h as usize * 3];
    {
        let root = Raster(BitMapBackend::with_buffer(&mut buf, (w, h))).into_drawing_area();
        let e = |e: DrawingAreaErrorKind<_>| fail(e.to_string());
        root.fill(&WHITE).map_err(e)?;
        let font = |px: u32| (FONT, px).into_font();
        let label_px = (h / (25 * panels.len() as u32).max(1)).clamp(10, 16);
        let area = if text { (h / (8 * panels.len() as u32)).clamp(24, 50) } else { 0 };
        for (panel, (title, y_desc, curves)) in root.split_evenly((panels.len(), 1)).iter().zip(panels) {
            let all =
                || curves.iter().flat_map(|c| c.points.iter()).filter(|p| p.0.is_finite() && p.1.is_finite());
            let (x0, x1) =
                all().fold((f64::INFINITY, f64::NEG_INFINITY), |(a, b), p| (a.min(p.0), b.max(p.0)));
            let (y0, y1) =
                all().fold((f64::INFINITY, f64::NEG_INFINITY), |(a, b), p| (a.min(p.1), b.max(p.1)));
            let (x0, x1) = if x0 < x1 { (x0, x1) } else { (0.0, 1.0) };
            let (y0, y1) = if y0 < y1 {
                (y0, y1)
            } else if y0.is_finite() {
                (y0 - 1.0, y0 + 1.0)
            } else {
                (0.0, 1.0)
            };
            let pad = (y1 - y0) * 0.05;
            let mut chart = ChartBuilder::on(panel);
            chart.margin(10).x_label_area_size(area).y_label_area_size(area + 25);
            if text {
                chart.caption(title, font(label_px + 3));
            }
            let mut chart = chart.build_cartesian_2d(x0..x1, (y0 - pad)..(y1 + pad)).map_err(e)?;
            if text {
                chart
                    .configure_mesh()
                    .x_desc(x_desc)
                    .y_desc(y_desc.as_str())
                    .label_style(font(label_px))
                    .draw()
                    .map_err(e)?;
            }
            for (k, c) in curves.iter().enumerate() {
                let color = COLORS[k % COLORS.len()];
                let pts: Vec<(f64, f64)> =
                    c.points.iter().copied().filter(|p| p.0.is_finite() && p.1.is_finite()).collect();
                let drawn = chart.draw_series(LineSeries::new(pts, color.stroke_width(2))).map_err(e)?;
                if text {
                    drawn.label(c.name.clone()).legend(move |(x, y)| {
                        PathElement::new(vec![(x, y), (x + 20, y)], color.stroke_width(3))
                    });
                }
            }
            if text && curves.iter().any(|c| !c.name.is_empty()) {
                chart
                    .configure_series_labels()
                    .label_font(font(label_px))
                    .background_style(WHITE.mix(0.85))
                    .border_style(BLACK)
                    .position(SeriesLabelPosition::LowerRight)
                    .draw()
                    .map_err(e)?;
            }
        }
        root.present().map_err(e)?;
    }
    write_png(path, size, &buf)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn curves_become_a_png_of_the_asked_size() {
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("c.png");
        let c = Curve { name: "a".into(), points: vec![(0.0, 1.0), (1.0, -2.0), (2.0, f64::NAN)] };
        plot_curves(&path, "t", &[("loss".into(), "y".into(), vec![c])], (320, 240)).unwrap();
        let bytes = std::fs::read(&path).unwrap();
        assert_eq!(&bytes[1..4], b"PNG");
        assert!(plot_curves(&path, "t", &[], (320, 240)).is_err());
    }
}
