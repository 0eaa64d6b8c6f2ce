//! A white canvas that a figure draws on with plotters, in memory, and hands back as pixels.

use plotters::coord::Shift;
use plotters::prelude::{BitMapBackend, DrawingArea, IntoDrawingArea};

use crate::backend::{Clip, FigureBackend};
use crate::palette::PAPER;
use crate::{PlotError, RgbImage};

/// The drawing area every figure draws on.
pub(crate) type Area<'a> = DrawingArea<FigureBackend<'a>, Shift>;

/// No side longer than this: larger figures are a caller's bug (a wrong zoom or tile count) and
/// would take gigabytes.
pub(crate) const MAX_SIDE: u32 = 16_384;

/// Runs `draw` on a white `width` x `height` canvas and returns what it drew; `draw` gets the
/// canvas and the handle that clips what is drawn on it. The sides are `u64` so that a figure's
/// computed size is checked here rather than wrapped by a cast.
pub(crate) fn paint(
    width: u64,
    height: u64,
    draw: impl FnOnce(&Area<'_>, &Clip) -> Result<(), PlotError>,
) -> Result<RgbImage, PlotError> {
    if width == 0 || height == 0 {
        return Err(PlotError::Zero {
            what: "figure side",
        });
    }
    if width > u64::from(MAX_SIDE) || height > u64::from(MAX_SIDE) {
        return Err(PlotError::TooLarge {
            width,
            height,
            max: MAX_SIDE,
        });
    }
    let (width, height) = (width as u32, height as u32);
    crate::font::ensure_registered()?;
    let mut pixels = vec![0u8; width as usize * height as usize * 3];
    {
        let clip = Clip::default();
        let bitmap = BitMapBackend::with_buffer(&mut pixels, (width, height));
        let root = FigureBackend::new(bitmap, clip.clone()).into_drawing_area();
        root.fill(&PAPER)?;
        draw(&root, &clip)?;
        root.present()?;
    }
    Ok(RgbImage {
        width,
        height,
        pixels,
    })
}
