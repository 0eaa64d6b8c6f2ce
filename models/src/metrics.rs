//! Disentanglement metrics, and the median the timings report.

/// The middle value (the upper one of an even count); sorts `values`.
pub fn median(values: &mut [f64]) -> f64 {
    values.sort_by(f64::total_cmp);
    values[values.len() / 2]
}

/// Pearson correlation of two equally long series; NaN when either is constant.
pub fn pearson(x: &[f64], y: &[f64]) -> f64 {
    let n = x.len().min(y.len()) as f64;
    let (mx, my) = (x.iter().sum::<f64>() / n, y.iter().sum::<f64>() / n);
    let (mut sxy, mut sxx, mut syy) = (0.0, 0.0, 0.0);
    for (a, b) in x.iter().zip(y) {
        sxy += (a - mx) * (b - my);
        sxx += (a - mx) * (a - mx);
        syy += (b - my) * (b - my);
    }
    sxy / (sxx * syy).sqrt()
}

/// Pearson correlation of latent dimension k with factor k, for every k (the reference's
/// `pearsonr_correlation_k_k`). `latents` and `factors` are row-major M x K.
pub fn diagonal_correlations(latents: &[f32], factors: &[f32], k: usize) -> Vec<f64> {
    (0..k)
        .map(|j| {
            let column = |m: &[f32]| {
                m.iter()
                    .skip(j)
                    .step_by(k)
                    .map(|&v| f64::from(v))
                    .collect::<Vec<_>>()
            };
            pearson(&column(latents), &column(factors))
        })
        .collect()
}

/// For each factor, the latent dimension whose Pearson correlation with it is largest in magnitude,
/// and that correlation (signed; NaN dimensions are skipped, and a factor no dimension correlates with
/// gets dimension 0 and NaN). `latents` is row-major M x `l`, `factors` row-major M x `k`. This is how
/// the paper reads an entangled VAE's latents against the true factors (its interpretability study
/// sweeps the dimensions most correlated with the object's coordinates).
pub fn most_correlated_dimensions(
    latents: &[f32],
    l: usize,
    factors: &[f32],
    k: usize,
) -> Vec<(usize, f64)> {
    let column = |m: &[f32], width: usize, j: usize| -> Vec<f64> {
        m.iter()
            .skip(j)
            .step_by(width)
            .map(|&v| f64::from(v))
            .collect()
    };
    let dims: Vec<Vec<f64>> = (0..l).map(|d| column(latents, l, d)).collect();
    (0..k)
        .map(|j| {
            let factor = column(factors, k, j);
            dims.iter()
                .enumerate()
                .map(|(d, x)| (d, pearson(x, &factor)))
                .filter(|(_, r)| r.is_finite())
                .max_by(|a, b| a.1.abs().total_cmp(&b.1.abs()))
                .unwrap_or((0, f64::NAN))
        })
        .collect()
}

/// Per factor, the fraction of labelled pairs whose latents are ordered as their rank label says
/// (label 1: the first image's factor is the smaller), over the pairs whose label is `known` (all when
/// `None`); `None` for factors without labels or without a known label. It needs only the weak labels,
/// so it measures an encoder on data without true factor values. `latents` is row-major M x K, `labels`
/// and `known` row-major (pairs) x K.
pub fn pair_agreement(
    latents: &[f32],
    k: usize,
    pairs: &[[usize; 2]],
    labels: &[u8],
    known: Option<&[bool]>,
    labelled: &[bool],
) -> Vec<Option<f64>> {
    (0..k)
        .map(|j| {
            if !labelled[j] {
                return None;
            }
            let (mut agreeing, mut counted) = (0usize, 0usize);
            for (i, ([a, b], row)) in pairs.iter().zip(labels.chunks_exact(k)).enumerate() {
                if known.is_some_and(|known| !known[i * k + j]) {
                    continue;
                }
                counted += 1;
                agreeing +=
                    usize::from(u8::from(latents[a * k + j] < latents[b * k + j]) == row[j]);
            }
            (counted > 0).then(|| agreeing as f64 / counted as f64)
        })
        .collect()
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_most_correlated_dimension_is_found_per_factor_with_its_sign() {
        // Three latent dimensions: a constant, minus factor 1, and factor 0 plus a little of factor 1.
        let rows: Vec<(f32, f32)> = (0..20).map(|i| (i as f32, ((i * 7) % 11) as f32)).collect();
        let factors: Vec<f32> = rows.iter().flat_map(|&(a, b)| [a, b]).collect();
        let latents: Vec<f32> = rows
            .iter()
            .flat_map(|&(a, b)| [1.0, -b, a + 0.1 * b])
            .collect();
        let best = most_correlated_dimensions(&latents, 3, &factors, 2);
        assert_eq!(best[0].0, 2);
        assert!(best[0].1 > 0.99, "{best:?}");
        assert_eq!(best[1].0, 1);
        assert!((best[1].1 + 1.0).abs() < 1e-12, "{best:?}");
        let none = most_correlated_dimensions(&[1.0; 20], 1, &factors, 2);
        assert!(none.iter().all(|&(d, r)| d == 0 && r.is_nan()));
    }

    #[test]
    fn pearson_matches_hand_computed_values() {
        assert!((pearson(&[1.0, 2.0, 3.0], &[2.0, 4.0, 6.5]) - 0.99795).abs() < 1e-4);
        assert!((pearson(&[1.0, 2.0, 3.0], &[3.0, 2.0, 1.0]) + 1.0).abs() < 1e-12);
        assert!(pearson(&[1.0, 1.0], &[1.0, 2.0]).is_nan());
        let latents = [0.1f32, 5.0, 0.2, 4.0, 0.3, 3.0];
        let factors = [1.0f32, 1.0, 2.0, 2.0, 3.0, 3.0];
        let c = diagonal_correlations(&latents, &factors, 2);
        assert!(
            (c[0] - 1.0).abs() < 1e-6 && (c[1] + 1.0).abs() < 1e-6,
            "{c:?}"
        );
    }

    #[test]
    fn pair_agreement_counts_pairs_ordered_as_labelled() {
        // Three images, K = 2: latent 0 rises with the image index, latent 1 falls.
        let latents = [0.0f32, 2.0, 1.0, 1.0, 2.0, 0.0];
        let pairs = [[0, 1], [1, 2], [2, 0], [0, 2]];
        // Factor 0's labels say "first smaller" for the first two and the last pair, matching latent 0
        // on all four; the same labels for factor 1, whose latent runs the other way, match none.
        let labels = [1, 1, 1, 1, 0, 0, 1, 1];
        let a = pair_agreement(&latents, 2, &pairs, &labels, None, &[true, true]);
        assert_eq!(a, vec![Some(1.0), Some(0.0)]);
        // Factor 0 labels the last two pairs the wrong way round; factor 1 is unlabelled.
        let half = [1, 1, 1, 0, 1, 1, 0, 0];
        let a = pair_agreement(&latents, 2, &pairs, &half, None, &[true, false]);
        assert_eq!(a, vec![Some(0.5), None]);
        // Unknown labels are not counted: masking the two wrong ones leaves factor 0 in full agreement,
        // and a factor with no known label has no agreement at all.
        let known = [true, false, true, false, false, false, false, false];
        let a = pair_agreement(&latents, 2, &pairs, &half, Some(&known), &[true, true]);
        assert_eq!(a, vec![Some(1.0), None]);
    }
}
