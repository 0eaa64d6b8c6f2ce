//! The options of one learner process ([`LearnerOptions`]), which `wsc-learner` builds from its flags
//! and the run file's `method`, `[learner]` and `[sac]`.

use std::path::PathBuf;

use wsc_config::learner::LearnerConfig;
use wsc_config::sac::SacConfig;
use wsc_node::method::Method;
use wsc_node::network::NetworkArgs;

/// Everything [`crate::service::serve`] needs.
#[derive(Debug, Clone)]
pub struct LearnerOptions {
    /// Run name: every key is under `wsc/<run>/`.
    pub run: String,
    /// Task name (`wsc envs` lists them).
    pub task: String,
    /// `wsc vae` output (the policy's observation size comes from it).
    pub vae: PathBuf,
    /// Output directory: `checkpoint/` and `metrics.jsonl`; resumed from when a checkpoint is there.
    pub out: PathBuf,
    pub method: Method,
    pub learner: LearnerConfig,
    pub sac: SacConfig,
    /// Stop (checkpointing first) once the replay has received this many env steps.
    pub budget: Option<u64>,
    /// Stop after this many updates in total.
    pub max_updates: Option<u64>,
    /// This learner's id in its stats key.
    pub id: String,
    pub network: NetworkArgs,
}
