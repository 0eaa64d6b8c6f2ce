//! The observation beta-VAE (reference section 5, DESIGN section 8): the policy's image encoder, and the
//! representation of the RIG / SkewFit / HER baselines.
//!
//! Encoder: conv 16 k5 s3 (15x15), conv 32 k3 s2 (7x7), conv 64 k3 s2 (3x3), ReLU after each, flatten
//! (576), linear 576; heads mu = linear(576 -> L) and logvar = log(1e-3) + |linear(576 -> L)|.
//! Decoder: linear(L -> 576), ReLU, (64, 3, 3), conv-transpose 32 k3 s2 (7), 16 k3 s2 (15), 3 k6 s3 (48),
//! ReLU between. Loss: reconstruction negative log-likelihood + beta * KL summed over latent
//! dimensions, both averaged over the batch, with one of rlkit's two decoders ([`Likelihood`]):
//! * `bernoulli` (the default): sigmoid output, binary cross-entropy summed over the 6912 pixel values
//!   (rlkit's mean times the image length);
//! * `gaussian`: rlkit's `gaussian_identity_variance`, the output clamped to [0, 1] and the per-pixel
//!   *mean* squared error, which is what rlkit's Skew-Fit and RIG examples train with.
//!
//! Why Bernoulli for WSC's 256-d VAE: a per-pixel mean reconstruction term against beta 20 on a 256-d
//! KL makes every latent cost more than any picture detail repays: trained that way on push1 the VAE
//! collapsed to the mean image (KL 0.14 nats), which would leave the policy blind.
//!
//! SkewFit+pred's VAE has one more layer, [`FactorPrediction`]'s head: linear from the encoder mean to
//! the labelled factors, then a sigmoid, trained with a mean squared error against the factors
//! normalised to [0, 1] over the training images (the paper's appendix, "SkewFit+pred"; the reference
//! code's `fc3`). The head reads the mean, not the last hidden layer, which the paper found worse.
//!
//! [`Vae::log_density`] is rlkit's importance-sampled estimate of log p(x), which Skew-Fit raises to
//! its power to weight replay images.

use std::fs;
use std::path::{Path, PathBuf};
use std::time::Instant;

use rand::seq::SliceRandom;
use rand::Rng;
use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;
use serde::{Deserialize, Serialize};
use tch::{nn, Device, Kind, Tensor};

use crate::adam::Adam;
use crate::rank_pairing::images_to_tensor;

pub use wsc_config::baselines::Likelihood;

/// Settings with the reference defaults.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct VaeConfig {
    /// Latent size (reference `representation_size` 256).
    pub latents: i64,
    /// The decoder's distribution (absent in the `model.json` of VAEs trained before the choice
    /// existed, which were all Bernoulli).
    #[serde(default)]
    pub likelihood: Likelihood,
    /// KL weight: 20 for Push and Door, 30 for Pickup.
    pub beta: f64,
    pub batch: i64,
    pub lr: f64,
    /// Epochs as the reference counts them: `batches_per_epoch` batches drawn with replacement.
    pub epochs: u64,
    pub batches_per_epoch: u64,
    /// Fraction of the training images held out for the test loss.
    pub test_fraction: f64,
    pub seed: u64,
    /// SkewFit+pred's factor head; `None` for every other method's VAE.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub prediction: Option<FactorPrediction>,
}

/// What SkewFit+pred's head predicts and how much its error weighs.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct FactorPrediction {
    /// The predicted factors' names, in the head's output order.
    pub factors: Vec<String>,
    /// Each factor's [min, max] over the training images: a target is (value - min) / (max - min).
    pub ranges: Vec<[f32; 2]>,
    /// c of c * MSE, on the scale of a per-pixel reconstruction error
    /// (`wsc_config::baselines::FactorPredictionConfig`).
    pub weight: f64,
}

/// The images a VAE's factor head trains on and their targets in [0, 1], what `wsc vae` writes to
/// [`PREDICTION_FILE`] for phase 2 to go on training the head.
#[derive(Debug, Clone, PartialEq)]
pub struct LabelledImages {
    /// N x 48 x 48 x 3 RGB.
    pub images: Vec<u8>,
    /// N x K, row-major.
    pub targets: Vec<f32>,
}

impl LabelledImages {
    pub fn len(&self) -> usize {
        self.images.len() / IMAGE_BYTES
    }

    pub fn is_empty(&self) -> bool {
        self.images.is_empty()
    }
}

/// The file of a VAE folder with its head's labelled images.
pub const PREDICTION_FILE: &str = "prediction.safetensors";

const IMAGE_BYTES: usize = 48 * 48 * 3;

impl Default for VaeConfig {
    fn default() -> Self {
        // Reference pretraining: 1000 epochs of 100 batches of 128.
        Self {
            latents: 256,
            likelihood: Likelihood::Bernoulli,
            beta: 20.0,
            batch: 128,
            lr: 1e-3,
            epochs: 1000,
            batches_per_epoch: 100,
            test_fraction: 0.1,
            seed: 0,
            prediction: None,
        }
    }
}

#[derive(Debug)]
struct Conv {
    weight: Tensor,
    bias: Tensor,
    stride: i64,
}

