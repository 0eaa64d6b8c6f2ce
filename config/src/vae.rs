//! `[vae]`: the observation VAE's training on replay images during phase 2. The reference trains it for
//! every method (reference section 4.4): after each epoch of 500 exploration steps it runs the number of
//! batches its schedule gives for that epoch, then re-encodes the replay. Defaults are rlkit's Skew-Fit
//! examples (`examples/skewfit/sawyer_{push,pickup,door}.py`), which the paper's baselines use.

use serde::{Deserialize, Serialize};

#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct OnlineVaeConfig {
    /// Train the VAE on replay images in phase 2, as the reference does for every method (the
    /// replay server trains it beside the images and re-encodes what it stores with each version);
    /// `false` keeps the phase-1 VAE for the whole run; `"auto"` trains it for the baselines, whose
    /// goals and rewards live in its space, and keeps it for WSC, whose goals and rewards are the
    /// disentangled encoder's (see [`OnlineChoice`]).
    pub online: OnlineChoice,
    /// Batches per epoch: `auto` is the reference's for the task family (Push `custom_schedule_2`,
    /// Pickup and Door `custom_schedule`).
    pub schedule: ScheduleChoice,
    /// Exploration env steps per epoch (rlkit's `num_expl_steps_per_train_loop`, 500).
    pub epoch_env_steps: u64,
    /// Images per batch (rlkit's `ConvVAETrainer` default, 128).
    pub batch_size: u32,
    /// Adam's learning rate (the examples' `online_vae_trainer_kwargs`, 1e-3).
    pub lr: f64,
    /// KL weight; unset keeps the phase-1 VAE's (the examples: 20 Push and Door, 30 Pickup).
    pub beta: Option<f64>,
    /// Actors wait for admission while the VAE is more than this many batches behind its schedule,
    /// as the samples-per-insert limiter holds SAC's ratio: the reference trains the VAE between
    /// epochs, so the environment never runs ahead of it. 1000 lets actors run one early epoch ahead.
    pub max_behind_batches: u64,
}

impl Default for OnlineVaeConfig {
    fn default() -> Self {
        Self {
            online: OnlineChoice::Set(true),
            schedule: ScheduleChoice::Auto,
            epoch_env_steps: 500,
            batch_size: 128,
            lr: 1e-3,
            beta: None,
            max_behind_batches: 1000,
        }
    }
}

/// `online` as the run file says it: `true`, `false` or `"auto"`.
///
/// `"auto"` is for short runs such as compose's default: there WSC's policy learns faster on the
/// phase-1 VAE, because every version the online VAE serves moves the observation latents the policy
/// and critics were fitted on (push1 at 40,000 env steps, `results/training.md`), while its goals and
/// rewards never depend on the VAE. The baselines' goals, rewards and (Skew-Fit's) skew are the VAE's
/// own, so they keep training it.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(untagged)]
pub enum OnlineChoice {
    Set(bool),
    Auto(AutoKeyword),
}

/// The string `"auto"`.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum AutoKeyword {
    Auto,
}

impl OnlineChoice {
    /// Whether the VAE trains online, for a method whose goals do (`goals_in_vae`) or do not live in
    /// the VAE's space.
    pub fn resolve(self, goals_in_vae: bool) -> bool {
        match self {
            Self::Set(online) => online,
            Self::Auto(AutoKeyword::Auto) => goals_in_vae,
        }
    }
}

/// `schedule` as the run file says it.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum ScheduleChoice {
    /// The reference's schedule for the task's family.
    #[default]
    Auto,
    CustomSchedule,
    #[serde(rename = "custom_schedule_2")]
    CustomSchedule2,
}

impl ScheduleChoice {
    /// The schedule itself, with `family_default` standing in for `auto`.
    pub fn or(self, family_default: VaeSchedule) -> VaeSchedule {
        match self {
            Self::Auto => family_default,
            Self::CustomSchedule => VaeSchedule::CustomSchedule,
            Self::CustomSchedule2 => VaeSchedule::CustomSchedule2,
        }
    }
}

/// rlkit's `vae_schedules`: how many batches the VAE trains on after epoch `e`.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum VaeSchedule {
    /// `custom_schedule` (Pickup, Door): 1000 batches in epochs 0-9, 200 in 10-299, then 200 in every
    /// third epoch.
    CustomSchedule,
    /// `custom_schedule_2` (Push): 1000 batches in epochs 0-9, 200 in 10-99, then 200 in every second
    /// epoch.
    CustomSchedule2,
}

