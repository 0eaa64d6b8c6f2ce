//! The binary message types. Shapes are flat `Vec`s with explicit dimensions so that the receiver can
//! check them ([`WireMessage::validate`]) and hand them to torch or MuJoCo without reshaping guesswork.

use serde::{Deserialize, Serialize};

use crate::codec::{MessageKind, WireMessage};

/// Side length of every image observation, in pixels.
pub const IMAGE_SIZE: usize = 48;
/// Bytes of one HWC RGB image.
pub const IMAGE_BYTES: usize = IMAGE_SIZE * IMAGE_SIZE * 3;

const MIB: u64 = 1024 * 1024;

/// The largest message any kind may be on the wire (its header included). zenoh's receive buffer is
/// capped at this (`wsc_node::network`), so no peer can make a process reassemble more.
pub const MAX_WIRE_BYTES: u64 = 64 * MIB + crate::codec::HEADER_LEN as u64;

/// Who produced a message: an actor's stable id plus an epoch that grows each time the process restarts,
/// so the replay server can tell a restarted actor's episodes from stale duplicates.
#[derive(Debug, Clone, PartialEq, Eq, Hash, Serialize, Deserialize)]
pub struct ActorId {
    pub id: String,
    pub epoch: u32,
}

/// One whole episode rolled out by an actor.
///
/// With `steps` transitions there are `steps + 1` frames, achieved latents and factor rows: index `t`
/// is the state before action `t`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Episode {
    pub actor: ActorId,
    /// Counts episodes per actor epoch; with `actor` it identifies this message.
    pub episode_index: u64,
    /// The environment seed the episode was reset with (reproduces it exactly).
    pub seed: u64,
    pub task: String,
    /// Version of the policy weights that chose the actions.
    pub policy_version: u64,
    pub steps: u32,
    pub action_dim: u32,
    /// |I|: length of the goal and of each achieved latent.
    pub goal_dim: u32,
    /// K: number of raw factors per row.
    pub factor_dim: u32,
    /// Size of the observation encoder's latent (the VAE mean the policy saw).
    pub latent_dim: u32,
    /// Version of the observation VAE that encoded `observation_latents` (and, for the VAE-space
    /// methods, `achieved` and an image goal): 0 is the phase-1 VAE.
    pub vae_version: u64,
    /// `(steps + 1) x 48 x 48 x 3` RGB bytes. (`serde_bytes` writes them in one copy; the bytes on
    /// the wire are the same as a plain `Vec<u8>`'s under bincode.)
    #[serde(with = "serde_bytes")]
    pub frames: Vec<u8>,
    /// `steps x action_dim`.
    #[serde(with = "crate::f32_bytes")]
    pub actions: Vec<f32>,
    /// The goal the policy was conditioned on, normalised to the goal box.
    #[serde(with = "crate::f32_bytes")]
    pub goal: Vec<f32>,
    /// `(steps + 1) x goal_dim`: e_I(s_t), normalised.
    #[serde(with = "crate::f32_bytes")]
    pub achieved: Vec<f32>,
    /// `(steps + 1) x latent_dim`: the observation encoder's mean of each frame, as the policy saw it.
    #[serde(with = "crate::f32_bytes")]
    pub observation_latents: Vec<f32>,
    /// `(steps + 1) x factor_dim`: true raw factor values (for evaluation only; never a policy input).
    #[serde(with = "crate::f32_bytes")]
    pub factors: Vec<f32>,
}

impl WireMessage for Episode {
    const KIND: MessageKind = MessageKind::Episode;
    /// A Door episode (101 frames) is about 0.7 MB; this leaves room for longer custom horizons.
    const MAX_BODY_BYTES: u64 = 32 * MIB;

    fn validate(&self) -> Result<(), Invalid> {
        let steps = self.steps as usize;
        let states = steps + 1;
        check_len("frames", self.frames.len(), states * IMAGE_BYTES)?;
        check_len(
            "actions",
            self.actions.len(),
            steps * self.action_dim as usize,
        )?;
        check_len("goal", self.goal.len(), self.goal_dim as usize)?;
        check_len(
            "achieved",
            self.achieved.len(),
            states * self.goal_dim as usize,
        )?;
        check_len(
            "factors",
            self.factors.len(),
            states * self.factor_dim as usize,
        )?;
        check_len(
            "observation_latents",
            self.observation_latents.len(),
            states * self.latent_dim as usize,
        )?;
        if self.steps == 0 {
            return Err(Invalid::NoSteps);
        }
        check_bounded("actions", &self.actions, MAX_ACTION)?;
        check_bounded(
            "observation_latents",
            &self.observation_latents,
            MAX_MAGNITUDE,
        )?;
        check_bounded("goal", &self.goal, MAX_MAGNITUDE)?;
        check_bounded("achieved", &self.achieved, MAX_MAGNITUDE)?;
        check_bounded("factors", &self.factors, MAX_MAGNITUDE)
    }
}

