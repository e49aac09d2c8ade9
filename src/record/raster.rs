//! [`Raster`]: a bitmap backend whose text is laid out right. plotters 0.3.7 draws each glyph of
//! an ab_glyph font at its advance position without the glyph's left side bearing
//! (`style/font/ab_glyph.rs`, `draw`), so PNG labels read "on e-stage" and "valu es". Every PNG
//! rally draws goes through this wrapper: it passes everything to the inner backend except text,
//! which it rasterises itself with the same font, size, anchor, rotation and kerning, each glyph
//! at its own pixel bounds. SVG output keeps `<text>` elements and needs no fix.

use std::sync::OnceLock;

use ab_glyph::{Font, FontRef, ScaleFont, point};
use plotters::prelude::DrawingBackend;
use plotters_backend::text_anchor::{HPos, VPos};
use plotters_backend::{BackendColor, BackendCoord, BackendStyle, BackendTextStyle, DrawingErrorKind};

/// The one font rally registers (DejaVu Sans), parsed once; `None` if it does not parse.
fn font() -> Option<&'static FontRef<'static>> {
    static FONT: OnceLock<Option<FontRef<'static>>> = OnceLock::new();
    FONT.get_or_init(|| FontRef::try_from_slice(dejavu::sans::regular()).ok()).as_ref()
}

/// Calls `pixel(x, y, coverage)` for every covered pixel of `text` at `size` px, the origin at
/// the left of the text and `size / 2` above its baseline (plotters' convention).
fn glyph_pixels(font: &FontRef<'_>, size: f32, text: &str, mut pixel: impl FnMut(i32, i32, f32)) {
    let scaled = font.as_scaled(size);
    let mut x = 0.0f32;
    let mut prev = None;
    for c in text.chars() {
        let id = font.glyph_id(c);
        if let Some(p) = prev {
            x += scaled.kern(p, id);
        }
        prev = Some(id);
        let glyph = id.with_scale_and_position(size, point(x, 0.0));
        if let Some(outline) = font.outline_glyph(glyph) {
            let b = outline.px_bounds();
            let (ox, oy) = (b.min.x as i32, (size / 2.0 + b.min.y) as i32);
            outline.draw(|gx, gy, cov| pixel(ox + gx as i32, oy + gy as i32, cov));
        }
        x += scaled.h_advance(id);
    }
}

/// A drawing backend that draws text itself (see the module docs) and the rest through `B`.
pub(crate) struct Raster<B>(pub B);

impl<B: DrawingBackend> DrawingBackend for Raster<B> {
    type ErrorType = B::ErrorType;

    fn get_size(&self) -> (u32, u32) {
        self.0.get_size()
    }

    fn ensure_prepared(&mut self) -> Result<(), DrawingErrorKind<Self::ErrorType>> {
        self.0.ensure_prepared()
    }

    fn present(&mut self) -> Result<(), DrawingErrorKind<Self::ErrorType>> {
        self.0.present()
    }

    fn draw_pixel(
        &mut self,
        p: BackendCoord,
        c: BackendColor,
    ) -> Result<(), DrawingErrorKind<Self::ErrorType>> {
        self.0.draw_pixel(p, c)
    }

    fn draw_line<S: BackendStyle>(
        &mut self,
        from: BackendCoord,
        to: BackendCoord,
        style: &S,
    ) -> Result<(), DrawingErrorKind<Self::ErrorType>> {
        self.0.draw_line(from, to, style)
    }

    fn draw_rect<S: BackendStyle>(
        &mut self,
        a: BackendCoord,
        b: BackendCoord,
        style: &S,
        fill: bool,
    ) -> Result<(), DrawingErrorKind<Self::ErrorType>> {
        self.0.draw_rect(a, b, style, fill)
    }

    fn draw_path<S: BackendStyle, I: IntoIterator<Item = BackendCoord>>(
        &mut self,
        path: I,
        style: &S,
    ) -> Result<(), DrawingErrorKind<Self::ErrorType>> {
        self.0.draw_path(path, style)
    }

