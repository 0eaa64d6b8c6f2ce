//! The samples-per-insert rate limiter, with Reverb's semantics (`SampleToInsertRatio`).
//!
//! `diff = inserts * SPI - samples`. A batch of B may be sampled when at least `min_size` transitions
//! are stored and `diff - B >= SPI * min_size - window`; an episode of H steps is admitted when
//! `diff + H * SPI <= SPI * min_size + window`, where `window = tolerance_steps * SPI`. So after the
//! warm-up the learner samples SPI transitions per inserted one, within the tolerance, however many
//! actors run and however fast the learner is. The configuration is checked at start: one that could
//! reach a state where neither an episode nor a batch fits is refused with the numbers that show it.

use serde::{Deserialize, Serialize};

use wsc_config::replay::LimiterConfig;

#[derive(Debug, thiserror::Error, PartialEq)]
#[error("rate limiter configuration refused: {0}")]
pub struct LimiterError(pub String);

/// Why the limiter holds an insert or a sample back.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum NotNow {
    #[error("the learner is behind: {owed:.0} samples owed, the window allows {window:.0} (waiting for it to sample)")]
    LearnerBehind { owed: f64, window: f64 },
    #[error("batch {batch} exceeds the limiter's max_batch {max}")]
    BatchTooLarge { batch: u32, max: u32 },
    #[error("warming up: {stored} of {min_size} transitions stored")]
    WarmingUp { stored: u64, min_size: u64 },
    #[error("the actors are behind: sampling {batch} more would exceed the ratio of {samples_per_insert} samples per insert by more than the tolerance (waiting for new episodes)")]
    ActorsBehind { batch: u32, samples_per_insert: f64 },
}

/// The counters a checkpoint carries, so the ratio continues after a restore instead of firing a burst
/// of updates on old data (sheeprl#280).
#[derive(Debug, Clone, Copy, Default, PartialEq, Serialize, Deserialize)]
pub struct LimiterCounters {
    pub inserts: u64,
    pub samples: u64,
}

#[derive(Debug, Clone)]
pub struct RateLimiter {
    config: LimiterConfig,
    counters: LimiterCounters,
}

impl RateLimiter {
    /// Validates `config` for a store of `capacity` transitions fed with episodes of at most
    /// `max_episode_steps` steps.
    pub fn new(
        config: &LimiterConfig,
        capacity: u64,
        max_episode_steps: u64,
    ) -> Result<Self, LimiterError> {
        let c = config;
        let refuse = |why: String| Err(LimiterError(why));
        if !(c.samples_per_insert > 0.0 && c.samples_per_insert.is_finite()) {
            return refuse(format!(
                "samples_per_insert is {}; it must be a positive number",
                c.samples_per_insert
            ));
        }
        if c.max_batch == 0 {
            return refuse("max_batch is 0".into());
        }
        if c.min_size == 0 {
            return refuse(
                "min_size is 0; at least one transition must be stored to sample".into(),
            );
        }
        if c.min_size > capacity {
            return refuse(format!(
                "min_size {} exceeds the capacity of {capacity} transitions: the store could never \
                 hold enough to serve a batch",
                c.min_size
            ));
        }
        let h = max_episode_steps as f64;
        if c.tolerance_steps < h {
            return refuse(format!(
                "tolerance_steps {} is below one episode ({max_episode_steps} steps): during the \
                 warm-up the last episode before min_size would never be admitted",
                c.tolerance_steps
            ));
        }
        let window = c.tolerance_steps * c.samples_per_insert;
        let needed = h * c.samples_per_insert + c.max_batch as f64;
        if 2.0 * window < needed {
            let steps = (needed / (2.0 * c.samples_per_insert)).ceil();
            return refuse(format!(
                "the tolerance window (2 x {} steps x {} samples per insert = {} samples) cannot hold \
                 one episode ({max_episode_steps} x {} samples) plus one batch of {}: the actors and \
                 the learner could both wait for each other forever. Raise tolerance_steps to at \
                 least {steps}",
                c.tolerance_steps,
                c.samples_per_insert,
                2.0 * window,
                c.samples_per_insert,
                c.max_batch
            ));
        }
        Ok(Self {
            config: c.clone(),
            counters: LimiterCounters::default(),
        })
    }

    pub fn counters(&self) -> LimiterCounters {
        self.counters
    }

    pub fn restore(&mut self, counters: LimiterCounters) {
        self.counters = counters;
    }

    /// `inserts * SPI - samples`.
    pub fn diff(&self) -> f64 {
        self.counters.inserts as f64 * self.config.samples_per_insert - self.counters.samples as f64
    }

    fn window(&self) -> f64 {
        self.config.tolerance_steps * self.config.samples_per_insert
    }

    fn centre(&self) -> f64 {
        self.config.min_size as f64 * self.config.samples_per_insert
    }

