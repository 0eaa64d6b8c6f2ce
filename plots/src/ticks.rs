//! Axis ticks: where they go (steps of 1, 2 or 5 times a power of ten, the values a reader can
//! interpolate between) and how their labels read (one precision per axis, thousands as "k" and
//! millions as "M" so that environment-step axes stay short).
//!
//! [`Ticks`] is also the axis' plotters coordinate, because plotters' own way of fixing tick
//! positions (`WithKeyPoints`) loses the label formatter that the mesh needs.

use std::ops::Range;

use plotters::coord::ranged1d::{DefaultFormatting, KeyPointHint, Ranged};
use plotters::coord::types::RangedCoordf64;

/// The ticks of one axis over `lo..hi`.
#[derive(Debug, Clone)]
pub(crate) struct Ticks {
    pub values: Vec<f64>,
    lo: f64,
    hi: f64,
    step: f64,
    scale: f64,
    suffix: &'static str,
    decimals: usize,
}

impl Ticks {
    /// About `target` ticks inside `lo..=hi` (which must be finite with `lo < hi`).
    pub fn new(lo: f64, hi: f64, target: usize) -> Self {
        let step = nice_step((hi - lo) / target.max(1) as f64);
        let first = (lo / step - 1e-9).ceil() as i64;
        let last = (hi / step + 1e-9).floor() as i64;
        // Multiples of the step rather than a running sum, so 0.1 + 0.2 never shows up as 0.30000000000000004.
        let values = (first..=last).map(|k| k as f64 * step).collect();
        let largest = lo.abs().max(hi.abs());
        let (scale, suffix) = if largest >= 1e6 {
            (1e6, "M")
        } else if largest >= 1e4 {
            (1e3, "k")
        } else {
            (1.0, "")
        };
        let decimals = (-(step / scale).log10().floor()).clamp(0.0, 9.0) as usize;
        Ticks {
            values,
            lo,
            hi,
            step,
            scale,
            suffix,
            decimals,
        }
    }

    /// The label of tick `value`: "0.5", "−1.0", "200k", "1.5M"; a true minus sign, as in print.
    pub fn label(&self, value: f64) -> String {
        if value.abs() < self.step * 1e-6 {
            return if self.suffix.is_empty() {
                format!("{:.*}", self.decimals, 0.0)
            } else {
                "0".to_string()
            };
        }
        let text = format!("{:.*}{}", self.decimals, value / self.scale, self.suffix);
        match text.strip_prefix('-') {
            Some(magnitude) => format!("\u{2212}{magnitude}"),
            None => text,
        }
    }
}

impl Ranged for Ticks {
    // Labels come from `Ticks::label` through the mesh's formatter; this default is never shown.
    type FormatOption = DefaultFormatting;
    type ValueType = f64;

    fn map(&self, value: &f64, limit: (i32, i32)) -> i32 {
        RangedCoordf64::from(self.lo..self.hi).map(value, limit)
    }

    /// The ticks for the grid and labels; no minor grid lines.
    fn key_points<Hint: KeyPointHint>(&self, hint: Hint) -> Vec<f64> {
        if hint.weight().allow_light_points() {
            Vec::new()
        } else {
            self.values.clone()
        }
    }

    fn range(&self) -> Range<f64> {
        self.lo..self.hi
    }
}

/// The smallest of 1, 2, 5 or 10 times a power of ten that is at least about `raw`.
fn nice_step(raw: f64) -> f64 {
    let magnitude = 10f64.powf(raw.log10().floor());
    let fraction = raw / magnitude;
    let nice = if fraction < 1.5 {
        1.0
    } else if fraction < 3.0 {
        2.0
    } else if fraction < 7.0 {
        5.0
    } else {
        10.0
    };
    nice * magnitude
}

#[cfg(test)]
mod tests {
    use super::*;

    fn labels(lo: f64, hi: f64) -> Vec<String> {
        let ticks = Ticks::new(lo, hi, 6);
        ticks.values.iter().map(|v| ticks.label(*v)).collect()
    }

    #[test]
    fn unit_interval_gets_tenths_or_fifths_with_one_decimal() {
        assert_eq!(labels(0.0, 1.0), ["0.0", "0.2", "0.4", "0.6", "0.8", "1.0"]);
    }

    #[test]
    fn negative_values_use_a_minus_sign() {
        assert_eq!(
            labels(-1.0, 1.0),
            ["\u{2212}1.0", "\u{2212}0.5", "0.0", "0.5", "1.0"]
        );
    }

    #[test]
    fn environment_steps_read_in_thousands_and_millions() {
        assert_eq!(
            labels(0.0, 100_000.0),
            ["0", "20k", "40k", "60k", "80k", "100k"]
        );
        assert_eq!(
            labels(0.0, 3_000_000.0),
            ["0", "0.5M", "1.0M", "1.5M", "2.0M", "2.5M", "3.0M"]
        );
    }

    #[test]
    fn ticks_stay_inside_the_range() {
        let ticks = Ticks::new(0.013, 0.171, 6);
        assert!(ticks.values.iter().all(|v| (0.013..=0.171).contains(v)));
        assert_eq!(ticks.label(ticks.values[0]), "0.02");
    }
}
