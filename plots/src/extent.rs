//! The ranges a line figure's axes cover, from its data: x spans the data exactly (learning curves
//! start at the frame), y gets a 5% margin and starts at 0 when nothing is negative, so distances
//! and rates are not exaggerated by a cut-off axis.

use crate::line_figure::LineFigure;
use crate::PlotError;

/// Fraction of the y span added above (and below, unless clamped at 0) the data.
const Y_MARGIN: f64 = 0.05;

/// The x and y ranges of a line figure; `has_data` is false when no series has a finite point.
#[derive(Debug, Clone, Copy, PartialEq)]
pub(crate) struct Extent {
    pub x: (f64, f64),
    pub y: (f64, f64),
    pub has_data: bool,
}

impl Extent {
    pub fn of(figure: &LineFigure) -> Result<Self, PlotError> {
        let mut xs = Bounds::default();
        let mut ys = Bounds::default();
        for series in &figure.series {
            for &(x, y) in &series.points {
                if x.is_finite() && y.is_finite() {
                    xs.add(x);
                    ys.add(y);
                }
            }
            for band in series.band.iter().flatten() {
                if band.is_finite() {
                    xs.add(band.x);
                    ys.add(band.lo);
                    ys.add(band.hi);
                }
            }
        }
        let has_data = xs.range().is_some();
        for reference in &figure.references {
            if reference.y.is_finite() {
                ys.add(reference.y);
            }
        }
        let x = match xs.range() {
            None => (0.0, 1.0),
            Some((lo, hi)) if lo < hi => (lo, hi),
            Some((at, _)) => widen(at),
        };
        let y = match figure.y_range {
            Some((lo, hi)) if lo.is_finite() && hi.is_finite() && lo < hi => (lo, hi),
            Some((lo, hi)) => return Err(PlotError::Range { lo, hi }),
            None => match ys.range() {
                None => (0.0, 1.0),
                Some((lo, hi)) => with_margin(lo, hi),
            },
        };
        Ok(Extent { x, y, has_data })
    }
}

/// A range around a single value, wide enough for its ticks to mean something.
fn widen(at: f64) -> (f64, f64) {
    let half = (at.abs() * 0.1).max(0.5);
    (at - half, at + half)
}

fn with_margin(lo: f64, hi: f64) -> (f64, f64) {
    let (lo, hi) = if lo < hi { (lo, hi) } else { widen(lo) };
    let margin = (hi - lo) * Y_MARGIN;
    let bottom = if lo >= 0.0 { 0.0 } else { lo - margin };
    (bottom, hi + margin)
}

/// Smallest and largest of the values added.
#[derive(Default)]
struct Bounds(Option<(f64, f64)>);

impl Bounds {
    fn add(&mut self, value: f64) {
        self.0 = Some(match self.0 {
            None => (value, value),
            Some((lo, hi)) => (lo.min(value), hi.max(value)),
        });
    }

    fn range(&self) -> Option<(f64, f64)> {
        self.0
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::line_figure::{BandPoint, Reference, Series};

    fn figure(series: Vec<Series>) -> LineFigure {
        LineFigure {
            series,
            ..LineFigure::new("t", "x", "y")
        }
    }

    #[test]
    fn non_negative_data_starts_at_zero_and_gets_headroom() {
        let fig = figure(vec![Series::new("a", vec![(0.0, 0.2), (10.0, 0.4)])]);
        let extent = Extent::of(&fig).unwrap();
        assert_eq!(extent.x, (0.0, 10.0));
        assert_eq!(extent.y.0, 0.0);
        assert!((extent.y.1 - 0.41).abs() < 1e-12, "{:?}", extent.y);
        assert!(extent.has_data);
    }

    #[test]
    fn bands_references_and_negative_values_widen_y() {
        let mut fig = figure(vec![Series::new("a", vec![(0.0, 0.0), (1.0, 1.0)])
            .with_band(vec![BandPoint {
                x: 2.0,
                lo: -1.0,
                hi: 1.0,
            }])]);
        fig.references.push(Reference::new("before", 3.0));
        let extent = Extent::of(&fig).unwrap();
        assert_eq!(extent.x, (0.0, 2.0));
        assert!((extent.y.0 - -1.2).abs() < 1e-12, "{:?}", extent.y);
        assert!((extent.y.1 - 3.2).abs() < 1e-12, "{:?}", extent.y);
    }

    #[test]
    fn non_finite_points_are_ignored_and_a_single_point_gets_a_range() {
        let fig = figure(vec![Series::new(
            "a",
            vec![(f64::NAN, 1.0), (5.0, 2.0), (6.0, f64::INFINITY)],
        )]);
        let extent = Extent::of(&fig).unwrap();
        assert_eq!(extent.x, (4.5, 5.5));
        assert!(extent.y.0 == 0.0 && extent.y.1 > 2.0, "{:?}", extent.y);
    }

    #[test]
    fn no_data_gives_unit_axes() {
        let extent = Extent::of(&figure(vec![Series::new("empty", vec![])])).unwrap();
        assert_eq!(
            extent,
            Extent {
                x: (0.0, 1.0),
                y: (0.0, 1.0),
                has_data: false
            }
        );
    }

    #[test]
    fn a_fixed_y_range_is_kept_and_a_reversed_one_refused() {
        let mut fig = figure(vec![Series::new("a", vec![(0.0, 5.0)])]);
        fig.y_range = Some((-1.0, 1.0));
        assert_eq!(Extent::of(&fig).unwrap().y, (-1.0, 1.0));
        fig.y_range = Some((1.0, -1.0));
        assert!(matches!(Extent::of(&fig), Err(PlotError::Range { .. })));
    }
}