    /// May an actor start an episode of `steps` steps now? `Err` says why not.
    pub fn may_insert(&self, steps: u64) -> Result<(), NotNow> {
        let after = self.diff() + steps as f64 * self.config.samples_per_insert;
        let max = self.centre() + self.window();
        if after <= max {
            Ok(())
        } else {
            Err(NotNow::LearnerBehind {
                owed: after - self.centre(),
                window: self.window(),
            })
        }
    }

    /// May a batch of `batch` be sampled from `stored` transitions now? `Err` says why not.
    pub fn may_sample(&self, stored: u64, batch: u32) -> Result<(), NotNow> {
        if batch > self.config.max_batch {
            return Err(NotNow::BatchTooLarge {
                batch,
                max: self.config.max_batch,
            });
        }
        if stored < self.config.min_size {
            return Err(NotNow::WarmingUp {
                stored,
                min_size: self.config.min_size,
            });
        }
        let after = self.diff() - batch as f64;
        let min = self.centre() - self.window();
        if after >= min {
            Ok(())
        } else {
            Err(NotNow::ActorsBehind {
                batch,
                samples_per_insert: self.config.samples_per_insert,
            })
        }
    }

    pub fn record_insert(&mut self, transitions: u64) {
        self.counters.inserts += transitions;
    }

    pub fn record_sample(&mut self, transitions: u64) {
        self.counters.samples += transitions;
    }

    pub fn max_batch(&self) -> u32 {
        self.config.max_batch
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn config(spi: f64, min_size: u64, tolerance: f64, batch: u32) -> LimiterConfig {
        LimiterConfig {
            samples_per_insert: spi,
            min_size,
            tolerance_steps: tolerance,
            max_batch: batch,
        }
    }

    #[test]
    fn holds_the_ratio_after_the_warm_up() {
        let mut l = RateLimiter::new(&config(4.0, 100, 60.0, 16), 1000, 50).unwrap();
        // Warm-up: inserts are admitted up to min_size + tolerance, nothing may be sampled.
        assert!(matches!(l.may_sample(0, 16), Err(NotNow::WarmingUp { .. })));
        let mut stored = 0;
        while l.may_insert(50).is_ok() {
            l.record_insert(50);
            stored += 50;
        }
        assert!((100..=160).contains(&stored), "{stored}");
        assert!(matches!(
            l.may_insert(50),
            Err(NotNow::LearnerBehind { .. })
        ));
        // Sample until refused; the sampled count then matches the ratio within the window.
        let mut sampled = 0;
        while l.may_sample(stored, 16).is_ok() {
            l.record_sample(16);
            sampled += 16;
        }
        let owed = (stored - 100) as f64 * 4.0;
        assert!(
            (sampled as f64 - owed).abs() <= 60.0 * 4.0 + 16.0,
            "{sampled} vs {owed}"
        );
        assert!(matches!(
            l.may_sample(stored, 16),
            Err(NotNow::ActorsBehind { .. })
        ));
        assert!(l.may_insert(50).is_ok());
    }

    #[test]
    fn configurations_that_could_deadlock_are_refused_with_a_reason() {
        // One update of 1024 per env step, episodes of 50: a window of 100 steps cannot hold an
        // episode plus a batch.
        let e = RateLimiter::new(&config(1.0, 100, 100.0, 1024), 10_000, 50).unwrap_err();
        assert!(e.0.contains("Raise tolerance_steps to at least 537"), "{e}");
        let e = RateLimiter::new(&config(1.0, 20_000, 100.0, 8), 10_000, 50).unwrap_err();
        assert!(e.0.contains("exceeds the capacity"), "{e}");
        let e = RateLimiter::new(&config(1.0, 10, 20.0, 8), 10_000, 50).unwrap_err();
        assert!(e.0.contains("below one episode"), "{e}");
        assert!(RateLimiter::new(&config(0.0, 10, 100.0, 8), 100, 50).is_err());
        // The defaults are consistent for every task's horizon.
        let d = LimiterConfig::default();
        RateLimiter::new(&d, 100_000, 100).unwrap();
    }

    #[test]
    fn never_stuck_with_the_tightest_accepted_window() {
        // Brute force a random schedule at the edge of validity: some side can always move.
        let c = config(3.0, 40, 30.0, 32);
        let mut l = RateLimiter::new(&c, 1000, 20).unwrap();
        let mut stored = 0u64;
        for step in 0..10_000u64 {
            let insert = l.may_insert(20).is_ok();
            let sample = l.may_sample(stored, 32).is_ok();
            assert!(insert || sample, "stuck at step {step}: {:?}", l.counters());
            if insert && (step % 3 != 0 || !sample) {
                l.record_insert(20);
                stored = (stored + 20).min(1000);
            } else {
                l.record_sample(32);
            }
        }
    }
}
