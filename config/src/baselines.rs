//! The baselines' own sections, `[her]`, `[rig]`, `[skewfit]`, `[skewfit-pred]` and `[skewfit-dr]`: each method's observation VAE (which is
//! also its goal space; `[M.vae]`) as rlkit's examples configure it for the task family, and Skew-Fit's skew. Only
//! the section of the run's `method` is read; the goal-relabelling mix of every method is
//! `[replay.relabel]`, whose unset prior fraction is the method's own (`wsc_replay::relabel`).
//!
//! Sources, as in `docs/baseline-settings.md`: the paper's hyperparameter table (lines 1366-1374 of
//! `wsc-neurips2020.tex`: representation size 4 Push, 16 Pickup and Door, "SkewFit, RIG, HER"; beta 20,
//! 30, 20) and rlkit's `examples/skewfit/sawyer_{push,pickup,door}.py` (`gaussian_identity_variance`
//! decoders, skew power -1, -1, -0.5).
//!
//! The VAE's defaults are the paper's sizes with the decoder and beta of WSC's own observation VAE as
//! `deploy/compose` trains it (Bernoulli summed over pixels, beta 1), one rule for every method: on these
//! scenes the paper's beta collapses a 4-latent VAE to the mean image with rlkit's Gaussian decoder
//! (KL 0.006 nats) and with the Bernoulli one (0.01), while beta 1 reconstructs the puck
//! (`results/baselines.md`, made by `results/baseline-vaes.sh`). The paper's settings stay one line
//! away: `beta = 20` and `likelihood = "gaussian"` in the method's `[M.vae]`.

use serde::{Deserialize, Serialize};

/// The decoder's output distribution p(x | z) of an observation VAE.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum Likelihood {
    /// Independent Bernoulli pixels (rlkit's `bernoulli`).
    #[default]
    Bernoulli,
    /// Unit-variance Gaussian pixels around the clamped output (rlkit's `gaussian_identity_variance`).
    Gaussian,
}

impl Likelihood {
    pub fn name(self) -> &'static str {
        match self {
            Self::Bernoulli => "bernoulli",
            Self::Gaussian => "gaussian",
        }
    }
}

impl std::str::FromStr for Likelihood {
    type Err = String;

    fn from_str(s: &str) -> Result<Self, String> {
        match s {
            "bernoulli" => Ok(Self::Bernoulli),
            "gaussian" => Ok(Self::Gaussian),
            other => Err(format!(
                "unknown likelihood {other:?}; the choices are bernoulli and gaussian"
            )),
        }
    }
}

/// The scene family a task is built on, as far as the baselines' defaults differ by it.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum SceneFamily {
    Push,
    Pickup,
    Door,
}

/// A baseline's observation VAE, `[her.vae]`, `[rig.vae]` or `[skewfit.vae]`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct VaeSettings {
    /// Latent size; unset: 4 on Push, 16 on Pickup and Door (the paper's table).
    pub latents: Option<u32>,
    /// KL weight; unset: 1, WSC's VAE's (the paper's 20, 30 on Pickup, collapses here: see above).
    pub beta: Option<f64>,
    /// The decoder: Bernoulli, WSC's VAE's (rlkit's examples use `gaussian`, which collapses here at
    /// the paper's beta).
    pub likelihood: Likelihood,
}

impl Default for VaeSettings {
    fn default() -> Self {
        Self {
            latents: None,
            beta: None,
            likelihood: Likelihood::Bernoulli,
        }
    }
}

/// `[her]` and `[rig]`.
#[derive(Debug, Clone, Default, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct VaeGoalsConfig {
    pub vae: VaeSettings,
}

