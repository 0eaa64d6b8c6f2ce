//! `wsc-config`: the run configuration file, one typed struct ([`RunConfig`]) with a section per
//! process kind. Every process of a run reads the same file and takes the sections it needs; a file
//! only names what it changes, and whatever it leaves out keeps the documented default (the paper's
//! values). An unknown section or key, a mistyped value, an unsupported method or a setting no process
//! could train with is refused when the file is read, with the file and the key in the message, so a
//! typo cannot silently fall back to a default.
//!
//! No section depends on libtorch or MuJoCo, so the replay server reads the file without linking
//! either.
//!
//! * [`actor`], [`replay`], [`learner`], [`sac`], [`vae`]: the sections; [`baselines`]: `[her]`,
//!   `[rig]`, `[skewfit]`, `[skewfit-pred]` and `[skewfit-dr]`, each baseline's own VAE, skew,
//!   prediction loss and reward.
//! * [`method`]: the methods this build trains.
//! * [`precision`]: the arithmetic a user asks for, resolved per CPU by `wsc_models::cpu`.
//! * [`device`]: CPU or CUDA GPU for the trainers, resolved where they run by `wsc_models::device`.
//! * [`seconds`]: durations written as seconds and held as `Duration`.

use std::path::{Path, PathBuf};

use serde::{Deserialize, Serialize};

pub mod actor;
pub mod baselines;
pub mod device;
pub mod learner;
pub mod method;
pub mod precision;
pub mod replay;
pub mod sac;
pub mod seconds;
pub mod vae;

use actor::ActorConfig;
use baselines::{FactorPredictionConfig, SkewFitConfig, SkewFitDrConfig, VaeGoalsConfig};
use learner::LearnerConfig;
use method::Method;
use replay::ReplayConfig;
use sac::SacConfig;
use vae::OnlineVaeConfig;

/// A whole run file. `method` is top-level; `[sac]` is shared by the learner and the actors (the
/// policy's shape and arithmetic); the other sections belong to one process kind each.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct RunConfig {
    /// The goal space and prior (see `wsc_node::method`).
    pub method: Method,
    pub sac: SacConfig,
    pub replay: ReplayConfig,
    pub learner: LearnerConfig,
    pub actor: ActorConfig,
    /// The observation VAE's training on replay images in phase 2.
    pub vae: OnlineVaeConfig,
    pub her: VaeGoalsConfig,
    pub rig: VaeGoalsConfig,
    pub skewfit: SkewFitConfig,
    #[serde(rename = "skewfit-pred")]
    pub skewfit_pred: FactorPredictionConfig,
    #[serde(rename = "skewfit-dr")]
    pub skewfit_dr: SkewFitDrConfig,
}

impl Default for RunConfig {
    fn default() -> Self {
        Self {
            method: Method::Wsc,
            sac: SacConfig::default(),
            replay: ReplayConfig::default(),
            learner: LearnerConfig::default(),
            actor: ActorConfig::default(),
            vae: OnlineVaeConfig::default(),
            her: VaeGoalsConfig::default(),
            rig: VaeGoalsConfig::default(),
            skewfit: SkewFitConfig::default(),
            skewfit_pred: FactorPredictionConfig::default(),
            skewfit_dr: SkewFitDrConfig::default(),
        }
    }
}

#[derive(Debug, thiserror::Error)]
pub enum ConfigError {
    #[error("cannot read run configuration {path}: {source}")]
    Read {
        path: PathBuf,
        #[source]
        source: std::io::Error,
    },
    #[error("run configuration {path}: {source}")]
    Invalid {
        path: PathBuf,
        #[source]
        source: InvalidRun,
    },
}

