//! The corner of a line figure's frame where its legend covers the least data: each corner's box
//! (the outer half of the width by the outer [`BOX_HEIGHT`] of the height, about what a legend of a
//! few entries takes at the default size) is scored by how many samples of the lines, bands and
//! reference levels fall in it, and the emptiest wins; ties go to the upper corners, then the right.

use crate::extent::Extent;
use crate::line_figure::{LegendCorner, LineFigure};

/// The box's share of the frame's width and height.
const BOX_WIDTH: f64 = 0.5;
const BOX_HEIGHT: f64 = 0.35;
/// Samples along each segment between consecutive points, and across a reference level, so a steep
/// line through a box counts even where none of its points lands there.
const SEGMENT_SAMPLES: usize = 8;
const REFERENCE_SAMPLES: usize = 40;

/// The candidate corners in the order ties are broken.
const CORNERS: [LegendCorner; 4] = [
    LegendCorner::UpperRight,
    LegendCorner::UpperLeft,
    LegendCorner::LowerRight,
    LegendCorner::LowerLeft,
];

pub(crate) fn emptiest(figure: &LineFigure, extent: &Extent) -> LegendCorner {
    let samples = samples(figure, extent);
    CORNERS
        .into_iter()
        .min_by_key(|&corner| samples.iter().filter(|&&p| inside(corner, p)).count())
        .unwrap_or_default()
}

/// Where the data lies, in frame coordinates (0 to 1 on each axis).
fn samples(figure: &LineFigure, extent: &Extent) -> Vec<(f64, f64)> {
    let (x0, x1) = extent.x;
    let (y0, y1) = extent.y;
    let frame = |(x, y): (f64, f64)| ((x - x0) / (x1 - x0), (y - y0) / (y1 - y0));
    let mut out = Vec::new();
    let mut along = |points: &[(f64, f64)]| {
        let finite: Vec<(f64, f64)> = points
            .iter()
            .copied()
            .filter(|(x, y)| x.is_finite() && y.is_finite())
            .collect();
        out.extend(finite.iter().copied().map(frame));
        for pair in finite.windows(2) {
            let ((ax, ay), (bx, by)) = (pair[0], pair[1]);
            out.extend((1..SEGMENT_SAMPLES).map(|k| {
                let t = k as f64 / SEGMENT_SAMPLES as f64;
                frame((ax + (bx - ax) * t, ay + (by - ay) * t))
            }));
        }
    };
    for series in &figure.series {
        along(&series.points);
        if let Some(band) = &series.band {
            // The band's edges and its middle: a shaded area is as much in the way as a line.
            for t in [0.0, 0.5, 1.0] {
                let level: Vec<(f64, f64)> = band
                    .iter()
                    .map(|b| (b.x, b.lo + (b.hi - b.lo) * t))
                    .collect();
                along(&level);
            }
        }
    }
    for reference in &figure.references {
        let level: Vec<(f64, f64)> = (0..=REFERENCE_SAMPLES)
            .map(|k| {
                (
                    x0 + (x1 - x0) * k as f64 / REFERENCE_SAMPLES as f64,
                    reference.y,
                )
            })
            .collect();
        along(&level);
    }
    out
}

fn inside(corner: LegendCorner, (u, v): (f64, f64)) -> bool {
    let right = u >= 1.0 - BOX_WIDTH;
    let left = u <= BOX_WIDTH;
    let upper = v >= 1.0 - BOX_HEIGHT;
    let lower = v <= BOX_HEIGHT;
    match corner {
        LegendCorner::UpperRight => upper && right,
        LegendCorner::UpperLeft => upper && left,
        LegendCorner::LowerRight => lower && right,
        LegendCorner::LowerLeft => lower && left,
        LegendCorner::Emptiest => false,
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::line_figure::Series;

    fn figure(series: Vec<Series>) -> (LineFigure, Extent) {
        let mut figure = LineFigure::new("t", "x", "y");
        figure.series = series;
        figure.y_range = Some((0.0, 1.0));
        let extent = Extent::of(&figure).unwrap();
        (figure, extent)
    }

    #[test]
    fn lines_along_the_top_send_the_legend_down_and_right() {
        let (f, e) = figure(vec![
            Series::new("a", vec![(0.0, 0.9), (10.0, 0.9)]),
            Series::new("b", vec![(0.0, 0.8), (10.0, 0.75)]),
        ]);
        assert_eq!(emptiest(&f, &e), LegendCorner::LowerRight);
    }

    #[test]
    fn a_falling_curve_leaves_the_upper_right_free() {
        let points = (0..=10)
            .map(|i| (i as f64, 1.0 - i as f64 / 10.0))
            .collect();
        let (f, e) = figure(vec![Series::new("a", points)]);
        assert_eq!(emptiest(&f, &e), LegendCorner::UpperRight);
    }

    #[test]
    fn a_segment_counts_where_none_of_its_points_lands() {
        // "cross" starts in the upper left box and ends in the middle on the right, crossing the
        // upper right box between its points (four samples there); "floor" runs through both lower
        // boxes (five samples each); the upper left has the start and one sample. Counted by points
        // alone the upper right would look empty.
        let (f, e) = figure(vec![
            Series::new("cross", vec![(4.0, 0.95), (10.0, 0.5)]),
            Series::new("floor", vec![(0.0, 0.1), (10.0, 0.1)]),
        ]);
        assert_eq!(emptiest(&f, &e), LegendCorner::UpperLeft);
    }

    #[test]
    fn a_band_is_in_the_way_like_a_line() {
        // A line low on the right, and on the left a band from the bottom to the top around a line
        // in the middle: the upper right is the only empty corner.
        let (mut f, _) = figure(vec![Series::new("low", vec![(5.0, 0.1), (10.0, 0.1)])]);
        let band = (0..=5)
            .map(|i| crate::line_figure::BandPoint {
                x: i as f64,
                lo: 0.0,
                hi: 1.0,
            })
            .collect();
        f.series
            .push(Series::new("wide", (0..=5).map(|i| (i as f64, 0.5)).collect()).with_band(band));
        let e = Extent::of(&f).unwrap();
        assert_eq!(emptiest(&f, &e), LegendCorner::UpperRight);
    }
}