/// `[skewfit]`: Skew-Fit's VAE and skew.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct SkewFitConfig {
    pub vae: VaeSettings,
    /// alpha of the skewed distribution p(x)^alpha; unset: -1 on Push and Pickup, -0.5 on Door
    /// (rlkit's examples' `power`). rlkit asserts it lies in [-1, 0].
    pub power: Option<f64>,
    /// Replay images are weighted from this epoch on, uniform before (rlkit's `start_skew_epoch`).
    pub skew_start_epoch: u64,
    /// Latent draws per image in the density estimate (the paper's 10, rlkit's
    /// `num_latents_to_sample`).
    pub density_samples: u32,
    /// Stored transitions whose next images are scored with each VAE version; the skewed
    /// distribution is over them and every transition stored since. rlkit scores the whole replay at
    /// each refresh, on a GPU; on two CPU cores a 10-draw score of 10^5 images takes minutes, longer
    /// than a version lasts, so a uniform subset of this size stands in for the rest
    /// (`docs/skewfit.md`). 0 scores every stored transition.
    pub density_pool: u64,
    /// Where exploration goals and the relabelling's prior goals come from.
    pub goals: SkewGoals,
    /// p(x | z) in the density estimate, around the decoder's mean whatever it trained with: rlkit's
    /// Gaussian of variance e. With the Bernoulli decoder's own likelihood, summed over 6912
    /// pixels, log p(x) spread over 126 nats on Pickup and alpha -1 put 40% of the weight on one
    /// image of 8,550 (normalised entropy 0.18; `docs/skewfit.md`).
    pub density_likelihood: Likelihood,
}

impl Default for SkewFitConfig {
    fn default() -> Self {
        Self {
            vae: VaeSettings::default(),
            power: None,
            skew_start_epoch: 10,
            density_samples: 10,
            density_pool: 10_000,
            goals: SkewGoals::Auto,
            density_likelihood: Likelihood::Gaussian,
        }
    }
}

/// `[skewfit-pred]`: SkewFit+pred's factor-prediction head. Everything Skew-Fit about the method (its
/// VAE, skew and goals) is `[skewfit]`'s, so SkewFit and SkewFit+pred differ by this loss alone.
///
/// The paper (appendix, "SkewFit+pred") puts a dense layer on the VAE encoder's output and adds an
/// MSE prediction loss to the beta-VAE loss; the reference code's head is linear then sigmoid,
/// against factors normalised to [0, 1], with weight `pred_loss_coeff` (0, off, in every config it
/// ships; the paper gives no value).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct FactorPredictionConfig {
    /// c of c * MSE, the mean over labelled factors of the squared error, counted on the scale of a
    /// per-pixel reconstruction error: rlkit's Gaussian decoder's loss is the per-pixel mean, which
    /// the prediction term is added to as it is; the Bernoulli decoder's is summed over the 6912
    /// pixel values, so the term is scaled by 6912 too. 1 by default: the paper is silent, and one
    /// factor's squared error then weighs as much as one pixel's.
    pub weight: f64,
}

impl Default for FactorPredictionConfig {
    fn default() -> Self {
        Self { weight: 1.0 }
    }
}

impl FactorPredictionConfig {
    pub fn validate(&self) -> Result<(), InvalidBaseline> {
        if !(self.weight.is_finite() && self.weight > 0.0) {
            return Err(InvalidBaseline::PredictionWeight(self.weight));
        }
        Ok(())
    }
}

/// `[skewfit-dr]`: SkewFit+DR's reward, -||e_I(s') - g_I|| - alpha ||z(s') - z_g||. Everything else
/// is `[skewfit]`'s, except that its goals are always replay images (a goal needs both encodings of
/// one image, which no prior gives).
#[derive(Debug, Clone, Default, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct SkewFitDrConfig {
    /// alpha, the VAE distance's weight; unset: the paper's table (`wsc-neurips2020.tex`, "alpha^DR"):
    /// 1 on push1, push2, pushlights1 and pushlights2, 0 on push3 and pushlights3. The paper ran no
    /// SkewFit+DR on Pickup or Door; they take 1, the value it chose for most tasks.
    pub vae_reward_weight: Option<f64>,
}