    fn draw_circle<S: BackendStyle>(
        &mut self,
        c: BackendCoord,
        r: u32,
        style: &S,
        fill: bool,
    ) -> Result<(), DrawingErrorKind<Self::ErrorType>> {
        self.0.draw_circle(c, r, style, fill)
    }

    fn fill_polygon<S: BackendStyle, I: IntoIterator<Item = BackendCoord>>(
        &mut self,
        vert: I,
        style: &S,
    ) -> Result<(), DrawingErrorKind<Self::ErrorType>> {
        self.0.fill_polygon(vert, style)
    }

    fn blit_bitmap(
        &mut self,
        pos: BackendCoord,
        size: (u32, u32),
        src: &[u8],
    ) -> Result<(), DrawingErrorKind<Self::ErrorType>> {
        self.0.blit_bitmap(pos, size, src)
    }

    fn estimate_text_size<S: BackendTextStyle>(
        &self,
        text: &str,
        style: &S,
    ) -> Result<(u32, u32), DrawingErrorKind<Self::ErrorType>> {
        self.0.estimate_text_size(text, style)
    }

    /// plotters' own placement (anchor from the layout box, then the style's rotation), with
    /// the glyphs drawn by [`glyph_pixels`].
    fn draw_text<S: BackendTextStyle>(
        &mut self,
        text: &str,
        style: &S,
        pos: BackendCoord,
    ) -> Result<(), DrawingErrorKind<Self::ErrorType>> {
        let color = style.color();
        let Some(font) = font() else { return self.0.draw_text(text, style, pos) };
        if color.alpha == 0.0 {
            return Ok(());
        }
        let ((min_x, min_y), (max_x, max_y)) =
            style.layout_box(text).map_err(|e| DrawingErrorKind::FontError(Box::new(e)))?;
        let (width, height) = (max_x - min_x, max_y - min_y);
        let dx = match style.anchor().h_pos {
            HPos::Left => 0,
            HPos::Right => -width,
            HPos::Center => -width / 2,
        };
        let dy = match style.anchor().v_pos {
            VPos::Top => 0,
            VPos::Center => -height / 2,
            VPos::Bottom => -height,
        };
        let trans = style.transform();
        let (w, h) = self.0.get_size();
        let mut result = Ok(());
        glyph_pixels(font, style.size() as f32, text, |x, y, cov| {
            if result.is_err() {
                return;
            }
            let (x, y) = trans.transform(x + dx - min_x, y + dy - min_y);
            let (x, y) = (pos.0 + x, pos.1 + y);
            if x >= 0 && x < w as i32 && y >= 0 && y < h as i32 {
                let c = BackendColor { alpha: color.alpha * f64::from(cov.clamp(0.0, 1.0)), rgb: color.rgb };
                result = self.0.draw_pixel((x, y), c);
            }
        });
        result
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// The leftmost inked column of each glyph of `text` drawn alone and within the word.
    fn ink_starts(text: &str) -> Vec<i32> {
        let font = font().expect("DejaVu Sans parses");
        let mut cols = std::collections::BTreeSet::new();
        glyph_pixels(font, 15.0, text, |x, _, c| {
            if c > 0.5 {
                cols.insert(x);
            }
        });
        cols.into_iter().collect()
    }

    #[test]
    fn glyphs_sit_at_their_advance_plus_their_bearing() {
        // "one" must ink contiguously: no empty column wider than the gap between letters
        // (plotters' placement left a 2-3 px hole between "n" and "e" at 15 px).
        let cols = ink_starts("one");
        let widest_gap = cols.windows(2).map(|w| w[1] - w[0]).max().unwrap();
        assert!(widest_gap <= 3, "columns {cols:?}");
        // And "e" alone starts at its left bearing (0.71 px at 15 px), to within a pixel.
        let e = ink_starts("e");
        let font = font().unwrap();
        let bearing = font.as_scaled(15.0f32).h_side_bearing(font.glyph_id('e'));
        assert!((e[0] as f32 - bearing).abs() <= 1.0, "ink from {}, bearing {bearing}", e[0]);
    }
}