/// The method of a run: which goal space its goals, achieved goals and rewards live in. The learner
/// names it in every sample request, so a replay configured for another method refuses instead of
/// serving goals of the wrong space. In a run configuration file it is the top-level key `method`.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq, Hash, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum SampleKind {
    /// Goals and rewards in the normalised disentangled space e_I, prior Uniform[0, 1]^|I| (the
    /// paper's method).
    #[default]
    Wsc,
    /// HER in VAE space: goals explored from the VAE prior N(0, I), relabelled with the rollout's goal
    /// or a future achieved one only, reward -||z(s') - z_g|| on the VAE means.
    Her,
    /// RIG: goals from the VAE prior N(0, I), reward -||z(s') - z_g|| on the VAE means.
    Rig,
    /// SkewFit: goals from the skewed replay distribution, VAE-space reward.
    #[serde(rename = "skewfit")]
    SkewFit,
    /// SkewFit+pred (the paper's section 5.2): SkewFit whose VAE also predicts the labelled
    /// factors' exact values from its encoder mean, an auxiliary loss on the weak-label dataset.
    #[serde(rename = "skewfit-pred")]
    SkewFitPred,
    /// SkewFit+DR (the paper's figure 6): SkewFit's goals in VAE space, rewarded in the disentangled
    /// space, -||e_I(s') - g_I|| - alpha ||z(s') - z_g||. Its goals carry both encodings of one image.
    #[serde(rename = "skewfit-dr")]
    SkewFitDr,
}

impl SampleKind {
    /// Every method the protocol names.
    pub const ALL: [SampleKind; 6] = [
        Self::Wsc,
        Self::Her,
        Self::Rig,
        Self::SkewFit,
        Self::SkewFitPred,
        Self::SkewFitDr,
    ];

    pub fn name(self) -> &'static str {
        match self {
            Self::Wsc => "wsc",
            Self::Her => "her",
            Self::Rig => "rig",
            Self::SkewFit => "skewfit",
            Self::SkewFitPred => "skewfit-pred",
            Self::SkewFitDr => "skewfit-dr",
        }
    }

    /// Whether the VAE trains on, and goals come from, replay images weighted by p(x)^alpha.
    pub fn skews_replay(self) -> bool {
        matches!(self, Self::SkewFit | Self::SkewFitPred | Self::SkewFitDr)
    }

    /// Whether the observation VAE also learns to predict the labelled factors.
    pub fn predicts_factors(self) -> bool {
        self == Self::SkewFitPred
    }

    /// Whether the policy's goals live in the observation VAE's latent space (every method but WSC).
    pub fn goals_in_vae_space(self) -> bool {
        self != Self::Wsc
    }

    /// Whether goals, achieved goals and rewards include the normalised disentangled encoding e_I
    /// (WSC, and SkewFit+DR beside its VAE latents).
    pub fn uses_disentangled_space(self) -> bool {
        matches!(self, Self::Wsc | Self::SkewFitDr)
    }
}

impl std::str::FromStr for SampleKind {
    type Err = String;

    /// A method by its name in run files, or an error listing the names.
    fn from_str(s: &str) -> Result<Self, String> {
        Self::ALL
            .into_iter()
            .find(|m| m.name() == s)
            .ok_or_else(|| {
                format!(
                    "unknown method {s:?}; the methods are {}",
                    Self::ALL.map(Self::name).join(", ")
                )
            })
    }
}

impl std::fmt::Display for SampleKind {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str(self.name())
    }
}

/// The learner's query to the replay server.
#[derive(Debug, Clone, PartialEq, Eq, Serialize, Deserialize)]
pub struct SampleRequest {
    pub batch_size: u32,
    pub kind: SampleKind,
    /// Also send the images (the learner trains on latents; image consumers such as an online VAE
    /// ask for them).
    pub with_images: bool,
}

impl SampleRequest {
    /// Larger batches are refused: a reply must stay below [`SampleReply::MAX_BODY_BYTES`].
    pub const MAX_BATCH: u32 = 4096;
}

impl WireMessage for SampleRequest {
    const KIND: MessageKind = MessageKind::SampleRequest;
    const MAX_BODY_BYTES: u64 = 1024;

