//! Colours. Series use the Okabe–Ito palette (Okabe & Ito 2008, "Color Universal Design"), which
//! stays distinguishable under the common colour-vision deficiencies and in greyscale print; its
//! yellow is left out because it is too faint as a line on white.

use plotters::style::RGBColor;

/// Series colours in the order they are handed out.
const SERIES: [[u8; 3]; 7] = [
    [0, 114, 178],   // blue
    [213, 94, 0],    // vermillion
    [0, 158, 115],   // bluish green
    [204, 121, 167], // reddish purple
    [230, 159, 0],   // orange
    [86, 180, 233],  // sky blue
    [0, 0, 0],       // black
];

/// The RGB colour of series number `index` in a [`crate::LineFigure`], for drawing anything else
/// that belongs to that series in the same colour; cycles after seven.
pub fn series_colour(index: usize) -> [u8; 3] {
    SERIES[index % SERIES.len()]
}

pub(crate) fn series_rgb(index: usize) -> RGBColor {
    let [r, g, b] = series_colour(index);
    RGBColor(r, g, b)
}

/// Reference lines: dark grey, so they read as context rather than data.
pub(crate) const REFERENCE: RGBColor = RGBColor(70, 70, 70);
/// Text, axes and frames.
pub(crate) const INK: RGBColor = RGBColor(20, 20, 20);
/// Grid lines: light enough not to compete with the data.
pub(crate) const GRID: RGBColor = RGBColor(225, 225, 225);
/// Notes such as "no data yet".
pub(crate) const MUTED: RGBColor = RGBColor(110, 110, 110);
/// The page.
pub(crate) const PAPER: RGBColor = RGBColor(255, 255, 255);
