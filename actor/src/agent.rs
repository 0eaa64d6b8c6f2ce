//! Frames in, policy inputs and achieved goals out.
//!
//! WSC's goal space is the disentangled encoder's mean on the indices I, normalised by the z range of
//! the training images: `(e_i(s) - z_min_i) / (z_max_i - z_min_i)`, so p(Z_I) is Uniform[0, 1]^|I|.
//! RIG's is the observation VAE's mean, with the VAE prior N(0, I); SkewFit+DR's goals and achieved
//! goals are both, the VAE mean first ([`GoalLayout`]). The policy sees `[VAE mean of the frame, goal]`,
//! with SkewFit+DR's goal cut to its VAE part.

use std::path::Path;

use tch::{nn, Device, Kind, Tensor};
use wsc_config::sac::SacConfig;
use wsc_envs::Task;
use wsc_models::rank_pairing::{self, images_to_tensor, Encoder};
use wsc_models::sac::{self, Policy};
use wsc_models::vae::{self, Vae};
use wsc_models::weights;
use wsc_node::method::{GoalLayout, Method};
use wsc_proto::messages::Weights;

#[derive(Debug, thiserror::Error)]
pub enum AgentError {
    #[error("disentangled encoder in {dir}: {source}")]
    Encoder {
        dir: String,
        #[source]
        source: wsc_models::disentangle::DisentangleError,
    },
    #[error("observation VAE in {dir}: {source}")]
    Vae {
        dir: String,
        #[source]
        source: wsc_models::vae::VaeError,
    },
    #[error("{0}")]
    Mismatch(String),
    #[error(transparent)]
    Method(#[from] wsc_config::method::UnsupportedMethod),
    #[error("policy weights: {0}")]
    Weights(#[from] weights::WeightsError),
    #[error(transparent)]
    Precision(#[from] wsc_models::cpu::PrecisionError),
}

/// WSC's goal space: the disentangled encoder's mean on I, normalised by the z range.
struct Disentangled {
    _vs: nn::VarStore,
    encoder: Encoder,
    interest: Vec<usize>,
    z_min: Vec<f32>,
    z_span: Vec<f32>,
}

impl Disentangled {
    /// e_I of images `x`, normalised, N x |I|.
    fn encode(&self, x: &Tensor) -> Tensor {
        let z = rank_pairing::encode_means(&self.encoder, x);
        let index =
            Tensor::from_slice(&self.interest.iter().map(|&i| i as i64).collect::<Vec<_>>());
        let min = Tensor::from_slice(&self.z_min).unsqueeze(0);
        let span = Tensor::from_slice(&self.z_span).unsqueeze(0);
        (z.index_select(1, &index) - min) / span
    }
}

pub struct Agent {
    method: Method,
    layout: GoalLayout,
    /// The disentangled encoder, for the methods whose goals include e_I.
    disentangled: Option<Disentangled>,
    vae_vs: nn::VarStore,
    vae: Vae,
    /// The version of the VAE weights in `vae`: 0 is the phase-1 VAE.
    vae_version: u64,
    latent_dim: usize,
    policy_vs: nn::VarStore,
    policy: Policy,
    policy_version: Option<u64>,
}

/// Loads the disentangled encoder and the z range of I (WSC's goal space).
fn load_disentangled(task: &Task, dir: &Path) -> Result<Disentangled, AgentError> {
    let enc_err = |source| AgentError::Encoder {
        dir: dir.display().to_string(),
        source,
    };
    let (info, vs, encoder) = wsc_models::disentangle::load_encoder(dir).map_err(enc_err)?;
    let ranges = wsc_models::disentangle::load_z_range(dir).map_err(enc_err)?;
    let interest = info.interest.clone();
    if interest != task.interest() {
        return Err(AgentError::Mismatch(format!(
            "the encoder in {} was trained with I = {:?}, task {} has I = {:?}",
            dir.display(),
            interest,
            task.name,
            task.interest()
        )));
    }
    let mut z_min = Vec::new();
    let mut z_span = Vec::new();
    for &i in &interest {
        let r = ranges
            .iter()
            .find(|r| r.index == i)
            .ok_or_else(|| AgentError::Mismatch(format!("z_range.json has no dimension {i}")))?;
        z_min.push(r.min);
        // A degenerate range would divide by zero; such a dimension carries no goal information.
        z_span.push((r.max - r.min).max(1e-6));
    }
    Ok(Disentangled {
        _vs: vs,
        encoder,
        interest,
        z_min,
        z_span,
    })
}

impl Agent {
    /// Loads the phase-1 outputs the method needs and builds an (untrained) policy of the shape `sac`
    /// describes. WSC and SkewFit+DR need the disentangled encoder (`disentangle_dir`); the other
    /// methods ignore it.
    pub fn load(
        task: &Task,
        method: Method,
        disentangle_dir: Option<&Path>,
        vae_dir: &Path,
        sac: &SacConfig,
    ) -> Result<Self, AgentError> {
        wsc_config::method::check(method)?;
        let disentangled = if method.uses_disentangled_space() {
            let dir = disentangle_dir.ok_or_else(|| {
                AgentError::Mismatch(format!(
                    "{method} needs the disentangled encoder (`wsc disentangle` output)"
                ))
            })?;
            Some(load_disentangled(task, dir)?)
        } else {
            None
        };
        let (vae_info, vae_vs, vae) = vae::load(vae_dir).map_err(|source| AgentError::Vae {
            dir: vae_dir.display().to_string(),
            source,
        })?;
        let latent_dim = vae_info.latents;
        let layout = GoalLayout::new(method, task.interest().len(), latent_dim);
        let policy_vs = nn::VarStore::new(Device::Cpu);
        let policy = Policy::new(
            &policy_vs.root(),
            (latent_dim + layout.policy_dim()) as i64,
            task.action_dim() as i64,
            sac,
            sac::resolve_precision(sac)?,
        );
        Ok(Self {
            method,
            layout,
            disentangled,
            vae_vs,
            vae,
            vae_version: 0,
            latent_dim,
            policy_vs,
            policy,
            policy_version: None,
        })
    }

    pub fn method(&self) -> Method {
        self.method
    }

    /// Numbers per goal and achieved goal, as episodes carry them.
    pub fn goal_dim(&self) -> usize {
        self.layout.dim()
    }

    pub fn goal_layout(&self) -> GoalLayout {
        self.layout
    }

    pub fn latent_dim(&self) -> usize {
        self.latent_dim
    }

    /// A goal from the method's prior (exploration goals).
    pub fn prior_goal(&self, rng: &mut impl rand::Rng) -> Vec<f32> {
        self.layout.prior_goal(rng)
    }

    /// The VAE mean and the achieved goal of each of `images` (N x 48 x 48 x 3).
    pub fn observe_many(&self, images: &[u8]) -> (Vec<f32>, Vec<f32>) {
        let x = images_to_tensor(images, Device::Cpu);
        let means = vae::encode_means(&self.vae, &x);
        let latents = to_vec(&means);
        let achieved = match (&self.disentangled, self.layout.vae > 0) {
            (Some(d), true) => to_vec(&Tensor::cat(&[means, d.encode(&x)], 1)),
            (Some(d), false) => to_vec(&d.encode(&x)),
            (None, _) => latents.clone(),
        };
        (latents, achieved)
    }

    /// [`Agent::observe_many`] for one frame.
    pub fn observe(&self, image: &[u8]) -> (Vec<f32>, Vec<f32>) {
        self.observe_many(image)
    }

    /// The policy's action for one observation latent and goal (the policy sees the goal's first
    /// [`GoalLayout::policy_dim`] numbers).
    pub fn act(&self, latent: &[f32], goal: &[f32], deterministic: bool) -> Vec<f32> {
        let goal = &goal[..self.layout.policy_dim().min(goal.len())];
        let input =
            Tensor::cat(&[Tensor::from_slice(latent), Tensor::from_slice(goal)], 0).unsqueeze(0);
        to_vec(&self.policy.act(&input, deterministic))
    }

    pub fn policy_version(&self) -> Option<u64> {
        self.policy_version
    }

    /// Installs broadcast policy weights (all tensors or none).
    pub fn load_policy(&mut self, w: &Weights) -> Result<(), AgentError> {
        if w.network != Policy::NETWORK {
            return Err(AgentError::Mismatch(format!(
                "weights for network {:?}, expected {:?}",
                w.network,
                Policy::NETWORK
            )));
        }
        weights::load_wire(&self.policy_vs, w)?;
        self.policy_version = Some(w.version);
        Ok(())
    }

    pub fn vae_version(&self) -> u64 {
        self.vae_version
    }

    /// Installs the observation VAE's weights as the replay server trains them online (all tensors
    /// or none).
    pub fn load_vae(&mut self, w: &Weights) -> Result<(), AgentError> {
        if w.network != Weights::VAE {
            return Err(AgentError::Mismatch(format!(
                "weights for network {:?}, expected {:?}",
                w.network,
                Weights::VAE
            )));
        }
        weights::load_wire(&self.vae_vs, w)?;
        self.vae_version = w.version;
        Ok(())
    }

    /// Loads the policy from a learner checkpoint's `policy.safetensors` (for evaluation).
    pub fn load_policy_file(&mut self, path: &Path, version: u64) -> Result<(), AgentError> {
        self.policy_vs
            .load(path)
            .map_err(|e| AgentError::Weights(weights::WeightsError::Torch(e)))?;
        self.policy_version = Some(version);
        Ok(())
    }
}

fn to_vec(t: &Tensor) -> Vec<f32> {
    Vec::<f32>::try_from(&t.to_kind(Kind::Float).flatten(0, -1)).unwrap_or_default()
}
