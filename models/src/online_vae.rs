//! The observation VAE as phase 2 trains it on replay images (reference section 4.4, DESIGN section 8):
//! it starts from the phase-1 VAE, takes one Adam step per batch handed to it, and its version grows by
//! one with each round of training, so every consumer can say which VAE encoded what. What decides when
//! a round runs and how many batches it has is the schedule (`wsc_config::vae`); where the images come
//! from is the caller's.

use std::collections::HashMap;
use std::path::{Path, PathBuf};

use tch::{nn, Device, Kind, Tensor};
use wsc_proto::messages::{Weights, IMAGE_BYTES};

use crate::adam::Adam;
use crate::rank_pairing::{byte_images_to_input, images_to_tensor};
use crate::vae::{self, Likelihood, Vae, VaeError, VaeInfo};
use crate::weights::{self, WeightsError};

/// One training batch's losses.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct VaeStep {
    /// Reconstruction negative log-likelihood + beta * KL.
    pub loss: f64,
    pub reconstruction: f64,
    pub kl: f64,
    /// The factor head's mean squared error on the labelled batch; SkewFit+pred only.
    pub prediction: Option<f64>,
}

#[derive(Debug, thiserror::Error)]
pub enum OnlineVaeError {
    #[error(transparent)]
    Vae(#[from] VaeError),
    #[error("{0} bytes of images is not a whole number of 48 x 48 RGB images")]
    Images(usize),
    #[error("the VAE's loss became non-finite at batch {batch}: {loss}")]
    NonFinite { batch: u64, loss: f64 },
    #[error("{path}: {source}")]
    Torch {
        path: PathBuf,
        source: tch::TchError,
    },
    #[error(transparent)]
    Weights(#[from] WeightsError),
    #[error("reading a result back from torch: {0}")]
    Readback(#[from] tch::TchError),
}

/// The VAE, its optimiser and its counters.
pub struct OnlineVae {
    info: VaeInfo,
    vs: nn::VarStore,
    vae: Vae,
    adam: Adam,
    beta: f64,
    version: u64,
    batches: u64,
    /// SkewFit+pred's labelled images (N x 48 x 48 x 3 bytes) and targets (N x K), which every
    /// replay batch is paired with a batch of.
    labelled: Option<(Tensor, Tensor)>,
}

impl OnlineVae {
    /// Version 0 is the phase-1 VAE in `dir`, as `wsc vae` wrote it; training continues with a fresh
    /// Adam at `lr` and KL weight `beta` (the reference's online trainer makes a new optimiser too).
    /// A VAE with a factor head goes on training it on the labelled images `wsc vae` left in `dir`.
    pub fn from_pretrained(dir: &Path, lr: f64, beta: f64) -> Result<Self, OnlineVaeError> {
        let (info, vs, vae) = vae::load(dir)?;
        let adam = Adam::new(&vs, lr, 0.9, 0.999);
        let labelled = match &info.config.prediction {
            Some(p) => {
                let k = p.factors.len();
                let set = vae::read_labelled(dir, k)?;
                let n = set.len() as i64;
                Some((
                    Tensor::from_slice(&set.images).view([n, 48, 48, 3]),
                    Tensor::from_slice(&set.targets).view([n, k as i64]),
                ))
            }
            None => None,
        };
        Ok(Self {
            info,
            vs,
            vae,
            adam,
            beta,
            version: 0,
            batches: 0,
            labelled,
        })
    }

    pub fn version(&self) -> u64 {
        self.version
    }

    /// Batches trained on since phase 1.
    pub fn batches(&self) -> u64 {
        self.batches
    }

    pub fn latents(&self) -> usize {
        self.vae.latents as usize
    }

    /// The factors its head predicts; `None` for a VAE without one.
    pub fn predicted_factors(&self) -> Option<&[String]> {
        self.info.config.prediction.as_ref().map(|p| &p.factors[..])
    }

    pub fn likelihood(&self) -> Likelihood {
        self.vae.likelihood
    }

    /// One Adam step on `images` (N x 48 x 48 x 3 RGB bytes), and for a VAE with a factor head on as
    /// many labelled images drawn with replacement (torch's generator). The version does not change
    /// until [`OnlineVae::finish_round`].
    pub fn train_batch(&mut self, images: &[u8]) -> Result<VaeStep, OnlineVaeError> {
        let x = image_tensor(images)?;
        let (mut loss, reconstruction, kl) = self.vae.loss(&x, self.beta);
        let mut prediction = None;
        if let Some((images, targets)) = &self.labelled {
            let picks =
                Tensor::randint(images.size()[0], [x.size()[0]], (Kind::Int64, Device::Cpu));
            let labelled = byte_images_to_input(&images.index_select(0, &picks));
            if let Some(p) = self
                .vae
                .prediction_loss(&labelled, &targets.index_select(0, &picks))
            {
                prediction = Some(p.mse.double_value(&[]));
                loss = &loss + p.term;
            }
        }
        let step = VaeStep {
            loss: loss.double_value(&[]),
            reconstruction: reconstruction.double_value(&[]),
            kl: kl.double_value(&[]),
            prediction,
        };
        if !step.loss.is_finite() {
            return Err(OnlineVaeError::NonFinite {
                batch: self.batches,
                loss: step.loss,
            });
        }
        self.adam.backward_step(&loss);
        self.batches += 1;
        Ok(step)
    }

    /// Ends a round of training: the weights as they are now are the next version. Returns it.
    pub fn finish_round(&mut self) -> u64 {
        self.version += 1;
        self.version
    }

    /// The current weights as a message for the actors (network [`Weights::VAE`]).
    pub fn weights(&self) -> Result<Weights, OnlineVaeError> {
        Ok(weights::to_wire(&self.vs, Weights::VAE, self.version)?)
    }

    /// Encoder means of `images`, `N x latents` row-major.
    pub fn encode(&self, images: &[u8]) -> Result<Vec<f32>, OnlineVaeError> {
        encode_with(&self.vae, images)
    }

    /// A copy of the weights as they are now, under the current version, that further training
    /// leaves alone: what encodes the served latents while this VAE trains on.
    pub fn frozen(&self) -> Result<FrozenVae, OnlineVaeError> {
        let mut vs = nn::VarStore::new(Device::Cpu);
        let vae = Vae::from_config(vs.root(), &self.info.config);
        vs.copy(&self.vs)?;
        Ok(FrozenVae {
            info: self.info.clone(),
            vs,
            vae,
            version: self.version,
        })
    }

    /// Writes the weights, the optimiser and the counters into `dir` (which must exist): a VAE folder
    /// as `wsc vae` writes one (`model.json`, `vae.safetensors`), so `wsc eval` and the actors load
    /// it as such, plus `vae.adam.safetensors` with the counters as tensors.
    pub fn save(&self, dir: &Path) -> Result<(), OnlineVaeError> {
        write_vae_folder(&self.vs, &self.info, dir)?;
        let mut state = self.adam.state();
        state.push(("vae.version".into(), counter(self.version)));
        state.push(("vae.batches".into(), counter(self.batches)));
        let path = dir.join(ADAM_FILE);
        Tensor::write_safetensors(&state, &path).map_err(torch_error(&path))
    }

    /// Restores what [`OnlineVae::save`] wrote into this VAE (same latent size and layers).
    pub fn load(&mut self, dir: &Path) -> Result<(), OnlineVaeError> {
        let read = |file: &str| {
            let path = dir.join(file);
            let named = Tensor::read_safetensors(&path).map_err(torch_error(&path))?;
            Ok::<_, OnlineVaeError>((named.into_iter().collect::<HashMap<_, _>>(), path))
        };
        let (saved, path) = read(WEIGHTS_FILE)?;
        weights::copy_into(&self.vs, &saved, &path).map_err(torch_error(&path))?;
        let (state, path) = read(ADAM_FILE)?;
        self.adam
            .restore(&state, &path.display().to_string())
            .map_err(torch_error(&path))?;
        let count = |name: &str| {
            state
                .get(name)
                .map(|t| t.int64_value(&[0]).max(0) as u64)
                .ok_or_else(|| OnlineVaeError::Torch {
                    path: path.clone(),
                    source: tch::TchError::TensorNameNotFound(
                        name.to_string(),
                        path.display().to_string(),
                    ),
                })
        };
        self.version = count("vae.version")?;
        self.batches = count("vae.batches")?;
        Ok(())
    }
}

/// One version of the VAE, for encoding only.
pub struct FrozenVae {
    info: VaeInfo,
    vs: nn::VarStore,
    vae: Vae,
    version: u64,
}

impl FrozenVae {
    /// A VAE folder written by [`OnlineVae::save`] (or by `wsc vae`), as version `version`.
    pub fn load(dir: &Path, version: u64) -> Result<Self, OnlineVaeError> {
        let (info, vs, vae) = vae::load(dir)?;
        Ok(Self {
            info,
            vs,
            vae,
            version,
        })
    }

    pub fn latents(&self) -> usize {
        self.info.latents
    }

    pub fn version(&self) -> u64 {
        self.version
    }

    /// Encoder means of `images`, `N x latents` row-major.
    pub fn encode(&self, images: &[u8]) -> Result<Vec<f32>, OnlineVaeError> {
        encode_with(&self.vae, images)
    }

    /// rlkit's estimate of log p(x) per image ([`Vae::log_density_as`]) with p(x | z) the
    /// `likelihood` around the decoder's mean, for Skew-Fit's weights.
    pub fn log_densities(
        &self,
        images: &[u8],
        samples: i64,
        likelihood: Likelihood,
    ) -> Result<Vec<f64>, OnlineVaeError> {
        let x = image_tensor(images)?;
        let log_px = crate::compute::in_batches(&x, |chunk| {
            self.vae.log_density_as(chunk, samples, likelihood)
        });
        Ok(Vec::<f64>::try_from(log_px.to_kind(Kind::Double))?)
    }

    /// These weights as a message for the actors (network [`Weights::VAE`]).
    pub fn weights(&self) -> Result<Weights, OnlineVaeError> {
        Ok(weights::to_wire(&self.vs, Weights::VAE, self.version)?)
    }
}

fn encode_with(vae: &Vae, images: &[u8]) -> Result<Vec<f32>, OnlineVaeError> {
    let x = image_tensor(images)?;
    let means = tch::no_grad(|| vae::encode_means(vae, &x));
    Ok(Vec::<f32>::try_from(means.flatten(0, -1))?)
}

/// `model.json` and `vae.safetensors`, as `wsc vae` writes them, into `dir` (which must exist).
fn write_vae_folder(vs: &nn::VarStore, info: &VaeInfo, dir: &Path) -> Result<(), OnlineVaeError> {
    let path = dir.join(WEIGHTS_FILE);
    Tensor::write_safetensors(&weights::sorted_variables(vs), &path).map_err(torch_error(&path))?;
    let path = dir.join("model.json");
    let text = serde_json::to_string_pretty(info).unwrap_or_default();
    std::fs::write(&path, text).map_err(|e| OnlineVaeError::Torch {
        path: path.clone(),
        source: tch::TchError::Io(e),
    })
}

/// The files [`OnlineVae::save`] writes.
pub const WEIGHTS_FILE: &str = "vae.safetensors";
pub const ADAM_FILE: &str = "vae.adam.safetensors";

fn counter(value: u64) -> Tensor {
    Tensor::from_slice(&[i64::try_from(value).unwrap_or(i64::MAX)])
}

fn image_tensor(images: &[u8]) -> Result<Tensor, OnlineVaeError> {
    if images.is_empty() || !images.len().is_multiple_of(IMAGE_BYTES) {
        return Err(OnlineVaeError::Images(images.len()));
    }
    Ok(images_to_tensor(images, Device::Cpu))
}

fn torch_error(path: &Path) -> impl FnOnce(tch::TchError) -> OnlineVaeError {
    let path = path.to_path_buf();
    move |source| OnlineVaeError::Torch { path, source }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::vae::VaeConfig;

    /// Images that differ by where a bright square is, `count` of them.
    fn squares(count: usize) -> Vec<u8> {
        let mut images = Vec::with_capacity(count * IMAGE_BYTES);
        for i in 0..count {
            for p in 0..48 * 48 {
                let (r, c) = (p / 48, p % 48);
                let on = r / 12 == i % 4 && c / 12 == (i / 4) % 4;
                images.extend(if on { [230u8, 230, 230] } else { [20, 20, 20] });
            }
        }
        images
    }

    fn pretrained(dir: &Path, likelihood: Likelihood) {
        let config = VaeConfig {
            latents: 4,
            likelihood,
            beta: 1.0,
            batch: 16,
            epochs: 1,
            batches_per_epoch: 2,
            ..Default::default()
        };
        vae::train(&config, &squares(16), None, Device::Cpu, dir, |_| {}).unwrap();
    }

    #[test]
    fn a_factor_head_goes_on_learning_from_the_labelled_images_beside_each_batch() {
        let dir = tempfile::tempdir().unwrap();
        let images = squares(16);
        // The square's row and column, normalised.
        let targets: Vec<f32> = (0..16)
            .flat_map(|i| [(i % 4) as f32 / 3.0, ((i / 4) % 4) as f32 / 3.0])
            .collect();
        let config = VaeConfig {
            latents: 4,
            beta: 1.0,
            batch: 16,
            epochs: 1,
            batches_per_epoch: 2,
            prediction: Some(vae::FactorPrediction {
                factors: vec!["row".into(), "col".into()],
                ranges: vec![[0.0, 3.0]; 2],
                weight: 1.0,
            }),
            ..Default::default()
        };
        vae::train(
            &config,
            &images,
            Some(&targets),
            Device::Cpu,
            dir.path(),
            |_| {},
        )
        .unwrap();
        tch::manual_seed(1);
        let mut online = OnlineVae::from_pretrained(dir.path(), 1e-3, 1.0).unwrap();
        // Replay batches of other images (no square at all): only the labelled batch teaches the head.
        let replay = vec![20u8; 16 * IMAGE_BYTES];
        let first = online.train_batch(&replay).unwrap();
        for _ in 0..60 {
            online.train_batch(&replay).unwrap();
        }
        let last = online.train_batch(&replay).unwrap();
        let (a, b) = (first.prediction.unwrap(), last.prediction.unwrap());
        assert!(b < 0.5 * a, "the head's MSE {a} -> {b}");
        // A saved round keeps the head: the actors' and eval's VAE has the same layers.
        online.finish_round();
        let saved = tempfile::tempdir().unwrap();
        online.save(saved.path()).unwrap();
        let (info, _, _) = vae::load(saved.path()).unwrap();
        assert_eq!(info.config.prediction, config.prediction);
        std::fs::remove_file(dir.path().join(vae::PREDICTION_FILE)).unwrap();
        let err = OnlineVae::from_pretrained(dir.path(), 1e-3, 1.0)
            .err()
            .unwrap();
        assert!(err.to_string().contains(vae::PREDICTION_FILE), "{err}");
        // Without a head, no prediction is reported.
        let plain = tempfile::tempdir().unwrap();
        pretrained(plain.path(), Likelihood::Bernoulli);
        let mut online = OnlineVae::from_pretrained(plain.path(), 1e-3, 1.0).unwrap();
        assert_eq!(online.train_batch(&replay).unwrap().prediction, None);
    }

    #[test]
    fn training_rounds_version_the_weights_and_a_checkpoint_restores_them() {
        let dir = tempfile::tempdir().unwrap();
        pretrained(dir.path(), Likelihood::Gaussian);
        tch::manual_seed(0);
        let mut online = OnlineVae::from_pretrained(dir.path(), 1e-3, 20.0).unwrap();
        assert_eq!((online.version(), online.batches()), (0, 0));
        assert_eq!(online.likelihood(), Likelihood::Gaussian);
        let before = online.encode(&squares(4)).unwrap();
        let images = squares(16);
        let first = online.train_batch(&images).unwrap();
        for _ in 0..20 {
            online.train_batch(&images).unwrap();
        }
        let last = online.train_batch(&images).unwrap();
        assert!(last.loss < first.loss, "{first:?} -> {last:?}");
        assert_eq!(online.version(), 0, "training alone makes no version");
        assert_eq!(online.finish_round(), 1);
        let weights = online.weights().unwrap();
        assert_eq!((weights.network.as_str(), weights.version), ("vae", 1));
        let after = online.encode(&squares(4)).unwrap();
        assert_eq!(after.len(), 4 * 4);
        assert_ne!(before, after, "training moved the encoder");

        let saved = tempfile::tempdir().unwrap();
        online.save(saved.path()).unwrap();
        let mut restored = OnlineVae::from_pretrained(dir.path(), 1e-3, 20.0).unwrap();
        restored.load(saved.path()).unwrap();
        assert_eq!((restored.version(), restored.batches()), (1, 22));
        assert_eq!(restored.encode(&squares(4)).unwrap(), after);
        assert_eq!(restored.weights().unwrap(), weights);
        // The optimiser's moments and step count came back too, so training goes on as it would have.
        // (Compared directly: the next steps' noise comes from torch's generator, which the other
        // tests of this process share.)
        let (a, b) = (online.adam.state(), restored.adam.state());
        assert_eq!(a.len(), b.len());
        for ((name, x), (other, y)) in a.iter().zip(&b) {
            assert_eq!(name, other);
            assert!(x.equal(y), "{name} differs after the restore");
        }
    }

    #[test]
    fn bad_image_buffers_and_missing_files_are_named() {
        let dir = tempfile::tempdir().unwrap();
        pretrained(dir.path(), Likelihood::Bernoulli);
        let mut online = OnlineVae::from_pretrained(dir.path(), 1e-3, 1.0).unwrap();
        let err = online.train_batch(&[0u8; 100]).unwrap_err().to_string();
        assert!(err.contains("100 bytes"), "{err}");
        assert!(online.encode(&[]).is_err());
        let empty = tempfile::tempdir().unwrap();
        let err = online.load(empty.path()).unwrap_err().to_string();
        assert!(err.contains(WEIGHTS_FILE), "{err}");
        assert_eq!(
            online
                .frozen()
                .unwrap()
                .log_densities(&squares(3), 2, Likelihood::Gaussian)
                .unwrap()
                .len(),
            3
        );
    }
}