impl Conv {
    /// rlkit's `fanin_init` quirk is not reproduced: a uniform bound from the true fan-in.
    fn new(
        path: nn::Path,
        inputs: i64,
        outputs: i64,
        kernel: i64,
        stride: i64,
        transposed: bool,
    ) -> Self {
        let fan_in = inputs * kernel * kernel;
        let bound = 1.0 / (fan_in as f64).sqrt();
        let shape = if transposed {
            [inputs, outputs, kernel, kernel]
        } else {
            [outputs, inputs, kernel, kernel]
        };
        Self {
            weight: path.var(
                "weight",
                &shape,
                nn::Init::Uniform {
                    lo: -bound,
                    up: bound,
                },
            ),
            bias: path.zeros("bias", &[outputs]),
            stride,
        }
    }
}

fn dense(path: nn::Path, inputs: i64, outputs: i64) -> nn::Linear {
    // PyTorch's default bound, U(+-1/sqrt(fan_in)). The reference's U(+-1e-3) makes the decoder's
    // first layer blind to z at the start (z * 1e-3), and on push1 the VAE then settled on the mean
    // image (KL 0.25 nats after 1000 batches, for beta 20 and even beta 1) before z carried anything.
    let bound = 1.0 / (inputs as f64).sqrt();
    let init = nn::Init::Uniform {
        lo: -bound,
        up: bound,
    };
    let config = nn::LinearConfig {
        ws_init: init,
        bs_init: Some(init),
        bias: true,
    };
    nn::linear(path, inputs, outputs, config)
}

/// SkewFit+pred's dense layer on the encoder mean, and its loss's weight.
#[derive(Debug)]
struct FactorHead {
    linear: nn::Linear,
    weight: f64,
}

/// [`Vae::prediction_loss`]: the term for the total loss and the mean squared error it weighs.
pub struct PredictionLoss {
    pub term: Tensor,
    pub mse: Tensor,
}

/// The network.
#[derive(Debug)]
pub struct Vae {
    convs: [Conv; 3],
    hidden: nn::Linear,
    mu: nn::Linear,
    logvar: nn::Linear,
    decode_fc: nn::Linear,
    deconvs: [Conv; 3],
    /// SkewFit+pred's factor head.
    predict: Option<FactorHead>,
    pub latents: i64,
    pub likelihood: Likelihood,
}

impl Vae {
    /// A VAE with the Bernoulli decoder.
    pub fn new(path: nn::Path, latents: i64) -> Self {
        Self::with_likelihood(path, latents, Likelihood::Bernoulli)
    }

    pub fn with_likelihood(path: nn::Path, latents: i64, likelihood: Likelihood) -> Self {
        Self::with_head(path, latents, likelihood, None)
    }

    /// The network `config` describes, with its factor head when it has one.
    pub fn from_config(path: nn::Path, config: &VaeConfig) -> Self {
        Self::with_head(
            path,
            config.latents,
            config.likelihood,
            config.prediction.as_ref(),
        )
    }

    fn with_head(
        path: nn::Path,
        latents: i64,
        likelihood: Likelihood,
        prediction: Option<&FactorPrediction>,
    ) -> Self {
        Self {
            convs: [
                Conv::new(&path / "conv0", 3, 16, 5, 3, false),
                Conv::new(&path / "conv1", 16, 32, 3, 2, false),
                Conv::new(&path / "conv2", 32, 64, 3, 2, false),
            ],
            hidden: dense(&path / "hidden", 576, 576),
            mu: dense(&path / "mu", 576, latents),
            logvar: dense(&path / "logvar", 576, latents),
            decode_fc: dense(&path / "decode_fc", latents, 576),
            deconvs: [
                Conv::new(&path / "deconv0", 64, 32, 3, 2, true),
                Conv::new(&path / "deconv1", 32, 16, 3, 2, true),
                Conv::new(&path / "deconv2", 16, 3, 6, 3, true),
            ],
            predict: prediction.map(|p| FactorHead {
                linear: dense(&path / "predict", latents, p.factors.len() as i64),
                weight: p.weight,
            }),
            latents,
            likelihood,
        }
    }

    /// Mean and log-variance of q(z | x) for images in [0, 1], NCHW.
    pub fn encode(&self, x: &Tensor) -> (Tensor, Tensor) {
        let h = self.convs.iter().fold(x.shallow_clone(), |h, c| {
            h.conv2d(
                &c.weight,
                Some(&c.bias),
                [c.stride, c.stride],
                [0, 0],
                [1, 1],
                1,
            )
            .relu()
        });
        let h = h.flatten(1, -1).apply(&self.hidden);
        let mu = h.apply(&self.mu);
        let logvar = h.apply(&self.logvar).abs() + (1e-3f64).ln();
        (mu, logvar)
    }

    /// Reconstruction in [0, 1] of latents z: the decoder distribution's mean.
    pub fn decode(&self, z: &Tensor) -> Tensor {
        match self.likelihood {
            Likelihood::Bernoulli => self.decoder_output(z).sigmoid(),
            Likelihood::Gaussian => self.decoder_output(z).clamp(0.0, 1.0),
        }
    }

