//! Several runs of one configuration (seeds) as one line with a band: the mean across runs, shaded
//! either by the seeds' spread (lowest to highest, what a handful of seeds can show honestly) or by the
//! mean's 95% confidence interval (Student's t with n - 1 degrees of freedom, the convention of the
//! paper's tables, "95% confidence over 5 seeds"; with two seeds its t of 12.7 makes it wider than
//! anything the runs did).
//!
//! Runs log at their own env-step counts, so each run's curve is interpolated linearly onto a common
//! grid over the steps every run covers; no run is extrapolated past its last point.

use crate::{BandPoint, Series};

/// Points of the common grid.
const GRID_POINTS: usize = 50;

/// What the band around a mean across seeds shows.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum SeedBand {
    /// From the lowest seed to the highest at each step.
    Range,
    /// The mean's two-sided 95% confidence interval.
    Ci95,
}

impl SeedBand {
    /// How a legend names the band.
    pub fn describe(self) -> &'static str {
        match self {
            SeedBand::Range => "band: lowest to highest",
            SeedBand::Ci95 => "95% CI",
        }
    }
}

/// The mean of `runs` (each a curve of (x, y) points with increasing x) as a series named `name`,
/// with `band` around it when there are at least two runs. `None` when the runs share no x range (or
/// a run has no finite point).
pub fn across_seeds(
    name: impl Into<String>,
    runs: &[Vec<(f64, f64)>],
    band: SeedBand,
) -> Option<Series> {
    let runs: Vec<Vec<(f64, f64)>> = runs
        .iter()
        .map(|run| {
            run.iter()
                .copied()
                .filter(|(x, y)| x.is_finite() && y.is_finite())
                .collect()
        })
        .collect();
    let first = runs.first()?;
    if runs.iter().any(Vec::is_empty) {
        return None;
    }
    if runs.len() == 1 {
        return Some(Series::new(name, first.clone()));
    }
    let start = runs.iter().map(|r| r[0].0).fold(f64::MIN, f64::max);
    let end = runs
        .iter()
        .map(|r| r[r.len() - 1].0)
        .fold(f64::MAX, f64::min);
    if start > end {
        return None;
    }
    let grid: Vec<f64> = if start == end {
        vec![start]
    } else {
        (0..GRID_POINTS)
            .map(|i| start + (end - start) * i as f64 / (GRID_POINTS - 1) as f64)
            .collect()
    };
    let n = runs.len() as f64;
    let t = student_t_975(runs.len() - 1);
    let mut points = Vec::with_capacity(grid.len());
    let mut shade = Vec::with_capacity(grid.len());
    for &x in &grid {
        let ys: Vec<f64> = runs.iter().map(|r| interpolate(r, x)).collect();
        let mean = ys.iter().sum::<f64>() / n;
        let (lo, hi) = match band {
            SeedBand::Range => (
                ys.iter().copied().fold(f64::INFINITY, f64::min),
                ys.iter().copied().fold(f64::NEG_INFINITY, f64::max),
            ),
            SeedBand::Ci95 => {
                let variance = ys.iter().map(|y| (y - mean).powi(2)).sum::<f64>() / (n - 1.0);
                let half = t * (variance / n).sqrt();
                (mean - half, mean + half)
            }
        };
        points.push((x, mean));
        shade.push(BandPoint { x, lo, hi });
    }
    Some(Series::new(name, points).with_band(shade))
}

/// The points a [`moving_mean`] of `window` averages (an even window widened by one, at least 1).
pub fn moving_mean_points(window: usize) -> usize {
    window | 1
}

/// `run` smoothed by a centred moving mean over `window` points (an even window is widened by one);
/// near the ends the mean is over the points there are, so no x is lost. A window of 0 or 1 leaves
/// the run as it is.
pub fn moving_mean(run: &[(f64, f64)], window: usize) -> Vec<(f64, f64)> {
    let half = moving_mean_points(window) / 2;
    (0..run.len())
        .map(|i| {
            let near = &run[i.saturating_sub(half)..(i + half + 1).min(run.len())];
            let mean = near.iter().map(|p| p.1).sum::<f64>() / near.len() as f64;
            (run[i].0, mean)
        })
        .collect()
}

/// `run` at `x`, linear between its neighbours; `x` must lie within the run's range.
fn interpolate(run: &[(f64, f64)], x: f64) -> f64 {
    let after = run.partition_point(|&(px, _)| px < x);
    if after == 0 {
        return run[0].1;
    }
    if after == run.len() {
        return run[run.len() - 1].1;
    }
    let (x0, y0) = run[after - 1];
    let (x1, y1) = run[after];
    if x1 == x0 {
        y1
    } else {
        y0 + (y1 - y0) * (x - x0) / (x1 - x0)
    }
}