    fn validate(&self) -> Result<(), Invalid> {
        if self.batch_size == 0 || self.batch_size > Self::MAX_BATCH {
            return Err(Invalid::BatchSize {
                got: self.batch_size,
                max: Self::MAX_BATCH,
            });
        }
        Ok(())
    }
}

/// A batch of relabelled transitions `(s, a, s', g, r)`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct TransitionBatch {
    pub batch_size: u32,
    pub action_dim: u32,
    pub goal_dim: u32,
    pub latent_dim: u32,
    /// `batch_size x 48 x 48 x 3` each, or empty when the request did not ask for images.
    #[serde(with = "serde_bytes")]
    pub observations: Vec<u8>,
    #[serde(with = "serde_bytes")]
    pub next_observations: Vec<u8>,
    /// `batch_size x latent_dim` each: the observation encoder's means.
    #[serde(with = "crate::f32_bytes")]
    pub observation_latents: Vec<f32>,
    #[serde(with = "crate::f32_bytes")]
    pub next_observation_latents: Vec<f32>,
    /// `batch_size x action_dim`.
    #[serde(with = "crate::f32_bytes")]
    pub actions: Vec<f32>,
    /// `batch_size x goal_dim`: the (possibly relabelled) goals.
    #[serde(with = "crate::f32_bytes")]
    pub goals: Vec<f32>,
    /// `batch_size`: rewards recomputed for the relabelled goals.
    #[serde(with = "crate::f32_bytes")]
    pub rewards: Vec<f32>,
    /// Oldest policy version that contributed a transition (for staleness stats).
    pub oldest_policy_version: u64,
    /// Transitions the replay server has accepted in total: the run's env-step count.
    pub inserted_transitions: u64,
    /// The VAE version that encoded every latent of this batch (one version per batch).
    pub vae_version: u64,
    /// The newest VAE version trained so far: `vae_newest - vae_version` is how many versions old
    /// the batch's latents are.
    pub vae_newest: u64,
}

/// The replay server's answer to a [`SampleRequest`].
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub enum SampleReply {
    Batch(TransitionBatch),
    /// Not enough data yet, or the samples-per-insert limiter says wait; `reason` says which.
    NotReady {
        reason: String,
        stored_transitions: u64,
    },
    /// The request itself was refused.
    Refused {
        reason: String,
    },
}

impl WireMessage for SampleReply {
    const KIND: MessageKind = MessageKind::SampleReply;
    /// 4096 transitions of two images each is 57 MB.
    const MAX_BODY_BYTES: u64 = 64 * MIB;

    fn validate(&self) -> Result<(), Invalid> {
        let SampleReply::Batch(b) = self else {
            return Ok(());
        };
        let n = b.batch_size as usize;
        let images = if b.observations.is_empty() {
            0
        } else {
            n * IMAGE_BYTES
        };
        check_len("observations", b.observations.len(), images)?;
        check_len("next_observations", b.next_observations.len(), images)?;
        let latents = n * b.latent_dim as usize;
        check_len("observation_latents", b.observation_latents.len(), latents)?;
        check_len(
            "next_observation_latents",
            b.next_observation_latents.len(),
            latents,
        )?;
        check_len("actions", b.actions.len(), n * b.action_dim as usize)?;
        check_len("goals", b.goals.len(), n * b.goal_dim as usize)?;
        check_len("rewards", b.rewards.len(), n)?;
        check_bounded("observation_latents", &b.observation_latents, MAX_MAGNITUDE)?;
        check_bounded(
            "next_observation_latents",
            &b.next_observation_latents,
            MAX_MAGNITUDE,
        )?;
        check_bounded("actions", &b.actions, MAX_ACTION)?;
        check_bounded("goals", &b.goals, MAX_MAGNITUDE)?;
        // A reward is minus a distance between two bounded points of at most a few hundred dimensions.
        check_bounded("rewards", &b.rewards, MAX_REWARD)
    }
}

/// The replay server's answer on `wsc/<run>/admit`: may an actor start its next episode? This is the
/// insert side of the samples-per-insert limiter; actors ask before each episode, so the update-to-data
/// ratio holds however many of them run.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Admission {
    pub admitted: bool,
    /// Why not, when not admitted.
    pub reason: String,
    /// The episode's exploration goal, where the run draws them from the replay (Skew-Fit on Pickup
    /// and Door): the latent of a stored image, at the VAE version the replay serves.
    pub replay_goal: Option<Vec<f32>>,
}

