//! `[sac]`: the soft actor-critic's hyperparameters and arithmetic, which the learner and every actor
//! must agree on (they decide the policy's shape). Defaults are the paper's.

use serde::{Deserialize, Serialize};

use crate::precision::PrecisionChoice;

/// SAC settings; defaults are the paper's (DESIGN section 8, reference section 4.3).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct SacConfig {
    /// Hidden layer widths of the policy and of each critic.
    pub hidden: Vec<i64>,
    pub discount: f64,
    /// Polyak rate of the target critics, applied every update.
    pub tau: f64,
    pub policy_lr: f64,
    pub q_lr: f64,
    pub alpha_lr: f64,
    pub reward_scale: f64,
    /// Entropy target; `None` means -|A|.
    pub target_entropy: Option<f64>,
    /// The policy's log standard deviation is clamped to this range.
    pub log_std_min: f64,
    pub log_std_max: f64,
    /// Arithmetic of the hidden layers: "auto", "f32", or "bf16" (bfloat16 products, fp32 everything
    /// else).
    pub precision: PrecisionChoice,
}

impl Default for SacConfig {
    fn default() -> Self {
        Self {
            hidden: vec![400, 300],
            discount: 0.99,
            tau: 0.001,
            policy_lr: 1e-3,
            q_lr: 1e-3,
            alpha_lr: 1e-3,
            reward_scale: 1.0,
            target_entropy: None,
            log_std_min: -20.0,
            log_std_max: 2.0,
            precision: PrecisionChoice::Auto,
        }
    }
}

/// A `[sac]` setting outside the range SAC can train with.
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
#[error("{key} {rule} (in the [sac] section)")]
pub struct InvalidSac {
    pub key: &'static str,
    pub rule: &'static str,
}

impl SacConfig {
    pub fn validate(&self) -> Result<(), InvalidSac> {
        let bad = |key, rule| Err(InvalidSac { key, rule });
        if self.hidden.is_empty() || self.hidden.iter().any(|&h| h <= 0) {
            return bad("hidden", "must list at least one positive width");
        }
        if !(0.0..=1.0).contains(&self.discount) {
            return bad("discount", "must lie in [0, 1]");
        }
        if !(self.tau > 0.0 && self.tau <= 1.0) {
            return bad("tau", "must lie in (0, 1]");
        }
        for (key, lr) in [
            ("policy_lr", self.policy_lr),
            ("q_lr", self.q_lr),
            ("alpha_lr", self.alpha_lr),
        ] {
            if !(lr > 0.0 && lr.is_finite()) {
                return bad(key, "must be a positive number");
            }
        }
        if self.log_std_min >= self.log_std_max {
            return bad("log_std_min", "must be below log_std_max");
        }
        Ok(())
    }
}