    /// The last layer's output before the distribution's link: Bernoulli logits, or the Gaussian
    /// mean before clamping.
    fn decoder_output(&self, z: &Tensor) -> Tensor {
        let h = z.apply(&self.decode_fc).relu().view([-1, 64, 3, 3]);
        let last = self.deconvs.len() - 1;
        let h = self.deconvs.iter().enumerate().fold(h, |h, (i, c)| {
            let out = h.conv_transpose2d(
                &c.weight,
                Some(&c.bias),
                [c.stride, c.stride],
                [0, 0],
                [0, 0],
                1,
                [1, 1],
            );
            if i == last {
                out
            } else {
                out.relu()
            }
        });
        h
    }

    /// The beta-VAE loss and its parts (reconstruction negative log-likelihood per image, KL).
    pub fn loss(&self, x: &Tensor, beta: f64) -> (Tensor, Tensor, Tensor) {
        let (total, reconstruction, kl, _) = self.loss_and_mean(x, beta);
        (total, reconstruction, kl)
    }

    /// [`Vae::loss`] and the encoder mean it computed, so the factor head can reuse it.
    fn loss_and_mean(&self, x: &Tensor, beta: f64) -> (Tensor, Tensor, Tensor, Tensor) {
        let (mu, logvar) = self.encode(x);
        let z = &mu + Tensor::randn_like(&mu) * (&logvar * 0.5).exp();
        let images = x.size()[0] as f64;
        let reconstruction = match self.likelihood {
            Likelihood::Bernoulli => {
                self.decoder_output(&z)
                    .binary_cross_entropy_with_logits::<Tensor>(x, None, None, tch::Reduction::Sum)
                    / images
            }
            Likelihood::Gaussian => self.decode(&z).mse_loss(x, tch::Reduction::Mean),
        };
        let kl = ((&logvar.exp() + mu.square() - 1.0 - &logvar) * 0.5)
            .sum_dim_intlist(1, false, Kind::Float)
            .mean(Kind::Float);
        (&reconstruction + &kl * beta, reconstruction, kl, mu)
    }

    /// The factor head's loss on images `x` against `targets` (N x K in [0, 1]): the mean squared
    /// error, and the term added to the beta-VAE loss, the error times the weight and, for the
    /// Bernoulli decoder, whose reconstruction is summed over pixels where the Gaussian one's is the
    /// mean, times the image length, so a weight of 1 puts one factor's error on a par with one
    /// pixel's for both. `None` for a VAE without the head.
    pub fn prediction_loss(&self, x: &Tensor, targets: &Tensor) -> Option<PredictionLoss> {
        self.predict.as_ref()?;
        self.prediction_loss_of_mean(&self.encode(x).0, targets)
    }

    /// [`Vae::prediction_loss`] from the encoder mean `mu` of the images.
    fn prediction_loss_of_mean(&self, mu: &Tensor, targets: &Tensor) -> Option<PredictionLoss> {
        let head = self.predict.as_ref()?;
        let mse = mu
            .apply(&head.linear)
            .sigmoid()
            .mse_loss(targets, tch::Reduction::Mean);
        let scale = match self.likelihood {
            Likelihood::Bernoulli => IMAGE_BYTES as f64,
            Likelihood::Gaussian => 1.0,
        };
        Some(PredictionLoss {
            term: &mse * (head.weight * scale),
            mse,
        })
    }

    /// The factor head's predictions in [0, 1] for images `x` (N x K); `None` without the head.
    pub fn predict_factors(&self, x: &Tensor) -> Option<Tensor> {
        let head = self.predict.as_ref()?;
        Some(tch::no_grad(|| {
            self.encode(x).0.apply(&head.linear).sigmoid()
        }))
    }

    /// rlkit's importance-sampled estimate of log p(x) per image (`compute_p_x_np_to_np` with
    /// `importance_sampling`): for `samples` draws z_k ~ q(z | x), the mean over k of
    /// log p(z_k) - log q(z_k | x) + log p(x | z_k), with p(z) = N(0, I). It is the mean of the
    /// log-weights (a `samples`-draw ELBO), not the log of their mean, as rlkit computes it; and the
    /// Gaussian decoder's log-density takes its unit "log-variance" output as rlkit does, so its
    /// variance is e, not 1 (the scale differs from the training loss; Skew-Fit's weights only need
    /// the estimate's order). Draws come from torch's generator.
    pub fn log_density(&self, x: &Tensor, samples: i64) -> Tensor {
        self.log_density_as(x, samples, self.likelihood)
    }

    /// [`Vae::log_density`] with p(x | z) taken as `likelihood` around the decoder's mean, whatever
    /// the decoder trained with: rlkit's weights use the Gaussian of variance e.
    pub fn log_density_as(&self, x: &Tensor, samples: i64, likelihood: Likelihood) -> Tensor {
        tch::no_grad(|| {
            let n = x.size()[0];
            let (mu, logvar) = self.encode(x);
            let std = (&logvar * 0.5).exp();
            let flat = x.reshape([n, -1]);
            let mut total = Tensor::zeros([n], (Kind::Float, x.device()));
            for _ in 0..samples.max(1) {
                let eps = Tensor::randn_like(&mu);
                let z = &mu + &eps * &std;
                let decoded = self.decode(&z).reshape([n, -1]);
                total += log_weight(likelihood, &flat, &mu, &logvar, &eps, &decoded);
            }
            total / samples.max(1) as f64
        })
    }
}

