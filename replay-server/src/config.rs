//! The options of the replay server ([`ReplayOptions`]), which `wsc-replay` builds from its flags and
//! the run file's `method` and `[replay]`.

use std::path::PathBuf;

use wsc_config::baselines::{SkewFitConfig, SkewFitDrConfig};
use wsc_config::replay::ReplayConfig;
use wsc_config::vae::OnlineVaeConfig;
use wsc_node::method::Method;
use wsc_node::network::NetworkArgs;

/// Everything [`crate::service::serve`] needs: what `wsc-replay` builds from its flags and the run file.
#[derive(Debug, Clone)]
pub struct ReplayOptions {
    /// Run name: every key is under `wsc/<run>/`.
    pub run: String,
    /// Task name (`wsc envs` lists them): decides the relabelling fractions and the episode length.
    pub task: String,
    /// Directory of the checkpoint (`replay.ckpt`); restored from on start when present.
    pub state_dir: PathBuf,
    /// This server's id in its stats key.
    pub id: String,
    pub method: Method,
    /// The observation VAE's latent size (`wsc vae --latents`): episodes with other latents are
    /// refused. `None`: not checked.
    pub latent_dim: Option<u32>,
    pub replay: ReplayConfig,
    /// SkewFit+DR's reward (`[skewfit-dr]`), read when the method is SkewFit+DR.
    pub skewfit_dr: SkewFitDrConfig,
    /// The observation VAE to train online, when the run does (`[vae] online`).
    pub online_vae: Option<OnlineVaeOptions>,
    pub network: NetworkArgs,
}

/// The online VAE's starting point and settings.
#[derive(Debug, Clone)]
pub struct OnlineVaeOptions {
    /// The phase-1 VAE (`wsc vae` output): version 0. Required; `None` is refused at start with what
    /// to do.
    pub pretrained: Option<PathBuf>,
    pub config: OnlineVaeConfig,
    /// The skew, read when the method is Skew-Fit.
    pub skewfit: SkewFitConfig,
}
