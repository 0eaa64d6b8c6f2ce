//! `[actor]`: how an actor explores, evaluates and reports.

use std::time::Duration;

use serde::{Deserialize, Serialize};

#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct ActorConfig {
    /// Fraction of exploration episodes whose goal is an encoded goal image instead of a draw from
    /// Uniform(z_min, z_max) on I (the paper uses the uniform draw only: 0).
    pub image_goal_fraction: f64,
    /// Every this many exploration episodes, one deterministic evaluation episode on a held-out goal
    /// image (true goal distance in raw units; not stored in the replay). 0 turns them off.
    pub eval_every: u64,
    /// Base seed; each episode's seed derives from it, the actor id, its epoch and the episode index.
    pub seed: u64,
    #[serde(with = "crate::seconds")]
    pub stats_every_s: Duration,
    /// How long to wait for an admission or weights answer before asking again.
    #[serde(with = "crate::seconds")]
    pub answer_timeout_s: Duration,
    /// How often a wait repeats its log line.
    #[serde(with = "crate::seconds")]
    pub wait_log_every_s: Duration,
    /// Torch threads for inference (actors usually share the machine with others).
    pub torch_threads: i32,
}

impl Default for ActorConfig {
    fn default() -> Self {
        Self {
            image_goal_fraction: 0.0,
            eval_every: 5,
            seed: 0,
            stats_every_s: Duration::from_secs(2),
            answer_timeout_s: Duration::from_secs(5),
            wait_log_every_s: Duration::from_secs(10),
            torch_threads: 1,
        }
    }
}
