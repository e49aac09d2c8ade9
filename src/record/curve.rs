//! Learning curves: one panel per series against a shared x axis (environment steps), drawn into a
//! PNG atomically; `rally train-pursuer` draws its `curve.png` with it.

use std::path::Path;

use plotters::prelude::*;

use super::error::RecordError;
use super::render::{FONT, check_size, font_ready, write_png};

/// Plots `panels` (name, values per x) against `xs` into a PNG of `size` at `path`, one panel
/// per series stacked top to bottom, under `title`. Non-finite values are skipped.
pub fn plot_curves(
    path: &Path,
    title: &str,
    x_label: &str,
    xs: &[f64],
    panels: &[(&str, Vec<f64>)],
    size: (u32, u32),
) -> Result<(), RecordError> {
    let fail = |reason: String| RecordError::Render { path: path.to_path_buf(), reason };
    check_size(size).map_err(fail)?;
    if xs.is_empty() || panels.is_empty() {
        return Err(fail("nothing to plot".into()));
    }
    let text = font_ready();
    let (w, h) = size;
    let mut buf = vec![255u8; w as usize * h as usize * 3];
    {
        let root = BitMapBackend::with_buffer(&mut buf, (w, h)).into_drawing_area();
        let e = |e: DrawingAreaErrorKind<_>| fail(e.to_string());
        root.fill(&WHITE).map_err(e)?;
        let root = if text { root.titled(title, (FONT, 18).into_font()).map_err(e)? } else { root };
        let areas = root.split_evenly((panels.len(), 1));
        let (x0, x1) = bounds(xs.iter().copied());
        let area_px = if text { 40 } else { 0 };
        for (area, (name, ys)) in areas.iter().zip(panels) {
            let (y0, y1) = bounds(ys.iter().copied());
            let mut chart = ChartBuilder::on(area);
            chart.margin(8).x_label_area_size(area_px).y_label_area_size(area_px + 25);
            let mut chart = chart.build_cartesian_2d(x0..x1, y0..y1).map_err(e)?;
            if text {
                chart
                    .configure_mesh()
                    .x_desc(x_label)
                    .y_desc(*name)
                    .label_style((FONT, 12).into_font())
                    .draw()
                    .map_err(e)?;
            }
            let points = xs.iter().zip(ys).filter(|(_, y)| y.is_finite()).map(|(&x, &y)| (x, y));
            chart.draw_series(LineSeries::new(points, RGBColor(45, 120, 220).stroke_width(2))).map_err(e)?;
        }
        root.present().map_err(e)?;
    }
    write_png(path, size, &buf)
}

/// The finite range of `values`, padded by 5% (a unit range around a constant).
fn bounds(values: impl Iterator<Item = f64>) -> (f64, f64) {
    let (lo, hi) = values
        .filter(|v| v.is_finite())
        .fold((f64::INFINITY, f64::NEG_INFINITY), |(a, b), v| (a.min(v), b.max(v)));
    if !lo.is_finite() {
        return (0.0, 1.0);
    }
    let pad = ((hi - lo) * 0.05).max(1e-6);
    if hi - lo < 1e-9 { (lo - 0.5, hi + 0.5) } else { (lo - pad, hi + pad) }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn draws_a_png_and_rejects_empty_input() {
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("c.png");
        let xs = [1.0, 2.0, 3.0];
        plot_curves(
            &path,
            "t",
            "steps",
            &xs,
            &[("a", vec![1.0, 3.0, 2.0]), ("b", vec![0.0, f64::NAN, 1.0])],
            (400, 300),
        )
        .unwrap();
        let bytes = std::fs::read(&path).unwrap();
        assert_eq!(&bytes[..8], b"\x89PNG\r\n\x1a\n");
        assert!(plot_curves(&path, "t", "steps", &[], &[("a", vec![])], (400, 300)).is_err());
    }
}
