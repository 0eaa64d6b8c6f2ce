//! Disentanglement metrics.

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

#[cfg(test)]
mod tests {
    use super::*;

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
}