impl Admission {
    /// The longest goal an admission carries (the VAE latent sizes are 4 to 256).
    pub const MAX_GOAL: usize = 1024;
}

impl WireMessage for Admission {
    const KIND: MessageKind = MessageKind::Admission;
    const MAX_BODY_BYTES: u64 = 8192;

    fn validate(&self) -> Result<(), Invalid> {
        let Some(goal) = &self.replay_goal else {
            return Ok(());
        };
        if goal.len() > Self::MAX_GOAL {
            return Err(Invalid::Length {
                what: "replay_goal".into(),
                got: goal.len(),
                expected: Self::MAX_GOAL,
            });
        }
        check_bounded("replay_goal", goal, MAX_MAGNITUDE)
    }
}

/// One named tensor, row-major.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct NamedTensor {
    pub name: String,
    pub shape: Vec<u32>,
    #[serde(with = "crate::f32_bytes")]
    pub data: Vec<f32>,
}

/// A versioned set of network weights. Receivers keep only the newest version they have seen.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Weights {
    /// Which network these belong to ("policy", "vae", ...).
    pub network: String,
    pub version: u64,
    pub tensors: Vec<NamedTensor>,
}

impl Weights {
    /// [`Weights::network`] of the SAC policy.
    pub const POLICY: &'static str = "policy";
    /// [`Weights::network`] of the observation VAE trained online.
    pub const VAE: &'static str = "vae";
}

impl WireMessage for Weights {
    const KIND: MessageKind = MessageKind::Weights;
    /// The SAC policy is about 1.5 MB and the VAE about 2 MB in f32.
    const MAX_BODY_BYTES: u64 = 64 * MIB;

    fn validate(&self) -> Result<(), Invalid> {
        for t in &self.tensors {
            let elements = t
                .shape
                .iter()
                .try_fold(1usize, |acc, &d| acc.checked_mul(d as usize))
                .ok_or_else(|| Invalid::ShapeOverflow {
                    tensor: t.name.clone(),
                    shape: t.shape.clone(),
                })?;
            check_len(&format!("tensor {}", t.name), t.data.len(), elements)?;
            check_finite(&t.name, &t.data)?;
        }
        Ok(())
    }
}

/// What is wrong with a message that decoded but does not hold together.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum Invalid {
    #[error("{what} has {got} elements, the header implies {expected}")]
    Length {
        what: String,
        got: usize,
        expected: usize,
    },
    #[error("{what}[{index}] is {value}")]
    NonFinite {
        what: String,
        index: usize,
        value: f32,
    },
    #[error("{what}[{index}] is {value}, beyond the bound {bound}")]
    OutOfRange {
        what: String,
        index: usize,
        value: f32,
        bound: f32,
    },
    #[error("an episode needs at least one step")]
    NoSteps,
    #[error("batch size {got} outside 1..={max}")]
    BatchSize { got: u32, max: u32 },
    #[error("tensor {tensor}: shape {shape:?} overflows")]
    ShapeOverflow { tensor: String, shape: Vec<u32> },
}

fn check_len(what: &str, got: usize, expected: usize) -> Result<(), Invalid> {
    if got != expected {
        return Err(Invalid::Length {
            what: what.to_string(),
            got,
            expected,
        });
    }
    Ok(())
}

/// Largest magnitude accepted for a latent, goal, achieved goal or raw factor value. Encoder means,
/// normalised goals and factors in metres, radians or light levels are all far inside it; a value beyond
/// it can only be a fault or an attack, and one such value (1e18 was tried) destroys the critic.
pub const MAX_MAGNITUDE: f32 = 1e4;
/// Actions are tanh-squashed: within [-1, 1].
pub const MAX_ACTION: f32 = 1.0;
/// Largest reward magnitude in a batch.
pub const MAX_REWARD: f32 = 1e6;

/// Finite and within `bound` in magnitude.
fn check_bounded(what: &str, values: &[f32], bound: f32) -> Result<(), Invalid> {
    check_finite(what, values)?;
    match values.iter().position(|v| v.abs() > bound) {
        Some(index) => Err(Invalid::OutOfRange {
            what: what.to_string(),
            index,
            value: values[index],
            bound,
        }),
        None => Ok(()),
    }
}

fn check_finite(what: &str, values: &[f32]) -> Result<(), Invalid> {
    match values.iter().position(|v| !v.is_finite()) {
        Some(index) => Err(Invalid::NonFinite {
            what: what.to_string(),
            index,
            value: values[index],
        }),
        None => Ok(()),
    }
}