/// log p(z) - log q(z | x) + log p(x | z) per row, for z = mu + eps * exp(logvar / 2) and the
/// decoder's mean `decoded` at z (rows of flattened images, like `x`).
fn log_weight(
    likelihood: Likelihood,
    x: &Tensor,
    mu: &Tensor,
    logvar: &Tensor,
    eps: &Tensor,
    decoded: &Tensor,
) -> Tensor {
    let half_log_tau = 0.5 * std::f64::consts::TAU.ln();
    let rows = |t: Tensor| t.sum_dim_intlist(1, false, Kind::Float);
    let z = mu + eps * (logvar * 0.5).exp();
    let log_p_z = rows(z.square() * -0.5 - half_log_tau);
    // (z - mu) / std is eps by construction.
    let log_q_z = rows(eps.square() * -0.5 - (logvar * 0.5) - half_log_tau);
    let log_d = match likelihood {
        Likelihood::Bernoulli => {
            let p_x: Tensor = x * decoded + (1.0 - x) * (1.0 - decoded) + 1e-8;
            rows(p_x.log())
        }
        // log N(x; mean, e) per pixel: -(x - mean)^2 / (2e) - 1/2 - log(2 pi) / 2.
        Likelihood::Gaussian => {
            rows((x - decoded).square() * (-0.5 / std::f64::consts::E) - 0.5 - half_log_tau)
        }
    };
    log_p_z - log_q_z + log_d
}

/// `model.json` of a VAE output folder.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct VaeInfo {
    /// "vae".
    pub kind: String,
    pub latents: usize,
    pub config: VaeConfig,
}

/// One epoch's record (a line of losses.jsonl).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct EpochRecord {
    pub epoch: u64,
    pub train_loss: f64,
    pub train_reconstruction: f64,
    pub train_kl: f64,
    /// The factor head's mean squared error (targets in [0, 1]); only for a VAE with one.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub train_prediction: Option<f64>,
    pub test_loss: f64,
    pub seconds: f64,
}