impl SkewFitDrConfig {
    /// alpha for the task called `task`.
    pub fn vae_reward_weight(&self, task: &str) -> f64 {
        self.vae_reward_weight.unwrap_or(match task {
            "push3" | "pushlights3" => 0.0,
            _ => 1.0,
        })
    }

    pub fn validate(&self) -> Result<(), InvalidBaseline> {
        if let Some(w) = self
            .vae_reward_weight
            .filter(|w| !(w.is_finite() && *w >= 0.0))
        {
            return Err(InvalidBaseline::VaeRewardWeight(w));
        }
        Ok(())
    }
}

/// Skew-Fit's goal distribution, `[skewfit] goals`.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum SkewGoals {
    /// rlkit's per family: the prior on Push (`sawyer_push.py`'s `vae_prior` goals, from the VAE
    /// trained on skewed images), replay images on Pickup and Door (their `custom_goal_sampler`,
    /// which draws from the skewed replay).
    #[default]
    Auto,
    /// N(0, I), the VAE prior.
    Prior,
    /// Latents of replay images drawn from the skewed distribution (the Skew-Fit paper's p_skew).
    Replay,
}

impl SkewGoals {
    /// Whether goals are drawn from the replay for a task of `family`.
    pub fn from_replay(self, family: SceneFamily) -> bool {
        match self {
            Self::Auto => family != SceneFamily::Push,
            Self::Prior => false,
            Self::Replay => true,
        }
    }
}

/// A baseline's observation VAE with every default resolved for a family.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct BaselineVae {
    pub latents: u32,
    pub beta: f64,
    pub likelihood: Likelihood,
}

impl VaeSettings {
    /// Every default resolved for `family`.
    pub fn resolve(&self, family: SceneFamily) -> BaselineVae {
        BaselineVae {
            latents: self.latents.unwrap_or(match family {
                SceneFamily::Push => 4,
                SceneFamily::Pickup | SceneFamily::Door => 16,
            }),
            beta: self.beta.unwrap_or(1.0),
            likelihood: self.likelihood,
        }
    }

    /// `section` names the run file's section in errors.
    pub fn validate(&self, section: &'static str) -> Result<(), InvalidBaseline> {
        if self.latents == Some(0) {
            return Err(InvalidBaseline::NoLatents { section });
        }
        if let Some(value) = self.beta.filter(|b| !(b.is_finite() && *b >= 0.0)) {
            return Err(InvalidBaseline::Beta { section, value });
        }
        Ok(())
    }
}

impl SkewFitConfig {
    pub fn power(&self, family: SceneFamily) -> f64 {
        self.power.unwrap_or(match family {
            SceneFamily::Door => -0.5,
            SceneFamily::Push | SceneFamily::Pickup => -1.0,
        })
    }
}

