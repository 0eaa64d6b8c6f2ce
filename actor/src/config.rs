//! The options of one actor process ([`ActorOptions`]), which `wsc-actor` builds from its flags and
//! the run file's `method`, `[actor]` and `[sac]`.

use std::path::PathBuf;

use wsc_config::actor::ActorConfig;
use wsc_config::sac::SacConfig;
use wsc_node::method::Method;
use wsc_node::network::NetworkArgs;

/// Everything [`crate::service::serve`] needs.
#[derive(Debug, Clone)]
pub struct ActorOptions {
    /// Run name: every key is under `wsc/<run>/`.
    pub run: String,
    /// Task name (`wsc envs` lists them).
    pub task: String,
    /// Actor id (letters, digits, '-', '_', '.'); unique within the run.
    pub id: String,
    /// `wsc disentangle` output (WSC's goal space; a RIG run does not need it).
    pub disentangle: Option<PathBuf>,
    /// `wsc vae` output: the observation encoder.
    pub vae: PathBuf,
    /// Goal images with their factors (a dataset's eval.npz) for evaluation episodes.
    pub goals: PathBuf,
    /// Goal images for exploration episodes when `image_goal_fraction` > 0 (a dataset's train.npz).
    pub exploration_goals: Option<PathBuf>,
    /// Where the actor keeps its epoch counter (`<id>.epoch`), so a restart gets a new epoch.
    pub state_dir: PathBuf,
    /// Stop after this many exploration episodes; `None` runs until shutdown.
    pub max_episodes: Option<u64>,
    pub method: Method,
    /// The run trains the VAE online (`[vae] online`): the actor then encodes with the newest version
    /// the replay server broadcasts, and waits for it before its first episode.
    pub online_vae: bool,
    pub actor: ActorConfig,
    pub sac: SacConfig,
    pub network: NetworkArgs,
}
