//! How closely a method's goal-space distance follows the true one (the paper's "latent vs true
//! distance" analysis): every step of every evaluation episode gives a pair, the true distance to the
//! goal and the distance between the achieved and the goal latent. A goal space whose distance tracks
//! the true one gives a reward that says how far the goal is; one that does not, a reward the policy
//! cannot use. `wsc eval` reports the correlations in `eval.json` and draws `latent_vs_true.png`.

use std::path::Path;

use serde::{Deserialize, Serialize};
use wsc_plots::{BandPoint, LineFigure, Series};

/// Steps per point of the figure are equal: each bin holds the same share of the pairs, sorted by true
/// distance.
const BINS: usize = 12;

#[derive(Debug, Clone, Serialize, Deserialize)]
pub struct LatentVsTrue {
    /// Pairs (episode steps) summarised.
    pub steps: usize,
    pub pearson: f64,
    /// Rank correlation: whether the latent distance orders states as the true one does.
    pub spearman: f64,
    pub bins: Vec<Bin>,
}

#[derive(Debug, Clone, Serialize, Deserialize)]
pub struct Bin {
    /// Mean true distance of the bin's steps.
    pub true_distance: f64,
    pub latent_mean: f64,
    pub latent_std: f64,
    pub steps: usize,
}

/// `pairs` are (true distance, latent distance); `None` when fewer than two are finite.
pub fn summarise(pairs: &[(f64, f64)]) -> Option<LatentVsTrue> {
    let mut pairs: Vec<(f64, f64)> = pairs
        .iter()
        .copied()
        .filter(|(t, l)| t.is_finite() && l.is_finite())
        .collect();
    if pairs.len() < 2 {
        return None;
    }
    pairs.sort_by(|a, b| a.0.total_cmp(&b.0));
    let (truth, latent): (Vec<f64>, Vec<f64>) = pairs.iter().copied().unzip();
    let bins = (0..BINS.min(pairs.len()))
        .map(|b| {
            let slice = &pairs[b * pairs.len() / BINS.min(pairs.len())
                ..(b + 1) * pairs.len() / BINS.min(pairs.len())];
            let n = slice.len() as f64;
            let mean_true = slice.iter().map(|p| p.0).sum::<f64>() / n;
            let mean = slice.iter().map(|p| p.1).sum::<f64>() / n;
            let var = slice.iter().map(|p| (p.1 - mean).powi(2)).sum::<f64>() / n;
            Bin {
                true_distance: mean_true,
                latent_mean: mean,
                latent_std: var.sqrt(),
                steps: slice.len(),
            }
        })
        .collect();
    Some(LatentVsTrue {
        steps: pairs.len(),
        pearson: pearson(&truth, &latent),
        spearman: pearson(&ranks(&truth), &ranks(&latent)),
        bins,
    })
}

fn pearson(x: &[f64], y: &[f64]) -> f64 {
    let n = x.len() as f64;
    let (mx, my) = (x.iter().sum::<f64>() / n, y.iter().sum::<f64>() / n);
    let cov: f64 = x.iter().zip(y).map(|(a, b)| (a - mx) * (b - my)).sum();
    let vx: f64 = x.iter().map(|a| (a - mx).powi(2)).sum();
    let vy: f64 = y.iter().map(|b| (b - my).powi(2)).sum();
    cov / (vx * vy).sqrt()
}

/// Ranks from 1, ties sharing their mean rank.
fn ranks(v: &[f64]) -> Vec<f64> {
    let mut order: Vec<usize> = (0..v.len()).collect();
    order.sort_by(|&a, &b| v[a].total_cmp(&v[b]));
    let mut out = vec![0.0; v.len()];
    let mut i = 0;
    while i < order.len() {
        let mut j = i;
        while j + 1 < order.len() && v[order[j + 1]] == v[order[i]] {
            j += 1;
        }
        let rank = (i + j) as f64 / 2.0 + 1.0;
        for &k in &order[i..=j] {
            out[k] = rank;
        }
        i = j + 1;
    }
    out
}

/// The binned latent distance against the true one, with a band of one standard deviation.
pub fn write_figure(
    summary: &LatentVsTrue,
    title: &str,
    true_label: &str,
    path: &Path,
) -> anyhow::Result<()> {
    let mut figure = LineFigure::new(
        format!(
            "{title}: goal-space against true distance (Pearson {:.2}, Spearman {:.2}, {} steps)",
            summary.pearson, summary.spearman, summary.steps
        ),
        true_label,
        "distance to the goal in the goal space",
    );
    let points = summary
        .bins
        .iter()
        .map(|b| (b.true_distance, b.latent_mean))
        .collect();
    let band = summary
        .bins
        .iter()
        .map(|b| BandPoint {
            x: b.true_distance,
            lo: b.latent_mean - b.latent_std,
            hi: b.latent_mean + b.latent_std,
        })
        .collect();
    figure.series =
        vec![Series::new("mean of each twelfth of the steps, +- 1 sd", points).with_band(band)];
    figure.legend = wsc_plots::LegendCorner::UpperLeft;
    wsc_plots::write_line_figure(&figure, path)?;
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_monotone_goal_space_ranks_perfectly_and_bins_follow_it() {
        // Latent distance the square of the true one: Spearman exactly 1, Pearson below it.
        let pairs: Vec<(f64, f64)> = (0..240)
            .map(|i| (i as f64 / 240.0, (i as f64 / 240.0).powi(2)))
            .collect();
        let s = summarise(&pairs).unwrap();
        assert_eq!(s.steps, 240);
        assert!((s.spearman - 1.0).abs() < 1e-12, "{}", s.spearman);
        assert!(s.pearson > 0.9 && s.pearson < 1.0, "{}", s.pearson);
        assert_eq!(s.bins.len(), BINS);
        assert!(s.bins.iter().all(|b| b.steps == 20));
        assert!(s
            .bins
            .windows(2)
            .all(|w| w[1].latent_mean > w[0].latent_mean));
    }

    #[test]
    fn an_unrelated_goal_space_does_not_correlate_and_nan_steps_are_left_out() {
        // Latent distance independent of the true one (a fixed permutation of it).
        let n = 997;
        let mut pairs: Vec<(f64, f64)> =
            (0..n).map(|i| (i as f64, ((i * 389) % n) as f64)).collect();
        pairs.push((f64::NAN, 1.0));
        let s = summarise(&pairs).unwrap();
        assert_eq!(s.steps, n);
        assert!(s.pearson.abs() < 0.1 && s.spearman.abs() < 0.1, "{s:?}");
        assert!(summarise(&[(1.0, 2.0)]).is_none());
    }

    #[test]
    fn ties_share_their_mean_rank() {
        assert_eq!(ranks(&[3.0, 1.0, 3.0, 2.0]), vec![3.5, 1.0, 3.5, 2.0]);
    }
}