/// A baseline section's setting that cannot work.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum InvalidBaseline {
    #[error("{section}.vae.latents must be at least 1")]
    NoLatents { section: &'static str },
    #[error("{section}.vae.beta is {value}; it must be finite and at least 0")]
    Beta { section: &'static str, value: f64 },
    #[error("skewfit.power is {0}; Skew-Fit's power lies in [-1, 0]")]
    Power(f64),
    #[error("skewfit.density_samples must be at least 1")]
    NoDensitySamples,
    #[error("method {0} trains its VAE on skewed replay images, so it needs [vae] online = true or \"auto\"")]
    SkewWithoutOnlineVae(&'static str),
    #[error("skewfit-pred.weight is {0}; the prediction loss's weight must be finite and above 0")]
    PredictionWeight(f64),
    #[error("skewfit-dr.vae_reward_weight is {0}; it must be finite and at least 0")]
    VaeRewardWeight(f64),
}

impl VaeGoalsConfig {
    pub fn validate(&self, section: &'static str) -> Result<(), InvalidBaseline> {
        self.vae.validate(section)
    }
}

impl SkewFitConfig {
    pub fn validate(&self) -> Result<(), InvalidBaseline> {
        self.vae.validate("skewfit")?;
        if let Some(p) = self.power.filter(|p| !(-1.0..=0.0).contains(p)) {
            return Err(InvalidBaseline::Power(p));
        }
        if self.density_samples == 0 {
            return Err(InvalidBaseline::NoDensitySamples);
        }
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn unset_settings_take_the_papers_sizes_and_wscs_vae_decoder_per_family() {
        let her = VaeGoalsConfig::default().vae;
        assert_eq!(
            her.resolve(SceneFamily::Push),
            BaselineVae {
                latents: 4,
                beta: 1.0,
                likelihood: Likelihood::Bernoulli
            }
        );
        assert_eq!(her.resolve(SceneFamily::Pickup).latents, 16);
        assert_eq!(her.resolve(SceneFamily::Door).latents, 16);
        assert_eq!(her.resolve(SceneFamily::Pickup).beta, 1.0);
        let skewfit = SkewFitConfig::default();
        assert_eq!(skewfit.power(SceneFamily::Push), -1.0);
        assert_eq!(skewfit.power(SceneFamily::Pickup), -1.0);
        assert_eq!(skewfit.power(SceneFamily::Door), -0.5);
        assert!(!skewfit.goals.from_replay(SceneFamily::Push));
        assert!(skewfit.goals.from_replay(SceneFamily::Pickup));
        assert!(skewfit.goals.from_replay(SceneFamily::Door));
        assert!(SkewGoals::Replay.from_replay(SceneFamily::Push));
        assert!(!SkewGoals::Prior.from_replay(SceneFamily::Door));
        let set = SkewFitConfig {
            vae: VaeSettings {
                latents: Some(8),
                beta: Some(2.5),
                likelihood: Likelihood::Gaussian,
            },
            power: Some(-0.25),
            ..Default::default()
        };
        assert_eq!(
            set.vae.resolve(SceneFamily::Door),
            BaselineVae {
                latents: 8,
                beta: 2.5,
                likelihood: Likelihood::Gaussian
            }
        );
        assert_eq!(set.power(SceneFamily::Door), -0.25);
    }

    #[test]
    fn settings_that_cannot_work_are_named() {
        let zero = VaeGoalsConfig {
            vae: VaeSettings {
                latents: Some(0),
                ..Default::default()
            },
        };
        assert!(zero
            .validate("rig")
            .unwrap_err()
            .to_string()
            .contains("rig.vae.latents"));
        let power = SkewFitConfig {
            power: Some(0.5),
            ..Default::default()
        };
        assert_eq!(power.validate(), Err(InvalidBaseline::Power(0.5)));
        let weight = FactorPredictionConfig { weight: -1.0 };
        assert_eq!(
            weight.validate(),
            Err(InvalidBaseline::PredictionWeight(-1.0))
        );
        assert_eq!(FactorPredictionConfig::default().validate(), Ok(()));
        let dr = SkewFitDrConfig::default();
        assert_eq!(
            [
                "push1",
                "push2",
                "pushlights2",
                "push3",
                "pushlights3",
                "door"
            ]
            .map(|t| dr.vae_reward_weight(t)),
            [1.0, 1.0, 1.0, 0.0, 0.0, 1.0]
        );
        let set = SkewFitDrConfig {
            vae_reward_weight: Some(0.5),
        };
        assert_eq!(set.vae_reward_weight("push3"), 0.5);
        let bad = SkewFitDrConfig {
            vae_reward_weight: Some(-1.0),
        };
        assert_eq!(bad.validate(), Err(InvalidBaseline::VaeRewardWeight(-1.0)));
        assert_eq!("gaussian".parse(), Ok(Likelihood::Gaussian));
        assert!("normal"
            .parse::<Likelihood>()
            .unwrap_err()
            .contains("bernoulli"));
    }
}