/// The 97.5% quantile of Student's t with `df` degrees of freedom (two-sided 95%).
fn student_t_975(df: usize) -> f64 {
    const TABLE: [f64; 30] = [
        12.706, 4.303, 3.182, 2.776, 2.571, 2.447, 2.365, 2.306, 2.262, 2.228, 2.201, 2.179, 2.160,
        2.145, 2.131, 2.120, 2.110, 2.101, 2.093, 2.086, 2.080, 2.074, 2.069, 2.064, 2.060, 2.056,
        2.052, 2.048, 2.045, 2.042,
    ];
    match df {
        0 => f64::NAN,
        1..=30 => TABLE[df - 1],
        31..=60 => 2.000,
        61..=120 => 1.980,
        _ => 1.960,
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn close(a: f64, b: f64) -> bool {
        (a - b).abs() < 1e-9
    }

    #[test]
    fn two_seeds_give_their_mean_and_the_t_interval() {
        let low = vec![(0.0, 1.0), (10.0, 1.0)];
        let high = vec![(0.0, 3.0), (10.0, 3.0)];
        let series = across_seeds("WSC", &[low, high], SeedBand::Ci95).unwrap();
        let band = series.band.as_ref().unwrap();
        assert_eq!(series.points.len(), GRID_POINTS);
        assert_eq!(band.len(), GRID_POINTS);
        for (p, b) in series.points.iter().zip(band) {
            assert!(close(p.1, 2.0), "{p:?}");
            // sd = sqrt(2), so t(1) * sd / sqrt(2) = 12.706.
            assert!(
                close(b.hi - p.1, 12.706) && close(p.1 - b.lo, 12.706),
                "{b:?}"
            );
        }
        assert!(close(series.points[0].0, 0.0) && close(series.points[GRID_POINTS - 1].0, 10.0));
    }

    #[test]
    fn runs_logged_at_different_steps_meet_on_the_range_they_share() {
        // y = x on both, sampled differently: the mean is y = x and the band has no width.
        let a = vec![(0.0, 0.0), (4.0, 4.0), (10.0, 10.0)];
        let b = vec![(2.0, 2.0), (7.0, 7.0), (12.0, 12.0)];
        let c = vec![(1.0, 1.0), (9.0, 9.0), (11.0, 11.0)];
        let series = across_seeds("RIG", &[a, b, c], SeedBand::Ci95).unwrap();
        let first = series.points[0];
        let last = series.points[series.points.len() - 1];
        assert!(
            close(first.0, 2.0) && close(last.0, 10.0),
            "{first:?} {last:?}"
        );
        for (p, b) in series.points.iter().zip(series.band.as_ref().unwrap()) {
            assert!(close(p.0, p.1), "{p:?}");
            assert!(close(b.lo, b.hi), "{b:?}");
        }
    }

    #[test]
    fn one_seed_is_its_own_line_and_disjoint_runs_have_no_mean() {
        let only = vec![(0.0, 1.0), (5.0, 0.5), (f64::NAN, 2.0)];
        let series = across_seeds("one", std::slice::from_ref(&only), SeedBand::Range).unwrap();
        assert_eq!(series.points, vec![(0.0, 1.0), (5.0, 0.5)]);
        assert!(series.band.is_none());
        let early = vec![(0.0, 1.0), (1.0, 1.0)];
        let late = vec![(2.0, 1.0), (3.0, 1.0)];
        assert!(across_seeds("x", &[early, late], SeedBand::Range).is_none());
        assert!(across_seeds("x", &[], SeedBand::Range).is_none());
        assert!(across_seeds("x", &[vec![], vec![(0.0, 1.0)]], SeedBand::Range).is_none());
    }

    #[test]
    fn the_range_band_spans_the_lowest_and_highest_seed() {
        let runs = [
            vec![(0.0, 0.10), (10.0, 0.30)],
            vec![(0.0, 0.20), (10.0, 0.00)],
            vec![(0.0, 0.60), (10.0, 0.15)],
        ];
        let series = across_seeds("SkewFit", &runs, SeedBand::Range).unwrap();
        let band = series.band.as_ref().unwrap();
        assert!(close(series.points[0].1, 0.3) && close(band[0].lo, 0.1) && close(band[0].hi, 0.6));
        let last = GRID_POINTS - 1;
        assert!(close(series.points[last].1, 0.15));
        assert!(
            close(band[last].lo, 0.0) && close(band[last].hi, 0.3),
            "{:?}",
            band[last]
        );
        // Between the logged steps each run is interpolated first, then the band taken.
        for (p, b) in series.points.iter().zip(band) {
            let f = p.0 / 10.0;
            let ys = [0.1 + 0.2 * f, 0.2 - 0.2 * f, 0.6 - 0.45 * f];
            let lo = ys.iter().copied().fold(f64::INFINITY, f64::min);
            let hi = ys.iter().copied().fold(f64::NEG_INFINITY, f64::max);
            assert!(close(b.lo, lo) && close(b.hi, hi), "{b:?} at {f}");
            assert!(close(p.1, ys.iter().sum::<f64>() / 3.0), "{p:?}");
        }
    }

    #[test]
    fn the_moving_mean_is_centred_and_keeps_every_step() {
        let run = vec![(0.0, 3.0), (1.0, 0.0), (2.0, 6.0), (3.0, 3.0), (4.0, 9.0)];
        let smooth = moving_mean(&run, 3);
        let expected = [(0.0, 1.5), (1.0, 3.0), (2.0, 3.0), (3.0, 6.0), (4.0, 6.0)];
        assert_eq!(smooth.len(), run.len());
        for (got, want) in smooth.iter().zip(expected) {
            assert!(
                close(got.0, want.0) && close(got.1, want.1),
                "{got:?} {want:?}"
            );
        }
        assert_eq!(moving_mean(&run, 1), run);
        assert_eq!(moving_mean(&run, 0), run);
        // An even window is the next odd one.
        assert_eq!(moving_mean(&run, 2), smooth);
        assert!(moving_mean(&[], 5).is_empty());
    }

    #[test]
    fn the_t_quantiles_approach_the_normal_one() {
        assert!(close(student_t_975(1), 12.706));
        assert!(close(student_t_975(4), 2.776));
        assert!(student_t_975(30) > student_t_975(31));
        assert!(close(student_t_975(1000), 1.960));
        assert!(student_t_975(0).is_nan());
    }
}
