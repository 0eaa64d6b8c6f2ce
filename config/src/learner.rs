//! `[learner]`: batch size, publishing, checkpoints and logs of the learner.

use std::time::Duration;

use serde::{Deserialize, Serialize};

use crate::device::DeviceChoice;

#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct LearnerConfig {
    /// Transitions per update (the paper: 1024).
    pub batch_size: u32,
    /// Publish the policy every this many updates.
    pub publish_every: u64,
    /// Batches fetched ahead of the update that needs them.
    pub prefetch: usize,
    /// Seconds before a sample request without an answer is retried.
    #[serde(with = "crate::seconds")]
    pub request_timeout_s: Duration,
    #[serde(with = "crate::seconds")]
    pub checkpoint_every_s: Duration,
    /// Seconds between `metrics.jsonl` lines.
    #[serde(with = "crate::seconds")]
    pub log_every_s: Duration,
    #[serde(with = "crate::seconds")]
    pub stats_every_s: Duration,
    #[serde(with = "crate::seconds")]
    pub wait_log_every_s: Duration,
    /// Torch's intra-op threads for the updates. 0 (the default) chooses on the CPU by timing the update
    /// on one thread and on every core before training: every core only where that is at least 1.4x
    /// faster, since a team that returns less takes more from the actors sharing the cores than it
    /// gives the learner.
    pub torch_threads: i32,
    /// Where the updates run: `auto` takes a CUDA GPU when libtorch sees one.
    pub device: DeviceChoice,
    /// Seed of the network initialisation and of the updates' noise.
    pub seed: i64,
}

impl Default for LearnerConfig {
    fn default() -> Self {
        Self {
            batch_size: 1024,
            publish_every: 100,
            prefetch: 2,
            request_timeout_s: Duration::from_secs(10),
            checkpoint_every_s: Duration::from_secs(120),
            log_every_s: Duration::from_secs(10),
            stats_every_s: Duration::from_secs(2),
            wait_log_every_s: Duration::from_secs(10),
            torch_threads: 0,
            device: DeviceChoice::Auto,
            seed: 0,
        }
    }
}

/// A `[learner]` setting that cannot work.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum LearnerConfigError {
    #[error("learner.batch_size {got} outside 1..={max}")]
    BatchSize { got: u32, max: u32 },
    #[error("learner.{key} must be at least 1")]
    Zero { key: &'static str },
}

impl LearnerConfig {
    pub fn validate(&self) -> Result<(), LearnerConfigError> {
        let max = wsc_proto::messages::SampleRequest::MAX_BATCH;
        if self.batch_size == 0 || self.batch_size > max {
            return Err(LearnerConfigError::BatchSize {
                got: self.batch_size,
                max,
            });
        }
        if self.publish_every == 0 {
            return Err(LearnerConfigError::Zero {
                key: "publish_every",
            });
        }
        if self.prefetch == 0 {
            return Err(LearnerConfigError::Zero { key: "prefetch" });
        }
        Ok(())
    }
}