#[derive(Debug, thiserror::Error)]
pub enum VaeError {
    #[error("{0}")]
    Data(String),
    #[error("loss became non-finite in epoch {epoch}")]
    NonFinite { epoch: u64 },
    #[error("{path}: {source}")]
    Io {
        path: PathBuf,
        source: std::io::Error,
    },
    #[error("{path}: {source}")]
    Torch {
        path: PathBuf,
        source: tch::TchError,
    },
    #[error(transparent)]
    TensorBoard(#[from] wsc_tensorboard::TensorBoardError),
}

/// Trains on `images` (M x 48 x 48 x 3 uint8) on `device` and writes `vae.safetensors`, `model.json`
/// and `losses.jsonl` into `out`. Returns the trained network, on the CPU (for reconstructions), and
/// the epoch records. A VAE with a factor head (`config.prediction`) takes `targets`, M x K in
/// [0, 1] beside the images, trains the head on the same batches and writes them with the images to
/// [`PREDICTION_FILE`] for phase 2.
pub fn train(
    config: &VaeConfig,
    images: &[u8],
    targets: Option<&[f32]>,
    device: Device,
    out: &Path,
    mut on_epoch: impl FnMut(&EpochRecord),
) -> Result<(nn::VarStore, Vae, Vec<EpochRecord>), VaeError> {
    let m = images.len() / IMAGE_BYTES;
    let k = config.prediction.as_ref().map_or(0, |p| p.factors.len());
    match (k, targets) {
        (0, None) => {}
        (k, Some(t)) if k > 0 && t.len() == m * k => {}
        (k, t) => {
            return Err(VaeError::Data(format!(
                "a VAE predicting {k} factors of {m} images needs {} targets; got {}",
                m * k,
                t.map_or(0, <[f32]>::len)
            )))
        }
    }
    if m < 2
        || config.batch < 1
        || config.epochs == 0
        || !(0.0..1.0).contains(&config.test_fraction)
    {
        return Err(VaeError::Data(format!(
            "need at least 2 images, a batch of at least 1, one epoch and a test fraction in [0, 1); got {m} images, batch {}, {} epochs, test fraction {}",
            config.batch, config.epochs, config.test_fraction
        )));
    }
    fs::create_dir_all(out).map_err(|source| VaeError::Io {
        path: out.to_path_buf(),
        source,
    })?;
    tch::manual_seed(config.seed as i64);
    let mut vs = nn::VarStore::new(device);
    let vae = Vae::from_config(vs.root(), config);
    let mut adam = Adam::new(&vs, config.lr, 0.9, 0.999);
    let all = images_to_tensor(images, device);
    let all_targets = targets.map(|t| {
        Tensor::from_slice(t)
            .view([m as i64, k as i64])
            .to_device(device)
    });
    let rows = |picks: &[i64]| Tensor::from_slice(picks).to_device(device);
    let mut order: Vec<i64> = (0..m as i64).collect();
    let mut rng = ChaCha8Rng::seed_from_u64(config.seed);
    order.shuffle(&mut rng);
    let test_count = ((m as f64 * config.test_fraction) as usize).min(m - 1);
    let test = all.index_select(0, &rows(&order[..test_count]));
    let train_idx = order[test_count..].to_vec();
    let mut records = Vec::new();
    let log_path = out.join("losses.jsonl");
    let mut log = String::new();
    // Training always starts afresh here, so the previous run's curves go, as losses.jsonl does.
    let tensorboard_dir = out.join("tensorboard");
    let _ = fs::remove_dir_all(&tensorboard_dir);
    let mut tensorboard = wsc_tensorboard::EventWriter::create(&tensorboard_dir)?;
    for epoch in 1..=config.epochs {
        let start = Instant::now();
        let (mut total, mut recon, mut kl, mut predicted, mut batches) = (0.0, 0.0, 0.0, 0.0, 0.0);
        for _ in 0..config.batches_per_epoch {
            let picks: Vec<i64> = (0..config.batch)
                .map(|_| train_idx[rng.gen_range(0..train_idx.len())])
                .collect();
            let picks = rows(&picks);
            let x = all.index_select(0, &picks);
            // One encoder pass serves the beta-VAE loss and the factor head.
            let (mut loss, r, kl_part, mu) = vae.loss_and_mean(&x, config.beta);
            if let Some(targets) = &all_targets {
                if let Some(p) = vae.prediction_loss_of_mean(&mu, &targets.index_select(0, &picks))
                {
                    loss = &loss + p.term;
                    predicted += p.mse.double_value(&[]);
                }
            }
            adam.backward_step(&loss);
            total += loss.double_value(&[]);
            recon += r.double_value(&[]);
            kl += kl_part.double_value(&[]);
            batches += 1.0;
        }
        let test_loss = if test_count > 0 {
            tch::no_grad(|| vae.loss(&test, config.beta).0.double_value(&[]))
        } else {
            f64::NAN
        };
        let record = EpochRecord {
            epoch,
            train_loss: total / batches,
            train_reconstruction: recon / batches,
            train_kl: kl / batches,
            train_prediction: all_targets.as_ref().map(|_| predicted / batches),
            test_loss,
            seconds: start.elapsed().as_secs_f64(),
        };
        if !record.train_loss.is_finite() {
            return Err(VaeError::NonFinite { epoch });
        }
        tensorboard.add_scalars(
            epoch as i64,
            wsc_tensorboard::unix_time_now(),
            &[
                ("loss/train", record.train_loss),
                ("loss/train_reconstruction", record.train_reconstruction),
                ("loss/train_kl", record.train_kl),
                ("loss/test", record.test_loss),
                ("speed/epoch_seconds", record.seconds),
            ],
        )?;
        tensorboard.flush()?;
        log.push_str(&serde_json::to_string(&record).unwrap_or_default());
        log.push('\n');
        on_epoch(&record);
        records.push(record);
    }
    fs::write(&log_path, log).map_err(|source| VaeError::Io {
        path: log_path.clone(),
        source,
    })?;
    if let Some(targets) = targets {
        write_labelled(
            out,
            &LabelledImages {
                images: images.to_vec(),
                targets: targets.to_vec(),
            },
            k,
        )?;
    }
    let weights = out.join("vae.safetensors");
    vs.save(&weights).map_err(|source| VaeError::Torch {
        path: weights.clone(),
        source,
    })?;
    let info = VaeInfo {
        kind: "vae".into(),
        latents: config.latents as usize,
        config: config.clone(),
    };
    let info_path = out.join("model.json");
    fs::write(
        &info_path,
        serde_json::to_string_pretty(&info).unwrap_or_default(),
    )
    .map_err(|source| VaeError::Io {
        path: info_path.clone(),
        source,
    })?;
    vs.set_device(Device::Cpu);
    Ok((vs, vae, records))
}

/// What a trained VAE's output folder says it is (`model.json`).
pub fn read_info(dir: &Path) -> Result<VaeInfo, VaeError> {
    let info_path = dir.join("model.json");
    let text = fs::read_to_string(&info_path).map_err(|source| VaeError::Io {
        path: info_path.clone(),
        source,
    })?;
    serde_json::from_str(&text).map_err(|e| {
        VaeError::Data(format!(
            "{}: not a VAE model description ({e})",
            info_path.display()
        ))
    })
}

/// Loads a trained VAE from its output folder.
pub fn load(dir: &Path) -> Result<(VaeInfo, nn::VarStore, Vae), VaeError> {
    let info = read_info(dir)?;
    let mut vs = nn::VarStore::new(Device::Cpu);
    let vae = Vae::from_config(vs.root(), &info.config);
    let weights = dir.join("vae.safetensors");
    vs.load(&weights).map_err(|source| VaeError::Torch {
        path: weights.clone(),
        source,
    })?;
    Ok((info, vs, vae))
}

/// Writes the factor head's images and targets (`k` per image) to `dir`'s [`PREDICTION_FILE`].
pub fn write_labelled(dir: &Path, labelled: &LabelledImages, k: usize) -> Result<(), VaeError> {
    let n = labelled.len() as i64;
    let path = dir.join(PREDICTION_FILE);
    let tensors = [
        (
            "images",
            Tensor::from_slice(&labelled.images).view([n, 48, 48, 3]),
        ),
        (
            "targets",
            Tensor::from_slice(&labelled.targets).view([n, k as i64]),
        ),
    ];
    Tensor::write_safetensors(&tensors, &path).map_err(|source| VaeError::Torch { path, source })
}

/// What [`write_labelled`] wrote into `dir`, checked against `k` targets per image.
pub fn read_labelled(dir: &Path, k: usize) -> Result<LabelledImages, VaeError> {
    let path = dir.join(PREDICTION_FILE);
    let torch = |source| VaeError::Torch {
        path: path.clone(),
        source,
    };
    let named: std::collections::HashMap<String, Tensor> = Tensor::read_safetensors(&path)
        .map_err(torch)?
        .into_iter()
        .collect();
    let get = |name: &str| {
        named
            .get(name)
            .ok_or_else(|| VaeError::Data(format!("{}: no tensor {name:?}", path.display())))
    };
    let (images, targets) = (get("images")?, get("targets")?);
    let n = images.size().first().copied().unwrap_or(0);
    if images.size() != [n, 48, 48, 3]
        || images.kind() != Kind::Uint8
        || targets.size() != [n, k as i64]
        || targets.kind() != Kind::Float
    {
        return Err(VaeError::Data(format!(
            "{}: images {:?} {:?} and targets {:?} {:?}; expected N x 48 x 48 x 3 bytes and N x {k} floats",
            path.display(),
            images.size(),
            images.kind(),
            targets.size(),
            targets.kind()
        )));
    }
    let labelled = LabelledImages {
        images: Vec::<u8>::try_from(images.flatten(0, -1)).map_err(torch)?,
        targets: Vec::<f32>::try_from(targets.flatten(0, -1)).map_err(torch)?,
    };
    if labelled.is_empty() {
        return Err(VaeError::Data(format!("{}: no images", path.display())));
    }
    Ok(labelled)
}

/// Factor values normalised per factor to [0, 1] by their range over the rows: `factors` is N x K
/// raw values, `chosen` the columns kept, in order. Returns the N x |chosen| targets and each
/// chosen factor's [min, max]; a factor that never varies maps to 0.
pub fn normalised_targets(
    factors: &[f32],
    k: usize,
    chosen: &[usize],
) -> (Vec<f32>, Vec<[f32; 2]>) {
    let ranges: Vec<[f32; 2]> = chosen
        .iter()
        .map(|&j| {
            factors
                .iter()
                .skip(j)
                .step_by(k)
                .fold([f32::INFINITY, f32::NEG_INFINITY], |[lo, hi], &v| {
                    [lo.min(v), hi.max(v)]
                })
        })
        .collect();
    let targets = factors
        .chunks_exact(k)
        .flat_map(|row| {
            chosen
                .iter()
                .zip(&ranges)
                .map(|(&j, &range)| normalise(row[j], range))
        })
        .collect();
    (targets, ranges)
}

/// A factor value as the head's target: (value - min) / (max - min) over the training images' range,
/// 0 where the factor never varied there. Values outside the range (unseen images) fall outside [0, 1].
pub fn normalise(value: f32, [lo, hi]: [f32; 2]) -> f32 {
    if hi > lo {
        (value - lo) / (hi - lo)
    } else {
        0.0
    }
}

/// Encoder means, in batches.
pub fn encode_means(vae: &Vae, images: &Tensor) -> Tensor {
    crate::compute::in_batches(images, |x| vae.encode(x).0)
}

/// Reconstructions (through the mean, no sampling), for pictures.
pub fn reconstruct(vae: &Vae, images: &Tensor) -> Tensor {
    tch::no_grad(|| vae.decode(&vae.encode(images).0))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn shapes_follow_the_reference() {
        tch::manual_seed(0);
        let vs = nn::VarStore::new(Device::Cpu);
        let vae = Vae::new(vs.root(), 16);
        let x = Tensor::rand([3, 3, 48, 48], (Kind::Float, Device::Cpu));
        let (mu, logvar) = vae.encode(&x);
        assert_eq!(mu.size(), [3, 16]);
        assert!(logvar.min().double_value(&[]) >= (1e-3f64).ln() - 1e-6);
        let y = vae.decode(&mu);
        assert_eq!(y.size(), [3, 3, 48, 48]);
    }

    /// The log-weight against the same sums written out in f64, one number at a time.
    #[test]
    fn the_log_weight_is_the_densities_of_rlkits_estimate() {
        let (n, l, d) = (3usize, 4usize, 5usize);
        let values = |len: usize, scale: f64, shift: f64| -> Vec<f64> {
            (0..len)
                .map(|i| (i as f64 * 0.7385).sin() * scale + shift)
                .collect()
        };
        let (mu, logvar, eps) = (
            values(n * l, 1.5, 0.1),
            values(n * l, 1.0, -0.5),
            values(n * l, 1.2, 0.0),
        );
        let x: Vec<f64> = values(n * d, 0.45, 0.5);
        let decoded: Vec<f64> = values(n * d, 0.4, 0.5)
            .iter()
            .map(|v| v * 0.9 + 0.03)
            .collect();
        let t = |v: &[f64], cols: usize| {
            Tensor::from_slice(v)
                .to_kind(Kind::Float)
                .view([n as i64, cols as i64])
        };
        let ln_2pi = std::f64::consts::TAU.ln();
        for likelihood in [Likelihood::Bernoulli, Likelihood::Gaussian] {
            let got = log_weight(
                likelihood,
                &t(&x, d),
                &t(&mu, l),
                &t(&logvar, l),
                &t(&eps, l),
                &t(&decoded, d),
            );
            for row in 0..n {
                let mut expected = 0.0;
                for j in row * l..(row + 1) * l {
                    let std = (logvar[j] / 2.0).exp();
                    let z = mu[j] + eps[j] * std;
                    let log_p = -z * z / 2.0 - ln_2pi / 2.0;
                    let log_q = -((z - mu[j]) / std).powi(2) / 2.0 - std.ln() - ln_2pi / 2.0;
                    expected += log_p - log_q;
                }
                for j in row * d..(row + 1) * d {
                    expected += match likelihood {
                        Likelihood::Bernoulli => {
                            (x[j] * decoded[j] + (1.0 - x[j]) * (1.0 - decoded[j]) + 1e-8).ln()
                        }
                        Likelihood::Gaussian => {
                            let var = std::f64::consts::E;
                            -(x[j] - decoded[j]).powi(2) / (2.0 * var)
                                - var.ln() / 2.0
                                - ln_2pi / 2.0
                        }
                    };
                }
                let value = got.double_value(&[row as i64]);
                assert!(
                    (value - expected).abs() < 1e-4 * (1.0 + expected.abs()),
                    "{likelihood:?} row {row}: {value} against {expected}"
                );
            }
        }
    }

    #[test]
    fn log_density_gives_one_finite_number_per_image_for_both_decoders() {
        for likelihood in [Likelihood::Bernoulli, Likelihood::Gaussian] {
            tch::manual_seed(3);
            let vs = nn::VarStore::new(Device::Cpu);
            let vae = Vae::with_likelihood(vs.root(), 4, likelihood);
            let x = Tensor::rand([5, 3, 48, 48], (Kind::Float, Device::Cpu));
            let a = vae.log_density(&x, 10);
            assert_eq!(a.size(), [5]);
            assert!(bool::try_from(a.isfinite().all()).unwrap());
            let y = vae.decode(&vae.encode(&x).0);
            assert!(y.min().double_value(&[]) >= 0.0 && y.max().double_value(&[]) <= 1.0);
        }
    }

    /// The squares of `training_lowers_the_loss_on_structured_images`, and their row and column.
    fn squares(count: usize) -> (Vec<u8>, Vec<f32>) {
        let (mut images, mut factors) = (Vec::new(), Vec::new());
        for i in 0..count {
            let (row, col) = (i % 4, (i / 4) % 4);
            for p in 0..48 * 48 {
                let on = p / 48 / 12 == row && p % 48 / 12 == col;
                images.extend(if on { [230u8, 230, 230] } else { [20, 20, 20] });
            }
            factors.extend([row as f32 * 0.1, 7.0, col as f32 * 2.0 - 1.0]);
        }
        (images, factors)
    }

    #[test]
    fn targets_are_each_chosen_factor_scaled_by_its_range() {
        let (_, factors) = squares(16);
        let (targets, ranges) = normalised_targets(&factors, 3, &[2, 0, 1]);
        assert_eq!(ranges, vec![[-1.0, 5.0], [0.0, 0.3], [7.0, 7.0]]);
        for (i, row) in targets.chunks_exact(3).enumerate() {
            let (r, c) = ((i % 4) as f32, ((i / 4) % 4) as f32);
            assert!((row[0] - c / 3.0).abs() < 1e-6 && (row[1] - r / 3.0).abs() < 1e-6);
            assert_eq!(row[2], 0.0, "a constant factor maps to 0");
        }
    }

    /// The added term against the sum written out one number at a time: weight x 6912 (Bernoulli) or
    /// weight (Gaussian) x the mean over images and factors of (sigmoid(w . mu + b) - t)^2.
    #[test]
    fn the_prediction_term_is_the_weighted_mean_squared_error_of_the_head() {
        for (likelihood, scale) in [(Likelihood::Bernoulli, 6912.0), (Likelihood::Gaussian, 1.0)] {
            tch::manual_seed(5);
            let vs = nn::VarStore::new(Device::Cpu);
            let config = VaeConfig {
                latents: 3,
                likelihood,
                prediction: Some(FactorPrediction {
                    factors: vec!["a".into(), "b".into()],
                    ranges: vec![[0.0, 1.0]; 2],
                    weight: 0.5,
                }),
                ..Default::default()
            };
            let vae = Vae::from_config(vs.root(), &config);
            let x = Tensor::rand([4, 3, 48, 48], (Kind::Float, Device::Cpu));
            let t = [0.1f32, 0.9, 0.5, 0.0, 1.0, 0.3, 0.7, 0.2];
            let targets = Tensor::from_slice(&t).view([4, 2]);
            let loss = vae.prediction_loss(&x, &targets).unwrap();
            let mu = Vec::<f32>::try_from(vae.encode(&x).0.flatten(0, -1)).unwrap();
            let vars = vs.variables();
            let w = Vec::<f32>::try_from(vars["predict.weight"].flatten(0, -1)).unwrap();
            let b = Vec::<f32>::try_from(&vars["predict.bias"]).unwrap();
            let mut sum = 0.0f64;
            for n in 0..4 {
                for k in 0..2 {
                    let a: f64 = (0..3)
                        .map(|j| f64::from(w[k * 3 + j]) * f64::from(mu[n * 3 + j]))
                        .sum::<f64>()
                        + f64::from(b[k]);
                    let p = 1.0 / (1.0 + (-a).exp());
                    sum += (p - f64::from(t[n * 2 + k])).powi(2);
                }
            }
            let mse = sum / 8.0;
            assert!(
                (loss.mse.double_value(&[]) - mse).abs() < 1e-6,
                "{likelihood:?}"
            );
            let term = loss.term.double_value(&[]);
            assert!(
                (term - 0.5 * scale * mse).abs() < 1e-4 * (1.0 + term),
                "{likelihood:?}: {term} against {}",
                0.5 * scale * mse
            );
        }
        let vs = nn::VarStore::new(Device::Cpu);
        let plain = Vae::new(vs.root(), 3);
        let x = Tensor::rand([2, 3, 48, 48], (Kind::Float, Device::Cpu));
        assert!(plain
            .prediction_loss(&x, &Tensor::zeros([2, 2], (Kind::Float, Device::Cpu)))
            .is_none());
    }

    #[test]
    fn a_factor_head_learns_the_factors_and_its_folder_keeps_them() {
        let dir = tempfile::tempdir().unwrap();
        let (images, factors) = squares(32);
        let (targets, ranges) = normalised_targets(&factors, 3, &[0, 2]);
        let config = VaeConfig {
            latents: 8,
            beta: 0.1,
            batch: 16,
            epochs: 15,
            prediction: Some(FactorPrediction {
                factors: vec!["row".into(), "col".into()],
                ranges,
                weight: 1.0,
            }),
            ..Default::default()
        };
        let (_, _, records) = train(
            &config,
            &images,
            Some(&targets),
            Device::Cpu,
            dir.path(),
            |_| {},
        )
        .unwrap();
        let (first, last) = (
            records[0].train_prediction.unwrap(),
            records.last().unwrap().train_prediction.unwrap(),
        );
        assert!(
            last < 0.02 && last < 0.3 * first,
            "prediction MSE {first} -> {last}"
        );
        let (info, _, vae) = load(dir.path()).unwrap();
        assert_eq!(info.config.prediction, config.prediction);
        let predicted = vae
            .predict_factors(&images_to_tensor(&images, Device::Cpu))
            .unwrap();
        let predicted = Vec::<f32>::try_from(predicted.flatten(0, -1)).unwrap();
        let error = predicted
            .iter()
            .zip(&targets)
            .map(|(p, t)| (p - t).powi(2))
            .sum::<f32>()
            / targets.len() as f32;
        assert!(error < 0.03, "the loaded head's MSE {error}");
        let labelled = read_labelled(dir.path(), 2).unwrap();
        assert_eq!(
            (labelled.images, labelled.targets),
            (images.clone(), targets.clone())
        );
        assert!(read_labelled(dir.path(), 3)
            .unwrap_err()
            .to_string()
            .contains("N x 3"));
        let err = train(&config, &images, None, Device::Cpu, dir.path(), |_| {}).unwrap_err();
        assert!(err.to_string().contains("needs 64 targets; got 0"), "{err}");
    }

    #[test]
    fn training_lowers_the_loss_on_structured_images() {
        let dir = tempfile::tempdir().unwrap();
        // Images that differ by the position of a bright square: a VAE can learn them quickly.
        let mut images = Vec::new();
        for i in 0..32usize {
            for p in 0..48 * 48 {
                let (r, c) = (p / 48, p % 48);
                let on = r / 12 == i % 4 && c / 12 == (i / 4) % 4;
                images.extend(if on { [230u8, 230, 230] } else { [20, 20, 20] });
            }
        }
        let config = VaeConfig {
            latents: 8,
            beta: 0.1,
            batch: 16,
            epochs: 15,
            ..Default::default()
        };
        let (_, _, records) =
            train(&config, &images, None, Device::Cpu, dir.path(), |_| {}).unwrap();
        let (first, last) = (records[0].train_loss, records.last().unwrap().train_loss);
        assert!(last < 0.7 * first, "loss {first} -> {last}");
        let (info, _, vae) = load(dir.path()).unwrap();
        assert_eq!(info.latents, 8);
        assert_eq!(
            encode_means(&vae, &images_to_tensor(&images, Device::Cpu)).size(),
            [32, 8]
        );
    }
}
