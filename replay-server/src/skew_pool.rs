//! The stored transitions Skew-Fit draws from, with their next images' log densities: a uniform
//! subset of the store scored by one VAE version, and every transition stored since, scored on
//! arrival by the version served then. Skew-Fit's VAE training images and its replay goals are drawn
//! from it with probability proportional to p(x)^alpha ([`crate::skew::Skewed`]).
//!
//! Transitions are named by their running index ([`crate::store::EpisodeStore::first_transition`]),
//! so an evicted one is recognised and dropped at the next refresh.

use rand::Rng;
use wsc_proto::stats::SkewStats;

use crate::skew::{SkewError, Skewed};

#[derive(Debug, Clone)]
pub struct SkewPool {
    alpha: f64,
    /// The VAE version that scored the subset; transitions stored later were scored by the version
    /// served when they were.
    version: u64,
    transitions: Vec<u64>,
    log_density: Vec<f64>,
    /// Running indices from here on are not scored yet.
    scored_until: u64,
    /// The distribution over `transitions`, rebuilt when they change.
    skewed: Option<Skewed>,
    /// Scores that were not finite, left out.
    dropped: u64,
}

impl SkewPool {
    /// A pool of `transitions` scored `log_density` by VAE `version`, which covers every running
    /// index below `scored_until` that it will ever cover.
    pub fn new(
        alpha: f64,
        version: u64,
        transitions: Vec<u64>,
        log_density: Vec<f64>,
        scored_until: u64,
    ) -> Result<Self, SkewError> {
        if !alpha.is_finite() || alpha > 0.0 {
            return Err(SkewError::Power(alpha));
        }
        let mut order: Vec<usize> = (0..transitions.len().min(log_density.len())).collect();
        order.sort_by_key(|&i| transitions[i]);
        let transitions: Vec<u64> = order.iter().map(|&i| transitions[i]).collect();
        let log_density: Vec<f64> = order.iter().map(|&i| log_density[i]).collect();
        let mut pool = Self {
            alpha,
            version,
            transitions: Vec::new(),
            log_density: Vec::new(),
            scored_until,
            skewed: None,
            dropped: 0,
        };
        pool.extend(&transitions, &log_density, scored_until);
        Ok(pool)
    }

    pub fn version(&self) -> u64 {
        self.version
    }

    pub fn scored_until(&self) -> u64 {
        self.scored_until
    }

    pub fn len(&self) -> usize {
        self.transitions.len()
    }

    pub fn is_empty(&self) -> bool {
        self.transitions.is_empty()
    }

    /// Adds transitions scored since (running indices up to `scored_until`). The pool stays sorted
    /// by running index: one not above the newest held is left out.
    pub fn extend(&mut self, transitions: &[u64], log_density: &[f64], scored_until: u64) {
        for (&t, &l) in transitions.iter().zip(log_density) {
            if self.transitions.last().is_some_and(|&last| t <= last) {
                continue;
            }
            if l.is_finite() {
                self.transitions.push(t);
                self.log_density.push(l);
            } else {
                self.dropped += 1;
            }
        }
        self.scored_until = self.scored_until.max(scored_until);
        self.skewed = None;
    }

    /// Drops the transitions evicted from the store (running indices below `first`) and rebuilds
    /// the distribution where it changed.
    pub fn refresh(&mut self, first: u64) {
        // Sorted (see `extend`), so the evicted lead.
        let evicted = self.transitions.partition_point(|&t| t < first);
        if evicted > 0 {
            self.transitions.drain(..evicted);
            self.log_density.drain(..evicted);
            self.skewed = None;
        }
        if self.skewed.is_none() && !self.transitions.is_empty() {
            // Every score is finite and alpha was checked, so this cannot fail.
            self.skewed = Skewed::new(&self.log_density, self.alpha).ok();
        }
    }

    /// A running index drawn from the skewed distribution; `None` before [`SkewPool::refresh`] or
    /// when the pool is empty. It may name a transition evicted since the refresh.
    pub fn sample(&self, rng: &mut impl Rng) -> Option<u64> {
        let skewed = self.skewed.as_ref()?;
        Some(self.transitions[skewed.sample(rng)])
    }

    /// What the stats report; `None` before the first refresh.
    pub fn stats(&self, score_frames_per_s: Option<f64>) -> Option<SkewStats> {
        let skewed = self.skewed.as_ref()?;
        let n = self.transitions.len();
        let entropy = skewed.entropy();
        let (lo, hi) = self
            .log_density
            .iter()
            .fold((f64::INFINITY, f64::NEG_INFINITY), |(lo, hi), &l| {
                (lo.min(l), hi.max(l))
            });
        Some(SkewStats {
            alpha: self.alpha,
            pool_version: self.version,
            pool_transitions: n as u64,
            entropy,
            normalized_entropy: if n > 1 {
                entropy / (n as f64).ln()
            } else {
                1.0
            },
            max_probability: skewed.probabilities().iter().copied().fold(0.0, f64::max),
            log_density_min: lo,
            log_density_max: hi,
            dropped_scores: self.dropped,
            score_frames_per_s,
        })
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use rand::SeedableRng;
    use rand_chacha::ChaCha8Rng;

    #[test]
    fn draws_skip_the_evicted_and_follow_the_scores() {
        let mut pool =
            SkewPool::new(-1.0, 3, vec![9, 2, 5], vec![-11.0, -10.0, -12.0], 10).unwrap();
        assert!(pool.sample(&mut ChaCha8Rng::seed_from_u64(0)).is_none());
        pool.extend(&[12, 13], &[-14.0, f64::NAN], 14);
        assert_eq!((pool.len(), pool.scored_until()), (4, 14));
        // Running indices below 6 are evicted: 9 (log p -11) and 12 (-14) are left, e^3 apart.
        pool.refresh(6);
        assert_eq!(pool.len(), 2);
        let mut rng = ChaCha8Rng::seed_from_u64(1);
        let n = 20_000;
        let twelve = (0..n).filter(|_| pool.sample(&mut rng) == Some(12)).count() as f64;
        let p = 3f64.exp() / (1.0 + 3f64.exp());
        assert!((twelve / n as f64 - p).abs() < 0.01, "{twelve}");
        let stats = pool.stats(None).unwrap();
        assert_eq!((stats.pool_version, stats.pool_transitions), (3, 2));
        assert_eq!(stats.dropped_scores, 1);
        assert_eq!(
            (stats.log_density_min, stats.log_density_max),
            (-14.0, -11.0)
        );
        assert!(stats.normalized_entropy < 1.0 && stats.normalized_entropy > 0.0);
        assert!((stats.max_probability - p).abs() < 1e-12);
        assert!(SkewPool::new(0.5, 0, vec![], vec![], 0).is_err());
    }
}