impl VaeSchedule {
    pub fn name(self) -> &'static str {
        match self {
            Self::CustomSchedule => "custom_schedule",
            Self::CustomSchedule2 => "custom_schedule_2",
        }
    }

    /// Batches trained after epoch `epoch` (0 when the schedule skips it).
    pub fn batches(self, epoch: u64) -> u64 {
        let (steady_until, every) = match self {
            Self::CustomSchedule => (300, 3),
            Self::CustomSchedule2 => (100, 2),
        };
        match epoch {
            e if e < 10 => 1000,
            e if e < steady_until => 200,
            e if e.is_multiple_of(every) => 200,
            _ => 0,
        }
    }

    /// Batches trained after epochs `0..epochs` together: what a trainer that has seen `epochs`
    /// epochs end owes, so one that restarts or falls behind knows how far to catch up.
    pub fn batches_through(self, epochs: u64) -> u64 {
        (0..epochs).map(|e| self.batches(e)).sum()
    }
}

/// Epochs completed at `env_steps`, counted from the end of the warm-up (`warmup_env_steps`, the
/// replay's first servable size), each `epoch_env_steps` long.
pub fn epochs_completed(env_steps: u64, warmup_env_steps: u64, epoch_env_steps: u64) -> u64 {
    env_steps.saturating_sub(warmup_env_steps) / epoch_env_steps.max(1)
}

/// A `[vae]` setting that cannot work.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum InvalidVae {
    #[error("vae.{key} must be at least 1")]
    Zero { key: &'static str },
    #[error("vae.{key} is {value}; it must be finite and {bound}")]
    Value {
        key: &'static str,
        value: f64,
        bound: &'static str,
    },
}

impl OnlineVaeConfig {
    pub fn validate(&self) -> Result<(), InvalidVae> {
        for (key, value) in [
            ("epoch_env_steps", self.epoch_env_steps),
            ("batch_size", u64::from(self.batch_size)),
        ] {
            if value == 0 {
                return Err(InvalidVae::Zero { key });
            }
        }
        if !(self.lr.is_finite() && self.lr > 0.0) {
            return Err(InvalidVae::Value {
                key: "lr",
                value: self.lr,
                bound: "above 0",
            });
        }
        if let Some(beta) = self.beta.filter(|b| !(b.is_finite() && *b >= 0.0)) {
            return Err(InvalidVae::Value {
                key: "beta",
                value: beta,
                bound: "at least 0",
            });
        }
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_schedules_are_rlkits() {
        use VaeSchedule::*;
        for (epoch, first, second) in [
            (0, 1000, 1000),
            (9, 1000, 1000),
            (10, 200, 200),
            (99, 200, 200),
            (100, 200, 200),
            (101, 200, 0),
            (102, 200, 200),
            (299, 200, 0),
            (300, 200, 200),
            (301, 0, 0),
            (302, 0, 200),
            (303, 200, 0),
        ] {
            assert_eq!(
                CustomSchedule.batches(epoch),
                first,
                "custom_schedule({epoch})"
            );
            assert_eq!(
                CustomSchedule2.batches(epoch),
                second,
                "custom_schedule_2({epoch})"
            );
        }
        // Over the reference's 1000 epochs: 10 x 1000 + 290 x 200 + 234 x 200, and 10 x 1000 + 90 x
        // 200 + 450 x 200.
        assert_eq!(CustomSchedule.batches_through(1000), 114_800);
        assert_eq!(CustomSchedule2.batches_through(1000), 118_000);
        assert_eq!(CustomSchedule2.batches_through(0), 0);
        assert_eq!(CustomSchedule2.batches_through(11), 10_200);
    }

    #[test]
    fn epochs_count_from_the_end_of_the_warm_up() {
        assert_eq!(epochs_completed(0, 10_000, 500), 0);
        assert_eq!(epochs_completed(10_499, 10_000, 500), 0);
        assert_eq!(epochs_completed(10_500, 10_000, 500), 1);
        assert_eq!(epochs_completed(u64::MAX, 0, 1), u64::MAX);
        assert_eq!(
            epochs_completed(7, 0, 0),
            7,
            "a zero length is refused earlier"
        );
    }

    #[test]
    fn auto_is_the_familys_schedule_and_bad_values_are_named() {
        assert_eq!(
            ScheduleChoice::Auto.or(VaeSchedule::CustomSchedule),
            VaeSchedule::CustomSchedule
        );
        assert_eq!(
            ScheduleChoice::CustomSchedule2.or(VaeSchedule::CustomSchedule),
            VaeSchedule::CustomSchedule2
        );
        assert_eq!(OnlineVaeConfig::default().validate(), Ok(()));
        let zero = OnlineVaeConfig {
            batch_size: 0,
            ..Default::default()
        };
        assert!(zero
            .validate()
            .unwrap_err()
            .to_string()
            .contains("batch_size"));
        let beta = OnlineVaeConfig {
            beta: Some(f64::NAN),
            ..Default::default()
        };
        assert!(beta
            .validate()
            .unwrap_err()
            .to_string()
            .contains("vae.beta"));
    }
}
