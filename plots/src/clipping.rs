//! Cutting lines and polygons at a rectangle before plotters sees them. plotters moves a
//! coordinate outside the drawing area onto the area's edge, so a curve beyond a fixed y range
//! would be drawn as a false plateau along the frame, and a segment leaving the area would
//! change slope; cut here, only the part inside is drawn, at its true slope.

/// An axis-aligned rectangle, `x.0 <= x.1` and `y.0 <= y.1`, in any one coordinate system.
#[derive(Debug, Clone, Copy, PartialEq)]
pub(crate) struct Bounds {
    pub x: (f64, f64),
    pub y: (f64, f64),
}

impl Bounds {
    pub fn contains(&self, (x, y): (f64, f64)) -> bool {
        (self.x.0..=self.x.1).contains(&x) && (self.y.0..=self.y.1).contains(&y)
    }

    /// The parts of the polyline through `points` inside the bounds, each with at least two
    /// points; a polyline that leaves and re-enters becomes several.
    pub fn clip_polyline(&self, points: &[(f64, f64)]) -> Vec<Vec<(f64, f64)>> {
        let mut runs = Vec::new();
        let mut current: Vec<(f64, f64)> = Vec::new();
        for pair in points.windows(2) {
            match self.clip_segment(pair[0], pair[1]) {
                None => runs.extend(take_run(&mut current)),
                Some((from, to)) => {
                    if current.last() != Some(&from) {
                        runs.extend(take_run(&mut current));
                        current.push(from);
                    }
                    current.push(to);
                    if to != pair[1] {
                        runs.extend(take_run(&mut current));
                    }
                }
            }
        }
        runs.extend(take_run(&mut current));
        runs
    }

    /// The part of the segment inside the bounds (Liang–Barsky); ends that are inside come back
    /// unchanged, so consecutive segments still join exactly.
    fn clip_segment(&self, from: (f64, f64), to: (f64, f64)) -> Option<((f64, f64), (f64, f64))> {
        let (dx, dy) = (to.0 - from.0, to.1 - from.1);
        let (mut enter, mut leave) = (0.0f64, 1.0f64);
        let edges = [
            (-dx, from.0 - self.x.0),
            (dx, self.x.1 - from.0),
            (-dy, from.1 - self.y.0),
            (dy, self.y.1 - from.1),
        ];
        for (p, q) in edges {
            if p == 0.0 {
                if q < 0.0 {
                    return None;
                }
            } else {
                let t = q / p;
                if p < 0.0 {
                    enter = enter.max(t);
                } else {
                    leave = leave.min(t);
                }
            }
        }
        if enter > leave {
            return None;
        }
        let at = |t: f64| (from.0 + t * dx, from.1 + t * dy);
        let start = if enter == 0.0 { from } else { at(enter) };
        let end = if leave == 1.0 { to } else { at(leave) };
        Some((start, end))
    }

    /// The part of the polygon inside the bounds (Sutherland–Hodgman, one edge at a time);
    /// empty when nothing is inside.
    pub fn clip_polygon(&self, polygon: &[(f64, f64)]) -> Vec<(f64, f64)> {
        let (x0, x1, y0, y1) = (self.x.0, self.x.1, self.y.0, self.y.1);
        let mut points = polygon.to_vec();
        points = clip_half(&points, |p| p.0 >= x0, |a, b| cross_x(a, b, x0));
        points = clip_half(&points, |p| p.0 <= x1, |a, b| cross_x(a, b, x1));
        points = clip_half(&points, |p| p.1 >= y0, |a, b| cross_y(a, b, y0));
        clip_half(&points, |p| p.1 <= y1, |a, b| cross_y(a, b, y1))
    }
}

fn take_run(current: &mut Vec<(f64, f64)>) -> Option<Vec<(f64, f64)>> {
    let run = std::mem::take(current);
    (run.len() >= 2).then_some(run)
}

/// The polygon's part on the side of one edge where `inside` holds.
fn clip_half(
    polygon: &[(f64, f64)],
    inside: impl Fn((f64, f64)) -> bool,
    crossing: impl Fn((f64, f64), (f64, f64)) -> (f64, f64),
) -> Vec<(f64, f64)> {
    let mut out = Vec::with_capacity(polygon.len() + 4);
    for (i, &current) in polygon.iter().enumerate() {
        let previous = polygon[(i + polygon.len() - 1) % polygon.len()];
        match (inside(previous), inside(current)) {
            (true, true) => out.push(current),
            (true, false) => out.push(crossing(previous, current)),
            (false, true) => {
                out.push(crossing(previous, current));
                out.push(current);
            }
            (false, false) => {}
        }
    }
    out
}

fn cross_x(a: (f64, f64), b: (f64, f64), x: f64) -> (f64, f64) {
    (x, a.1 + (b.1 - a.1) * (x - a.0) / (b.0 - a.0))
}

fn cross_y(a: (f64, f64), b: (f64, f64), y: f64) -> (f64, f64) {
    (a.0 + (b.0 - a.0) * (y - a.1) / (b.1 - a.1), y)
}

#[cfg(test)]
mod tests {
    use super::*;

    const UNIT: Bounds = Bounds {
        x: (0.0, 1.0),
        y: (0.0, 1.0),
    };

    #[test]
    fn a_polyline_inside_is_kept_as_it_is() {
        let line = vec![(0.1, 0.1), (0.5, 0.9), (0.9, 0.2)];
        assert_eq!(UNIT.clip_polyline(&line), vec![line]);
    }

    #[test]
    fn a_polyline_that_leaves_and_returns_splits_at_the_edge_keeping_its_slope() {
        let runs = UNIT.clip_polyline(&[(0.0, 0.5), (0.5, 1.5), (1.0, 0.5)]);
        assert_eq!(
            runs,
            vec![vec![(0.0, 0.5), (0.25, 1.0)], vec![(0.75, 1.0), (1.0, 0.5)]]
        );
    }

    #[test]
    fn a_polyline_outside_is_dropped() {
        assert!(UNIT.clip_polyline(&[(2.0, 2.0), (3.0, 2.0)]).is_empty());
        assert!(UNIT.clip_polyline(&[(0.5, 2.0), (0.5, 3.0)]).is_empty());
    }

    #[test]
    fn a_band_taller_than_the_bounds_is_cut_at_top_and_bottom() {
        let band = [(0.0, 2.0), (1.0, 2.0), (1.0, -1.0), (0.0, -1.0)];
        let clipped = UNIT.clip_polygon(&band);
        assert_eq!(clipped.len(), 4, "{clipped:?}");
        assert!(clipped.iter().all(|&p| UNIT.contains(p)), "{clipped:?}");
        assert!(UNIT
            .clip_polygon(&[(2.0, 2.0), (3.0, 2.0), (3.0, 3.0)])
            .is_empty());
    }
}
