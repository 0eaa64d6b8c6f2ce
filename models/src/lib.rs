//! `wsc-models`: the torch side of wsc.
//!
//! * [`rank_pairing`]: the Shu et al. rank-pairing GAN and its encoder, which learn the disentangled
//!   representation e(s) from weak pairwise labels.
//! * [`spectral_norm`]: spectral normalisation with a persistent power iteration (libtorch has none).
//! * [`disentangle`]: the `wsc disentangle` training run: evaluation, checkpoints, outputs.
//! * [`compute`]: channels-last layouts and bf16 arithmetic for the heavy operations.
//! * [`cpu`]: what the CPU offers for bf16, and the precision `auto`, `f32` or `bf16` resolves to.
//! * [`device`]: CPU or CUDA GPU, as `device = "auto"` resolves here (and libtorch's CUDA backend).
//! * [`conv_leaky`]: the stacks' convolution + leaky ReLU as one autograd node (C++, `csrc/`).
//!   The spectral norm's weight is one too; `native` calls them.
//! * [`adam`]: Adam whose state can be checkpointed, so training resumes exactly.
//! * [`metrics`]: Pearson correlations between latents and factors.
//! * [`sac`]: soft actor-critic (twin Q, automatic entropy, tanh-Gaussian policy) with checkpoints.
//! * [`vae`]: the observation beta-VAE (Bernoulli or Gaussian decoder, rlkit's density estimate) and
//!   its training run.
//! * [`online_vae`]: the VAE as phase 2 trains it on replay images: versions, batches, checkpoints.
//! * [`weights`]: VarStore <-> wire [`Weights`](wsc_proto::messages::Weights) conversion.
//!
//! ```no_run
//! use tch::{nn, Device};
//! let vs = nn::VarStore::new(Device::Cpu);
//! let _layer = nn::linear(vs.root() / "fc", 4, 2, Default::default());
//! let weights = wsc_models::weights::to_wire(&vs, "policy", 1).unwrap();
//! wsc_models::weights::load_wire(&vs, &weights).unwrap();
//! ```

pub mod adam;
pub mod compute;
pub mod conv_leaky;
pub mod cpu;
pub mod device;
pub mod disentangle;
pub mod init;
pub mod metrics;
mod native;
pub mod online_vae;
pub mod openmp;
pub mod rank_pairing;
pub mod sac;
pub mod spectral_norm;
pub mod vae;
pub mod weights;
