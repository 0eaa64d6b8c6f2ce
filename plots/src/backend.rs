//! The backend figures draw on: plotters' bitmap backend with two changes.
//!
//! Text: plotters 0.3.7's `ab_glyph` text path drops each glyph's left side bearing and puts the
//! baseline half a size below the anchor, so letters are unevenly spaced ("RI G") and text sits a
//! few pixels above where its layout box says; here text goes through [`font::raster`] instead,
//! inside the same layout box, so everything plotters positions from that box stays where it was.
//!
//! Clipping: plotters draws an element wherever its coordinates map, even outside the drawing
//! area it was drawn on, so data beyond a fixed axis range would run over the tick labels. While
//! a [`Clip`] is set, every shape is rasterised pixel by pixel and only pixels inside it land.

use std::cell::Cell;
use std::ops::Range;
use std::rc::Rc;

use plotters::prelude::BitMapBackend;
use plotters_backend::rasterizer;
use plotters_backend::text_anchor::{HPos, VPos};
use plotters_backend::{
    BackendColor, BackendCoord, BackendStyle, BackendTextStyle, DrawingBackend, DrawingErrorKind,
    FontStyle,
};

use crate::font;

type Error<'a> = DrawingErrorKind<<BitMapBackend<'a> as DrawingBackend>::ErrorType>;

/// Columns and rows of backend pixels, as `DrawingArea::get_pixel_range` gives them.
type PixelRect = (Range<i32>, Range<i32>);

/// The rectangle drawing is limited to, shared between a figure's code and its backend (which
/// plotters owns once drawing starts).
#[derive(Clone, Default)]
pub(crate) struct Clip(Rc<Cell<Option<PixelRect>>>);

impl Clip {
    /// Runs `draw` with drawing limited to `rect`, then lifts the limit, whatever `draw` returned.
    pub fn within<T>(&self, rect: PixelRect, draw: impl FnOnce() -> T) -> T {
        self.0.set(Some(rect));
        let result = draw();
        self.0.set(None);
        result
    }

    fn contains(&self, (x, y): BackendCoord) -> Option<bool> {
        let clip = self.0.take();
        let inside = clip
            .as_ref()
            .map(|(xs, ys)| xs.contains(&x) && ys.contains(&y));
        self.0.set(clip);
        inside
    }

    fn is_set(&self) -> bool {
        self.contains((0, 0)).is_some()
    }
}

/// A [`BitMapBackend`] whose text is drawn by [`font::raster`] and whose drawing can be clipped.
pub(crate) struct FigureBackend<'a> {
    bitmap: BitMapBackend<'a>,
    clip: Clip,
}

impl<'a> FigureBackend<'a> {
    pub fn new(bitmap: BitMapBackend<'a>, clip: Clip) -> Self {
        FigureBackend { bitmap, clip }
    }
}

impl<'a> DrawingBackend for FigureBackend<'a> {
    type ErrorType = <BitMapBackend<'a> as DrawingBackend>::ErrorType;

    fn get_size(&self) -> (u32, u32) {
        self.bitmap.get_size()
    }

