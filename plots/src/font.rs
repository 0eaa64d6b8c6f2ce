//! The embedded typeface, and glyphs laid out and rasterised from it. The fonts are registered
//! with plotters, which lays text out with them (its pure-Rust `ab_glyph` path draws only fonts
//! registered at run time, so figures look the same on every machine and need no system font
//! libraries), and [`raster`] draws them. DejaVu Sans: fonts/LICENSE.

use std::sync::OnceLock;

use ab_glyph::{point, Font, FontRef, ScaleFont};
use plotters::style::{
    register_font, FontDesc, FontFamily, FontStyle, IntoFont, RGBColor, TextStyle,
};

use crate::PlotError;

/// The family name the embedded fonts are registered under.
const FAMILY: &str = "wsc-sans";

static REGULAR: &[u8] = include_bytes!("../fonts/DejaVuSans.ttf");
static BOLD: &[u8] = include_bytes!("../fonts/DejaVuSans-Bold.ttf");

/// The parsed fonts, parsed and registered with plotters once per process.
struct Faces {
    regular: FontRef<'static>,
    bold: FontRef<'static>,
}

fn faces() -> Result<&'static Faces, PlotError> {
    static FACES: OnceLock<Result<Faces, &'static str>> = OnceLock::new();
    let faces = FACES.get_or_init(|| {
        register_font(FAMILY, FontStyle::Normal, REGULAR).map_err(|_| "DejaVuSans.ttf")?;
        register_font(FAMILY, FontStyle::Bold, BOLD).map_err(|_| "DejaVuSans-Bold.ttf")?;
        Ok(Faces {
            regular: FontRef::try_from_slice(REGULAR).map_err(|_| "DejaVuSans.ttf")?,
            bold: FontRef::try_from_slice(BOLD).map_err(|_| "DejaVuSans-Bold.ttf")?,
        })
    });
    faces.as_ref().map_err(|name| PlotError::Font { name })
}

/// Makes sure the fonts are registered before plotters lays out any text.
pub(crate) fn ensure_registered() -> Result<(), PlotError> {
    faces().map(|_| ())
}

/// Regular text of `size`, in plotters' units: the height from descender to ascender, so the em
/// of DejaVu Sans is 0.86 of it (18 gives 15.5 px letters).
pub(crate) fn text(size: f64, colour: RGBColor) -> TextStyle<'static> {
    // plotters looks the face up when the style is made; a failure to register shows up as
    // `PlotError::Font` from `paint` or `text_size`, so it is not reported here as well.
    let _ = ensure_registered();
    (FAMILY, size).into_font().color(&colour)
}

/// Bold text, for titles. Built with `FontDesc::new`, because plotters' `FontDesc::style` keeps
/// the regular face's metrics, which would lay bold text out too narrow.
pub(crate) fn bold(size: f64, colour: RGBColor) -> TextStyle<'static> {
    let _ = ensure_registered();
    FontDesc::new(FontFamily::Name(FAMILY), size, FontStyle::Bold).color(&colour)
}

/// The width and height of `text` in `style`, as plotters lays it out (and [`raster`] fills).
pub(crate) fn text_size(style: &TextStyle<'_>, text: &str) -> Result<(u32, u32), PlotError> {
    ensure_registered()?;
    style
        .font
        .box_size(text)
        .map_err(|e| PlotError::Drawing(format!("laying out {text:?}: {e}")))
}

/// The distance between the tops of consecutive lines of `size`.
pub(crate) fn line_height(size: f64) -> u32 {
    (size * 1.1).ceil() as u32
}

/// Calls `plot(x, y, coverage)` for every pixel of `text` drawn at `size`, relative to the top
/// left of the box plotters lays the text out in (as wide as the advances, `size / 1.24` high).
/// Glyphs sit at their advance plus kerning, with their side bearings, and the capitals are
/// centred in the box, so that text anchored at its centre lines up with tick marks and legend
/// swatches.
pub(crate) fn raster(
    text: &str,
    size: f64,
    bold: bool,
    mut plot: impl FnMut(i32, i32, f32),
) -> Result<(), PlotError> {
    let faces = faces()?;
    let face = if bold { &faces.bold } else { &faces.regular };
    let scaled = face.as_scaled(size as f32);
    // plotters' layout height for ab_glyph fonts.
    let box_height = (size / 1.24) as f32;
    // ab_glyph's unscaled bounds run from the top (min) to the baseline (max) here; the absolute
    // difference does not depend on which way round they are.
    let cap_height = face
        .outline(face.glyph_id('H'))
        .map(|outline| {
            (outline.bounds.min.y - outline.bounds.max.y).abs() * scaled.v_scale_factor()
        })
        .unwrap_or(0.63 * size as f32);
    let baseline = (box_height + cap_height) / 2.0;
    let mut caret = 0.0f32;
    let mut previous = None;
    for c in text.chars() {
        let id = scaled.glyph_id(c);
        if let Some(previous) = previous {
            caret += scaled.kern(previous, id);
        }
        let glyph = id.with_scale_and_position(scaled.scale(), point(caret, baseline));
        if let Some(outline) = face.outline_glyph(glyph) {
            let bounds = outline.px_bounds();
            let (left, top) = (bounds.min.x as i32, bounds.min.y as i32);
            outline.draw(|x, y, coverage| plot(left + x as i32, top + y as i32, coverage));
        }
        caret += scaled.h_advance(id);
        previous = Some(id);
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn bold_text_is_laid_out_with_the_bold_face() {
        let title = "Push 1 puck: puck paths for latent goals";
        let regular = text_size(&text(24.0, INK_FOR_TESTS), title).unwrap().0;
        let bold = text_size(&bold(24.0, INK_FOR_TESTS), title).unwrap().0;
        assert!(bold > regular + 20, "bold {bold} px, regular {regular} px");
    }

    const INK_FOR_TESTS: RGBColor = RGBColor(0, 0, 0);

    /// Ink rows of `text` drawn at `size`, in the layout box's coordinates.
    fn ink_rows(text: &str, size: f64) -> (i32, i32) {
        let (mut top, mut bottom) = (i32::MAX, i32::MIN);
        raster(text, size, false, |_, y, coverage| {
            if coverage > 0.5 {
                top = top.min(y);
                bottom = bottom.max(y);
            }
        })
        .unwrap();
        (top, bottom)
    }

    #[test]
    fn capitals_are_centred_in_the_layout_box() {
        let box_height = (18.0 / 1.24) as i32;
        let (top, bottom) = ink_rows("H", 18.0);
        assert!(
            top >= 0 && bottom < box_height,
            "{top}..{bottom} in 0..{box_height}"
        );
        let centre = (top + bottom) as f64 / 2.0;
        assert!(
            (centre - box_height as f64 / 2.0).abs() <= 1.0,
            "centre {centre}"
        );
    }

    #[test]
    fn glyphs_keep_their_side_bearings() {
        // plotters' own path drew each glyph from its advance origin, dropping the left side
        // bearing, which for "I" is about a tenth of an em.
        let mut columns = std::collections::BTreeSet::new();
        raster("I", 40.0, false, |x, _, coverage| {
            if coverage > 0.5 {
                columns.insert(x);
            }
        })
        .unwrap();
        let first = *columns.iter().next().unwrap();
        assert!(
            first > 0,
            "the first stem starts at its bearing, not at {first}"
        );
    }
}