/// What is wrong with a run file's text.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum InvalidRun {
    /// Not TOML, an unknown section or key, or a value of the wrong type; toml's message names the
    /// key and shows the line. Not a `source`: the message is already all of it.
    #[error("{}", .0.to_string().trim_end())]
    Toml(toml::de::Error),
    #[error(transparent)]
    Method(#[from] method::UnsupportedMethod),
    #[error(transparent)]
    Sac(#[from] sac::InvalidSac),
    #[error(transparent)]
    Learner(#[from] learner::LearnerConfigError),
    #[error(transparent)]
    Vae(#[from] vae::InvalidVae),
    #[error(transparent)]
    Baseline(#[from] baselines::InvalidBaseline),
}

impl RunConfig {
    /// Reads the run file at `path`, or the defaults without one, and checks every section.
    pub fn load(path: Option<&Path>) -> Result<Self, ConfigError> {
        let Some(path) = path else {
            return Ok(Self::default());
        };
        let text = std::fs::read_to_string(path).map_err(|source| ConfigError::Read {
            path: path.to_path_buf(),
            source,
        })?;
        Self::parse(&text).map_err(|source| ConfigError::Invalid {
            path: path.to_path_buf(),
            source,
        })
    }

    /// Parses and checks a run file's text.
    pub fn parse(text: &str) -> Result<Self, InvalidRun> {
        let config: RunConfig = toml::from_str(text).map_err(InvalidRun::Toml)?;
        method::check(config.method)?;
        config.sac.validate()?;
        config.learner.validate()?;
        config.vae.validate()?;
        config.her.validate("her")?;
        config.rig.validate("rig")?;
        config.skewfit.validate()?;
        config.skewfit_pred.validate()?;
        config.skewfit_dr.validate()?;
        if config.method.skews_replay() && !config.vae_online() {
            return Err(
                baselines::InvalidBaseline::SkewWithoutOnlineVae(config.method.name()).into(),
            );
        }
        Ok(config)
    }

    /// Whether the observation VAE trains on replay images in phase 2 (`[vae] online` resolved for
    /// the run's method).
    pub fn vae_online(&self) -> bool {
        self.vae.online.resolve(self.method.goals_in_vae_space())
    }

    /// The configuration as a run file (every key with its value), for `--print-config`; reading the
    /// printout back gives the same configuration.
    pub fn to_toml(&self) -> String {
        toml::to_string_pretty(self)
            .unwrap_or_else(|e| format!("# not representable as TOML: {e}\n"))
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn write(dir: &tempfile::TempDir, text: &str) -> PathBuf {
        let path = dir.path().join("run.toml");
        std::fs::write(&path, text).unwrap();
        path
    }

    fn refused(dir: &tempfile::TempDir, text: &str) -> String {
        let path = write(dir, text);
        let err = RunConfig::load(Some(&path)).unwrap_err().to_string();
        assert!(err.contains("run.toml"), "{err}");
        err
    }

    #[test]
    fn a_partial_file_keeps_every_other_default() {
        let dir = tempfile::tempdir().unwrap();
        let path = write(
            &dir,
            "method = \"rig\"\n[learner]\nbatch_size = 3\n[replay.limiter]\nmin_size = 7\n",
        );
        let config = RunConfig::load(Some(&path)).unwrap();
        let mut expected = RunConfig {
            method: Method::Rig,
            ..RunConfig::default()
        };
        expected.learner.batch_size = 3;
        expected.replay.limiter.min_size = 7;
        assert_eq!(config, expected);
        assert_eq!(RunConfig::load(None).unwrap(), RunConfig::default());
        assert_eq!(RunConfig::default().method, Method::Wsc);
    }

    #[test]
    fn unknown_sections_and_keys_are_refused_with_their_names() {
        let dir = tempfile::tempdir().unwrap();
        let err = refused(&dir, "[lerner]\nbatch_size = 3\n");
        assert!(err.contains("lerner"), "{err}");
        let err = refused(&dir, "[eval]\ngoals = 3\n");
        assert!(err.contains("eval"), "{err}");
        let err = refused(&dir, "[learner]\nbacth_size = 3\n");
        assert!(err.contains("bacth_size"), "{err}");
        let err = refused(&dir, "[replay.relabel]\nprior_goal = 0.5\n");
        assert!(err.contains("prior_goal"), "{err}");
        let err = refused(&dir, "[learner]\nbatch_size = \"three\"\n");
        assert!(err.contains("batch_size"), "{err}");
        let err = refused(&dir, "[actor]\nstats_every_s = -1\n");
        assert!(err.contains("-1 is not a duration"), "{err}");
    }

    #[test]
    fn methods_and_settings_no_process_can_train_with_are_refused() {
        let dir = tempfile::tempdir().unwrap();
        let err = refused(&dir, "method = \"skewfit\"\n[vae]\nonline = false\n");
        assert!(err.contains("online = true"), "{err}");
        let err = refused(&dir, "method = \"skewfit-pred\"\n[vae]\nonline = false\n");
        assert!(
            err.contains("skewfit-pred") && err.contains("online"),
            "{err}"
        );
        let err = refused(&dir, "[skewfit-pred]\nweight = 0\n");
        assert!(err.contains("skewfit-pred.weight"), "{err}");
        let err = refused(&dir, "[skewfit-dr]\nvae_reward_weight = -1\n");
        assert!(err.contains("skewfit-dr.vae_reward_weight"), "{err}");
        let err = refused(&dir, "method = \"rgi\"\n");
        assert!(err.contains("rgi"), "{err}");
        // The same names on command lines.
        assert_eq!("skewfit".parse(), Ok(Method::SkewFit));
        let err = "rgi".parse::<Method>().unwrap_err();
        assert!(
            err.contains("wsc, her, rig, skewfit, skewfit-pred, skewfit-dr"),
            "{err}"
        );
        assert_eq!("skewfit-pred".parse(), Ok(Method::SkewFitPred));
        let err = refused(&dir, "[sac]\ntau = 0\n");
        assert!(err.contains("tau") && err.contains("[sac]"), "{err}");
        let err = refused(&dir, "[learner]\nbatch_size = 0\n");
        assert!(err.contains("batch_size"), "{err}");
        let err = refused(&dir, "[skewfit]\ngoals = \"buffer\"\n");
        assert!(err.contains("buffer") && err.contains("replay"), "{err}");
        let err = refused(&dir, "[skewfit]\npower = -2\n");
        assert!(err.contains("skewfit.power"), "{err}");
        let err = refused(&dir, "[rig.vae]\nlikelihood = \"normal\"\n");
        assert!(err.contains("normal") && err.contains("gaussian"), "{err}");
        let err = refused(&dir, "[vae]\nlr = 0\n");
        assert!(err.contains("vae.lr"), "{err}");
        let err = refused(&dir, "[vae]\nschedule = \"custom_schedule_3\"\n");
        assert!(
            err.contains("custom_schedule_3") && err.contains("custom_schedule_2"),
            "{err}"
        );
    }

    #[test]
    fn online_auto_trains_the_vae_for_the_baselines_only() {
        let dir = tempfile::tempdir().unwrap();
        for method in method::SUPPORTED {
            let text = format!("method = \"{}\"\n[vae]\nonline = \"auto\"\n", method.name());
            let config = RunConfig::load(Some(&write(&dir, &text))).unwrap();
            assert_eq!(config.vae_online(), method != Method::Wsc, "{text}");
            assert_eq!(RunConfig::parse(&config.to_toml()), Ok(config.clone()));
            for online in [true, false] {
                let set = RunConfig {
                    vae: OnlineVaeConfig {
                        online: vae::OnlineChoice::Set(online),
                        ..config.vae.clone()
                    },
                    ..config.clone()
                };
                assert_eq!(set.vae_online(), online);
            }
        }
        let err = refused(&dir, "[vae]\nonline = \"sometimes\"\n");
        assert!(err.contains("online"), "{err}");
    }

    #[test]
    fn the_printout_is_a_run_file_that_reads_back_the_same() {
        let mut config = RunConfig {
            method: Method::Rig,
            ..RunConfig::default()
        };
        config.replay.relabel.prior_goal_fraction = Some(0.25);
        config.actor.stats_every_s = std::time::Duration::from_millis(1500);
        config.sac.precision = precision::PrecisionChoice::F32;
        let text = config.to_toml();
        assert!(text.starts_with("method = \"rig\""), "{text}");
        for table in [
            "[sac]",
            "[replay]",
            "[replay.limiter]",
            "[learner]",
            "[actor]",
            "[vae]",
            "[her.vae]",
            "[rig.vae]",
            "[skewfit]",
            "[skewfit.vae]",
            "[skewfit-pred]",
        ] {
            assert!(text.contains(table), "{table} missing:\n{text}");
        }
        assert_eq!(RunConfig::parse(&text), Ok(config));
        let defaults = RunConfig::default().to_toml();
        assert_eq!(RunConfig::parse(&defaults), Ok(RunConfig::default()));
    }

    #[test]
    fn the_shipped_run_files_read() {
        let configs = Path::new(env!("CARGO_MANIFEST_DIR")).join("../deploy/configs");
        let mut read = 0;
        for entry in std::fs::read_dir(&configs).unwrap() {
            let path = entry.unwrap().path();
            if path.extension().is_some_and(|e| e == "toml") {
                RunConfig::load(Some(&path)).unwrap_or_else(|e| panic!("{e}"));
                read += 1;
            }
        }
        assert!(read > 0, "no run file in {}", configs.display());
    }
}