    fn ensure_prepared(&mut self) -> Result<(), Error<'a>> {
        self.bitmap.ensure_prepared()
    }

    fn present(&mut self) -> Result<(), Error<'a>> {
        self.bitmap.present()
    }

    fn draw_pixel(&mut self, point: BackendCoord, colour: BackendColor) -> Result<(), Error<'a>> {
        match self.clip.contains(point) {
            Some(false) => Ok(()),
            _ => self.bitmap.draw_pixel(point, colour),
        }
    }

    // Each shape below takes the bitmap's fast path when nothing is clipped, and otherwise
    // plotters' generic rasteriser, which ends in `draw_pixel` above.

    fn draw_line<S: BackendStyle>(
        &mut self,
        from: BackendCoord,
        to: BackendCoord,
        style: &S,
    ) -> Result<(), Error<'a>> {
        if self.clip.is_set() {
            rasterizer::draw_line(self, from, to, style)
        } else {
            self.bitmap.draw_line(from, to, style)
        }
    }

    fn draw_rect<S: BackendStyle>(
        &mut self,
        upper_left: BackendCoord,
        bottom_right: BackendCoord,
        style: &S,
        fill: bool,
    ) -> Result<(), Error<'a>> {
        if self.clip.is_set() {
            rasterizer::draw_rect(self, upper_left, bottom_right, style, fill)
        } else {
            self.bitmap.draw_rect(upper_left, bottom_right, style, fill)
        }
    }

    fn draw_path<S: BackendStyle, I: IntoIterator<Item = BackendCoord>>(
        &mut self,
        path: I,
        style: &S,
    ) -> Result<(), Error<'a>> {
        if !self.clip.is_set() {
            return self.bitmap.draw_path(path, style);
        }
        // plotters' default `draw_path`: segments for hairlines, one polygon for thick lines.
        if style.color().alpha == 0.0 {
            return Ok(());
        }
        let points: Vec<BackendCoord> = path.into_iter().collect();
        if style.stroke_width() == 1 {
            for pair in points.windows(2) {
                self.draw_line(pair[0], pair[1], style)?;
            }
            Ok(())
        } else {
            let outline = rasterizer::polygonize(&points, style.stroke_width());
            self.fill_polygon(outline, &style.color())
        }
    }

    fn draw_circle<S: BackendStyle>(
        &mut self,
        center: BackendCoord,
        radius: u32,
        style: &S,
        fill: bool,
    ) -> Result<(), Error<'a>> {
        if self.clip.is_set() {
            rasterizer::draw_circle(self, center, radius, style, fill)
        } else {
            self.bitmap.draw_circle(center, radius, style, fill)
        }
    }

    fn fill_polygon<S: BackendStyle, I: IntoIterator<Item = BackendCoord>>(
        &mut self,
        vertices: I,
        style: &S,
    ) -> Result<(), Error<'a>> {
        if self.clip.is_set() {
            let vertices: Vec<BackendCoord> = vertices.into_iter().collect();
            rasterizer::fill_polygon(self, &vertices, style)
        } else {
            self.bitmap.fill_polygon(vertices, style)
        }
    }

    fn blit_bitmap(
        &mut self,
        pos: BackendCoord,
        size: (u32, u32),
        src: &[u8],
    ) -> Result<(), Error<'a>> {
        if !self.clip.is_set() {
            return self.bitmap.blit_bitmap(pos, size, src);
        }
        for (index, pixel) in src
            .chunks_exact(3)
            .take((size.0 * size.1) as usize)
            .enumerate()
        {
            let (x, y) = (index as u32 % size.0, index as u32 / size.0);
            let colour = BackendColor {
                alpha: 1.0,
                rgb: (pixel[0], pixel[1], pixel[2]),
            };
            self.draw_pixel((pos.0 + x as i32, pos.1 + y as i32), colour)?;
        }
        Ok(())
    }

    /// The anchor and rotation arithmetic of plotters' default `draw_text`, with glyphs from
    /// [`font::raster`].
    fn draw_text<T: BackendTextStyle>(
        &mut self,
        text: &str,
        style: &T,
        pos: BackendCoord,
    ) -> Result<(), Error<'a>> {
        let colour = style.color();
        if colour.alpha == 0.0 {
            return Ok(());
        }
        let ((min_x, min_y), (max_x, max_y)) = style
            .layout_box(text)
            .map_err(|e| DrawingErrorKind::FontError(Box::new(e)))?;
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
        let transform = style.transform();
        let (w, h) = self.get_size();
        let bold = matches!(style.style(), FontStyle::Bold);
        let mut result = Ok(());
        font::raster(text, style.size(), bold, |x, y, coverage| {
            let (x, y) = transform.transform(x + dx - min_x, y + dy - min_y);
            let (x, y) = (pos.0 + x, pos.1 + y);
            if result.is_ok() && x >= 0 && x < w as i32 && y >= 0 && y < h as i32 {
                let pixel = BackendColor {
                    alpha: colour.alpha * f64::from(coverage.min(1.0)),
                    rgb: colour.rgb,
                };
                result = self.draw_pixel((x, y), pixel);
            }
        })
        .map_err(|e| DrawingErrorKind::FontError(Box::new(e)))?;
        result
    }
}
