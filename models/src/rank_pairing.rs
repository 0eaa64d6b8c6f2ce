//! The rank-pairing disentanglement model of Shu et al. (2020) as WSC uses it (reference section 3):
//! a generator G(z), a discriminator over image pairs with their rank labels, and an encoder trained only
//! on generated images. After training only the encoder is kept: its mean e(s) is the representation.
//!
//! Label convention (DESIGN section 6): `y_k = 1[f_k(s1) < f_k(s2)]`; fake pairs get `1[z1_k < z2_k]`, so
//! latent k grows with factor k.

use tch::{nn, Device, Kind, Reduction, Tensor};

use crate::adam::Adam;
use crate::compute::{channels_last, Precision};
use crate::init::glorot_uniform;
use crate::spectral_norm::{SnConv, SnLinear};

/// Leaky ReLU slope of all three networks.
const LEAK: f64 = 0.2;

/// Encoder (width 1): four SN convs (32, 32, 64, 64), SN dense 128, SN dense 2K -> mean and std.
#[derive(Debug)]
pub struct Encoder {
    convs: Vec<SnConv>,
    hidden: SnLinear,
    out: SnLinear,
    latents: i64,
    precision: Precision,
}

/// Four convolutions, 48 -> 24 -> 12 -> 6 -> 3; the last (on 6x6 images) forms its weight gradient
/// as a convolution over the batch (see [`SnConv::with_weight_gradient_by_convolution`]).
fn conv_stack(path: &nn::Path, channels: [i64; 4]) -> Vec<SnConv> {
    let mut inputs = 3;
    channels
        .iter()
        .enumerate()
        .map(|(i, &c)| {
            let conv = SnConv::new(path / format!("conv{i}"), inputs, c);
            inputs = c;
            if i == channels.len() - 1 {
                conv.with_weight_gradient_by_convolution()
            } else {
                conv
            }
        })
        .collect()
}

/// The conv stack with its leaky ReLUs, flattened. In bf16 the activations between the convolutions
/// stay bf16 (as CPU autocast keeps them): casting every conv output to fp32 and back cost two passes
/// over each activation and its gradient, and the leaky ReLUs ran on twice the bytes.
fn run_convs(convs: &[SnConv], x: &Tensor, train: bool, precision: Precision) -> Tensor {
    convs
        .iter()
        .fold(precision.cast(&channels_last(x)), |h, c| {
            c.forward_leaky(&h, train, precision, LEAK)
        })
        .flatten(1, -1)
}

pub(crate) trait LeakyRelu {
    fn leaky_relu_with_slope(&self, slope: f64) -> Tensor;
}

impl LeakyRelu for Tensor {
    /// tch exposes the native leaky ReLU only at slope 0.01, but its backward kernel with the input as
    /// the incoming gradient, `x * (x > 0 ? 1 : s)`, is the leaky ReLU of slope s exactly, and autograd
    /// differentiates it as the same kernel again. The mask argument is detached: autograd would
    /// otherwise add a zero gradient for it (a fill and an add over every activation). Measured in PyTorch on
    /// a channels-last 128 x 64 x 24 x 24 activation, forward + backward: 6.1 ms, against 4.4 ms for the
    /// native kernel at slope 0.2, 11.5 ms for the native 0.01 kernel followed by a `lerp`, and 16 to
    /// 20 ms for PReLU at a fixed slope (whose backward is a scalar loop that also forms the slope's
    /// gradient).
    fn leaky_relu_with_slope(&self, slope: f64) -> Tensor {
        // tch puts the kernel's `self` (the mask input) first and `grad_output` second.
        self.detach().leaky_relu_backward(self, slope, false)
    }
}

impl Encoder {
    pub fn new(path: nn::Path, latents: i64, precision: Precision) -> Self {
        let convs = conv_stack(&path, [32, 32, 64, 64]);
        Self {
            convs,
            hidden: SnLinear::new(&path / "fc", 64 * 3 * 3, 128, true),
            out: SnLinear::new(&path / "out", 128, 2 * latents, true),
            latents,
            precision,
        }
    }

    /// Mean and standard deviation (softplus + 1e-8) of q(z | x) for images in [0, 1], NCHW.
    pub fn forward(&self, x: &Tensor, train: bool) -> (Tensor, Tensor) {
        self.forward_in(x, train, self.precision)
    }

    /// [`Self::forward`] in the given arithmetic, whatever the encoder trains in.
    fn forward_in(&self, x: &Tensor, train: bool, p: Precision) -> (Tensor, Tensor) {
        let h = run_convs(&self.convs, x, train, p);
        let h = self
            .hidden
            .forward(&h, train, p)
            .leaky_relu_with_slope(LEAK);
        let out = self.out.forward(&h, train, p);
        let mean = out.narrow(1, 0, self.latents);
        let std = out.narrow(1, self.latents, self.latents).softplus() + 1e-8;
        (mean, std)
    }
}

/// Discriminator body (width 2): SN convs (64, 64, 128, 128), three SN dense 256, SN dense 1 + y_dim
/// without bias. Each image gets an unconditional score o and one score d_k per labelled factor.
#[derive(Debug)]
pub struct Discriminator {
    convs: Vec<SnConv>,
    hidden: Vec<SnLinear>,
    out: SnLinear,
    precision: Precision,
}

impl Discriminator {
    pub fn new(path: nn::Path, labelled: i64, precision: Precision) -> Self {
        let convs = conv_stack(&path, [64, 64, 128, 128]);
        let mut inputs = 128 * 3 * 3;
        let hidden = (0..3)
            .map(|i| {
                let layer = SnLinear::new(&path / format!("fc{i}"), inputs, 256, true);
                inputs = 256;
                layer
            })
            .collect();
        Self {
            convs,
            hidden,
            out: SnLinear::new(&path / "out", 256, 1 + labelled, false),
            precision,
        }
    }

    fn body(&self, x: &Tensor, train: bool) -> Tensor {
        let p = self.precision;
        let h = run_convs(&self.convs, x, train, p);
        let h = self.hidden.iter().fold(h, |h, l| {
            l.forward(&h, train, p).leaky_relu_with_slope(LEAK)
        });
        self.out.forward(&h, train, p)
    }

    /// logit = o(x1) + o(x2) + sum_k (2 y_k - 1)(d_k(x1) - d_k(x2)), y over the labelled factors.
    pub fn logit(&self, x1: &Tensor, x2: &Tensor, y: &Tensor, train: bool) -> Tensor {
        let n = x1.size()[0];
        // One pass over both images (the body has no batch statistics, so this equals two passes).
        let scores = self.body(&Tensor::cat(&[x1, x2], 0), train);
        let (s1, s2) = (scores.narrow(0, 0, n), scores.narrow(0, n, n));
        let labelled = scores.size()[1] - 1;
        let unconditional = s1.narrow(1, 0, 1) + s2.narrow(1, 0, 1);
        let sign = y * 2.0 - 1.0;
        let ranked = (sign * (s1.narrow(1, 1, labelled) - s2.narrow(1, 1, labelled)))
            .sum_dim_intlist(1, true, Kind::Float);
        (unconditional + ranked).squeeze_dim(1)
    }
}

/// Generator: dense 128, dense 3*3*64, reshape, transposed convs 32 (6x6), 16 (12x12), 3 (48x48), sigmoid.
/// BatchNorm follows each activation, where the reference places it.
#[derive(Debug)]
pub struct Generator {
    fc1: (Tensor, Tensor),
    bn1: nn::BatchNorm,
    fc2: (Tensor, Tensor),
    bn2: nn::BatchNorm,
    deconv1: (Tensor, Tensor),
    bn3: nn::BatchNorm,
    deconv2: (Tensor, Tensor),
    bn4: nn::BatchNorm,
    deconv3: (Tensor, Tensor),
    /// Where each weight of the sub-pixel form of `deconv3` comes from (see [`SubPixel`]).
    deconv3_subpixel: SubPixel,
    precision: Precision,
}

/// TF BatchNorm momentum 0.9 on the running average is libtorch momentum 0.1 on the update.
fn batch_norm_config() -> nn::BatchNormConfig {
    nn::BatchNormConfig {
        momentum: 0.1,
        eps: 1e-5,
        affine: true,
        ..Default::default()
    }
}

fn dense(path: &nn::Path, inputs: i64, outputs: i64) -> (Tensor, Tensor) {
    (
        glorot_uniform(path, "weight", &[outputs, inputs], inputs, outputs),
        path.zeros("bias", &[outputs]),
    )
}

/// Transposed-conv weights are (in, out, k, k) in libtorch.
fn deconv(path: &nn::Path, inputs: i64, outputs: i64, k: i64) -> (Tensor, Tensor) {
    let w = glorot_uniform(
        path,
        "weight",
        &[inputs, outputs, k, k],
        outputs * k * k,
        inputs * k * k,
    );
    (w, path.zeros("bias", &[outputs]))
}

impl Generator {
    pub fn new(path: nn::Path, latents: i64, precision: Precision) -> Self {
        Self {
            fc1: dense(&(&path / "fc1"), latents, 128),
            bn1: nn::batch_norm1d(&path / "bn1", 128, batch_norm_config()),
            fc2: dense(&(&path / "fc2"), 128, 3 * 3 * 64),
            bn2: nn::batch_norm1d(&path / "bn2", 3 * 3 * 64, batch_norm_config()),
            deconv1: deconv(&(&path / "deconv1"), 64, 32, 3),
            bn3: nn::batch_norm2d(&path / "bn3", 32, batch_norm_config()),
            deconv2: deconv(&(&path / "deconv2"), 32, 16, 3),
            bn4: nn::batch_norm2d(&path / "bn4", 16, batch_norm_config()),
            deconv3: deconv(&(&path / "deconv3"), 16, 3, 6),
            deconv3_subpixel: SubPixel::new(16, 3, 6, 4, 1, path.device()),
            precision,
        }
    }

    /// A transposed convolution (channels-last, in this generator's precision, result fp32). The bias is
    /// added in fp32 after the cast: oneDNN's bf16 transposed convolution computes the bias gradient with
    /// its scalar reference kernel (1% of a bf16 iteration in `perf`).
    fn deconv(
        &self,
        x: &Tensor,
        layer: &(Tensor, Tensor),
        stride: i64,
        output_padding: i64,
    ) -> Tensor {
        let p = self.precision;
        let weight = p.cast(&channels_last(&layer.0));
        let out = p.cast(x).conv_transpose2d(
            &weight,
            None::<Tensor>,
            [stride, stride],
            [1, 1],
            [output_padding, output_padding],
            1,
            [1, 1],
        );
        p.uncast(out) + layer.1.view([1, -1, 1, 1])
    }

    /// Images in [0, 1], N x 3 x 48 x 48 channels-last, fp32.
    pub fn forward(&self, z: &Tensor, train: bool) -> Tensor {
        let p = self.precision;
        let h = p
            .linear(z, &self.fc1.0, Some(&self.fc1.1))
            .relu()
            .apply_t(&self.bn1, train);
        let h = p
            .linear(&h, &self.fc2.0, Some(&self.fc2.1))
            .relu()
            .apply_t(&self.bn2, train);
        let h = channels_last(&h.view([-1, 64, 3, 3]));
        // Output sizes as TF "SAME" transposed convs: 3 -> 6 -> 12 (k3 s2), 12 -> 48 (k6 s4).
        let h = self
            .deconv(&h, &self.deconv1, 2, 1)
            .leaky_relu_with_slope(LEAK)
            .apply_t(&self.bn3, train);
        let h = self
            .deconv(&h, &self.deconv2, 2, 1)
            .leaky_relu_with_slope(LEAK)
            .apply_t(&self.bn4, train);
        let out = self
            .deconv3_subpixel
            .apply(&p.cast(&h), &p.cast(&self.deconv3.0));
        // The bias after the cast back, in fp32, as in the other transposed convolutions. Inside the
        // bf16 convolution (a98bbcb) the bias and its gradient were rounded to bf16, and Push n=1
        // missed the hand's targets on three seeds of four (results/representation.md).
        let out = p.uncast(out) + self.deconv3.1.view([1, -1, 1, 1]);
        // The sigmoid in fp32. Run in bf16, its saved output is too coarse near 0 and 1 for the
        // gradient s (1 - s) (0.998 rounds to 1 and passes no gradient), where the images'
        // backgrounds sit: a Push n=1 run with it reached 0.946 / 0.884 / 0.964 / 0.975 at 8,000
        // iterations, where five seeds without it all met the targets.
        out.sigmoid()
    }
}

/// A transposed convolution with a 3-tap sub-pixel form, computed as that form: a stride-1 3x3
/// convolution with `outputs * stride^2` channels, one per phase (the position of an output pixel
/// within its stride x stride block) and output channel, then a depth-to-space rearrangement. The
/// result is the transposed convolution's, the same products summed in another order.
///
/// Output pixel `y = stride * q + r` of a transposed convolution gets input pixel `q + t` through kernel
/// tap `r + padding - stride * t`; for the generator's last layer (k6 s4, padding 1, 12 -> 48) every tap
/// has t in {-1, 0, 1}, so each phase is a 3x3 convolution whose unused taps are zero. oneDNN runs the
/// transposed form, which has only 3 output channels, at a few GFLOP/s: this one took the layer's
/// forward + backward from 5.1 to 2.7 ms for 64 images in PyTorch on one thread (bench/RESULTS.md).
///
/// The phases are the outer channel index (channel `(ry * stride + rx) * outputs + o`), so that on
/// channels-last tensors the rearrangement moves whole pixels (`outputs` values). libtorch's
/// `pixel_shuffle` takes the phases inner (`o * stride^2 + phase`) and moves single values: 0.30 ms
/// for 64 bf16 images here, 20 times a copy.
#[derive(Debug)]
struct SubPixel {
    /// For each weight of the 3x3 convolution, its index in the flattened transposed-convolution
    /// weight, or that weight's length for a zero.
    index: Tensor,
    stride: i64,
}

impl SubPixel {
    /// Weights (inputs, outputs, kernel, kernel), as libtorch lays out transposed convolutions.
    fn new(
        inputs: i64,
        outputs: i64,
        kernel: i64,
        stride: i64,
        padding: i64,
        device: Device,
    ) -> Self {
        let zero = inputs * outputs * kernel * kernel;
        let tap = |phase: i64, t: i64| {
            let k = phase + padding - stride * t;
            (0..kernel).contains(&k).then_some(k)
        };
        let mut index = Vec::with_capacity((outputs * stride * stride * inputs * 9) as usize);
        for ry in 0..stride {
            for rx in 0..stride {
                for o in 0..outputs {
                    for c in 0..inputs {
                        for ty in -1..=1 {
                            for tx in -1..=1 {
                                index.push(match (tap(ry, ty), tap(rx, tx)) {
                                    (Some(ky), Some(kx)) => {
                                        ((c * outputs + o) * kernel + ky) * kernel + kx
                                    }
                                    _ => zero,
                                });
                            }
                        }
                    }
                }
            }
        }
        assert_eq!(
            index.iter().filter(|&&i| i != zero).count() as i64,
            zero,
            "every kernel tap has t in -1..=1"
        );
        Self {
            index: Tensor::from_slice(&index)
                .view([outputs * stride * stride, inputs, 3, 3])
                .to_device(device),
            stride,
        }
    }

    /// The transposed convolution of `x` (channels-last) with `weight`, without bias; channels-last.
    fn apply(&self, x: &Tensor, weight: &Tensor) -> Tensor {
        let padded = Tensor::cat(
            &[
                weight.reshape([-1]),
                weight.new_zeros([1], (weight.kind(), weight.device())),
            ],
            0,
        );
        let phases = channels_last(&padded.take(&self.index));
        let out = x.conv2d(&phases, None::<Tensor>, [1, 1], [1, 1], [1, 1], 1);
        depth_to_space(&out, self.stride)
    }
}

/// (N, s * s * C, H, W) -> (N, C, s * H, s * W), channel `(ry * s + rx) * C + c` of pixel (y, x) going
/// to pixel (s * y + ry, s * x + rx); channels-last in and out, where it is one copy of blocks of C
/// values.
fn depth_to_space(x: &Tensor, s: i64) -> Tensor {
    let [n, channels, h, w] = x.size()[..] else {
        panic!("depth_to_space takes NCHW, got {:?}", x.size());
    };
    let c = channels / (s * s);
    x.permute([0, 2, 3, 1])
        .reshape([n, h, w, s, s, c])
        .permute([0, 1, 3, 2, 4, 5])
        .contiguous()
        .view([n, h * s, w * s, c])
        .permute([0, 3, 1, 2])
}

/// Training settings (reference section 3.4 unless noted).
#[derive(Debug, Clone, PartialEq)]
pub struct RankPairingConfig {
    pub batch: i64,
    /// Arithmetic of convolutions and dense layers (see [`crate::compute`]).
    pub precision: Precision,
    /// Adam learning rate of the generator and the encoder (the reference's `gen_lr`, `enc_lr`).
    pub lr: f64,
    /// Adam learning rate of the discriminator (the reference's `dis_lr`: 1e-3 in every simulation
    /// config but PickupLightsColors, which uses 1e-4).
    pub discriminator_lr: f64,
    pub beta1: f64,
    pub beta2: f64,
}

impl Default for RankPairingConfig {
    fn default() -> Self {
        Self {
            batch: 64,
            precision: Precision::F32,
            lr: 1e-3,
            discriminator_lr: 1e-3,
            beta1: 0.5,
            beta2: 0.999,
        }
    }
}

/// Losses of one iteration.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Losses {
    pub discriminator: f64,
    pub encoder: f64,
    pub generator: f64,
}

impl Losses {
    pub fn all_finite(&self) -> bool {
        self.discriminator.is_finite() && self.encoder.is_finite() && self.generator.is_finite()
    }
}

/// The three networks, each in its own VarStore with its own optimiser.
pub struct RankPairing {
    pub latents: i64,
    /// Indices of the labelled factors, as a tensor for `index_select`.
    labelled: Tensor,
    pub generator_vs: nn::VarStore,
    pub discriminator_vs: nn::VarStore,
    pub encoder_vs: nn::VarStore,
    pub generator: Generator,
    pub discriminator: Discriminator,
    pub encoder: Encoder,
    pub generator_opt: Adam,
    pub discriminator_opt: Adam,
    pub encoder_opt: Adam,
    config: RankPairingConfig,
}

impl std::fmt::Debug for RankPairing {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("RankPairing")
            .field("latents", &self.latents)
            .field("config", &self.config)
            .finish_non_exhaustive()
    }
}

impl RankPairing {
    /// z has one dimension per factor (K); the discriminator ranks the labelled ones.
    pub fn new(
        factors: usize,
        labelled: &[usize],
        config: RankPairingConfig,
        device: Device,
    ) -> Self {
        let latents = factors as i64;
        let generator_vs = nn::VarStore::new(device);
        let discriminator_vs = nn::VarStore::new(device);
        let encoder_vs = nn::VarStore::new(device);
        let p = config.precision;
        let generator = Generator::new(generator_vs.root(), latents, p);
        let discriminator = Discriminator::new(discriminator_vs.root(), labelled.len() as i64, p);
        let encoder = Encoder::new(encoder_vs.root(), latents, p);
        let opt = |vs: &nn::VarStore, lr| Adam::new(vs, lr, config.beta1, config.beta2);
        let labelled_idx: Vec<i64> = labelled.iter().map(|&i| i as i64).collect();
        Self {
            latents,
            labelled: Tensor::from_slice(&labelled_idx).to_device(device),
            generator_opt: opt(&generator_vs, config.lr),
            discriminator_opt: opt(&discriminator_vs, config.discriminator_lr),
            encoder_opt: opt(&encoder_vs, config.lr),
            generator_vs,
            discriminator_vs,
            encoder_vs,
            generator,
            discriminator,
            encoder,
            config,
        }
    }

    /// `n` pairs of codes z1, z2 from the prior and their rank labels 1[z1 < z2] on the labelled
    /// factors, drawn with torch's generator.
    pub fn fake_pairs(&self, n: i64) -> (Tensor, Tensor, Tensor) {
        let device = self.encoder_vs.device();
        let z1 = Tensor::randn([n, self.latents], (Kind::Float, device));
        let z2 = Tensor::randn([n, self.latents], (Kind::Float, device));
        let y = z1
            .index_select(1, &self.labelled)
            .lt_tensor(&z2.index_select(1, &self.labelled))
            .to_kind(Kind::Float);
        (z1, z2, y)
    }

    /// One iteration on a real batch: x1, x2 images in [0, 1] (NCHW), y their labels on the labelled
    /// factors (float 0/1, B x y_dim). Step A updates D and E (generator output detached), step B G.
    pub fn train_step(&mut self, x1: &Tensor, x2: &Tensor, y: &Tensor) -> Losses {
        let n = x1.size()[0];
        let device = x1.device();

        // Step A: discriminator on real vs fake pairs; encoder recovers z1 from G(z1). The generator's
        // output is a constant here, so it runs without autograd.
        let (z1, z2, y_fake) = self.fake_pairs(n);
        let (fake1, fake2) = tch::no_grad(|| {
            (
                self.generator.forward(&z1, true),
                self.generator.forward(&z2, true),
            )
        });
        // One discriminator pass over the real and fake pairs together, as the reference does (so one
        // power iteration per step, and one batch through oneDNN's kernels instead of two). The pairs
        // are joined in the networks' precision, which the discriminator casts them to anyway.
        let p = self.config.precision;
        let logits = self.discriminator.logit(
            &Tensor::cat(&[p.cast(x1), p.cast(&fake1)], 0),
            &Tensor::cat(&[p.cast(x2), p.cast(&fake2)], 0),
            &Tensor::cat(&[y, &y_fake], 0),
            true,
        );
        let targets = Tensor::cat(
            &[
                Tensor::ones([n], (Kind::Float, device)),
                Tensor::zeros([n], (Kind::Float, device)),
            ],
            0,
        );
        let d_loss = logits.binary_cross_entropy_with_logits::<Tensor>(
            &targets,
            None,
            None,
            Reduction::Mean,
        );
        let (mean, std) = self.encoder.forward(&fake1, true);
        let e_loss = gaussian_nll(&z1, &mean, &std);
        self.discriminator_opt.backward_step(&d_loss);
        self.encoder_opt.backward_step(&e_loss);

        // Step B: generator, non-saturating. The discriminator's weights are frozen for this pass, so
        // its backward computes only the gradients that reach the generator, not its own weight gradients
        // (which step A would discard anyway).
        let (z1, z2, y_fake) = self.fake_pairs(n);
        let g1 = self.generator.forward(&z1, true);
        let g2 = self.generator.forward(&z2, true);
        set_trainable(&self.discriminator_vs, false);
        let logit = self.discriminator.logit(&g1, &g2, &y_fake, true);
        let g_loss = logit.binary_cross_entropy_with_logits::<Tensor>(
            &Tensor::ones([n], (Kind::Float, device)),
            None,
            None,
            Reduction::Mean,
        );
        self.generator_opt.backward_step(&g_loss);
        set_trainable(&self.discriminator_vs, true);

        Losses {
            discriminator: d_loss.double_value(&[]),
            encoder: e_loss.double_value(&[]),
            generator: g_loss.double_value(&[]),
        }
    }

    /// Encoder means for images in [0, 1] (NCHW), evaluated in batches without gradients.
    pub fn encode(&self, images: &Tensor) -> Tensor {
        encode_means(&self.encoder, images)
    }

    /// Whether every variable of the three networks is finite.
    pub fn weights_finite(&self) -> bool {
        [&self.generator_vs, &self.discriminator_vs, &self.encoder_vs]
            .iter()
            .all(|vs| {
                vs.variables()
                    .values()
                    .all(|t| t.isfinite().all().int64_value(&[]) == 1)
            })
    }

    pub fn config(&self) -> &RankPairingConfig {
        &self.config
    }

    /// Every network's learning rate as the configured one times `scale` (a schedule's factor).
    pub fn scale_learning_rates(&mut self, scale: f64) {
        self.generator_opt.lr = self.config.lr * scale;
        self.encoder_opt.lr = self.config.lr * scale;
        self.discriminator_opt.lr = self.config.discriminator_lr * scale;
    }
}

/// Turns gradient tracking of a network's trainable weights on or off.
fn set_trainable(vs: &nn::VarStore, on: bool) {
    for t in vs.trainable_variables() {
        let _ = t.set_requires_grad(on);
    }
}

/// Encoder means, in batches, evaluation mode, in fp32: the encoder is saved and used in fp32
/// (`wsc encode`, the policy's goal space), so the correlations recorded during bf16 training are
/// the ones its users get.
pub fn encode_means(encoder: &Encoder, images: &Tensor) -> Tensor {
    crate::compute::in_batches(images, |x| encoder.forward_in(x, false, Precision::F32).0)
}

/// -mean over the batch of log N(z; mean, diag std^2), summed over dimensions.
fn gaussian_nll(z: &Tensor, mean: &Tensor, std: &Tensor) -> Tensor {
    let half_log_two_pi = 0.5 * (2.0 * std::f64::consts::PI).ln();
    let per_dim = ((z - mean) / std).square() * 0.5 + std.log() + half_log_two_pi;
    per_dim
        .sum_dim_intlist(1, false, Kind::Float)
        .mean(Kind::Float)
}

/// Latent traversals of a trained generator: for each latent k and each of `bases` base codes drawn
/// from the prior (seeded), `steps` images with z_k swept evenly over [-2, 2] and every other latent
/// kept at the base. Rows are (k, base) in that order; the result is uint8 NHWC, row after row.
/// Evaluation mode (BatchNorm running statistics).
pub fn traversals(
    generator: &Generator,
    latents: i64,
    bases: i64,
    steps: i64,
    seed: u64,
) -> Vec<u8> {
    let _no_grad = tch::no_grad_guard();
    // Base codes from a local generator, not torch's process-wide one, so the same seed always gives
    // the same images whatever else runs.
    let mut rng = <rand_chacha::ChaCha8Rng as rand::SeedableRng>::seed_from_u64(seed);
    let normal: Vec<f32> = (0..bases * latents)
        .map(|_| {
            // Box-Muller from two uniforms in (0, 1].
            let (u1, u2): (f64, f64) = (
                1.0 - rand::Rng::gen::<f64>(&mut rng),
                rand::Rng::gen(&mut rng),
            );
            ((-2.0 * u1.ln()).sqrt() * (std::f64::consts::TAU * u2).cos()) as f32
        })
        .collect();
    let base = Tensor::from_slice(&normal).view([bases, latents]);
    let sweep = Tensor::linspace(-2.0, 2.0, steps, (Kind::Float, Device::Cpu));
    let mut rows = Vec::with_capacity((latents * bases) as usize);
    for k in 0..latents {
        for b in 0..bases {
            let z = base.get(b).unsqueeze(0).repeat([steps, 1]);
            z.narrow(1, k, 1).copy_(&sweep.unsqueeze(1));
            rows.push(z);
        }
    }
    let images = generator.forward(&Tensor::cat(&rows, 0), false);
    let pixels = (images.permute([0, 2, 3, 1]).contiguous() * 255.0)
        .round()
        .clamp(0.0, 255.0)
        .to_kind(Kind::Uint8)
        .flatten(0, -1);
    Vec::<u8>::try_from(&pixels).unwrap_or_default()
}

/// uint8 NHWC images (M x 48 x 48 x 3) as float NCHW in [0, 1].
pub fn images_to_tensor(images: &[u8], device: Device) -> Tensor {
    let n = (images.len() / (48 * 48 * 3)) as i64;
    byte_images_to_input(
        &Tensor::from_slice(images)
            .view([n, 48, 48, 3])
            .to_device(device),
    )
}

/// An `N x 48 x 48 x 3` tensor of RGB bytes as the networks take images: `N x 3 x 48 x 48` floats
/// in [0, 1], on the bytes' device.
pub fn byte_images_to_input(bytes: &Tensor) -> Tensor {
    bytes.permute([0, 3, 1, 2]).to_kind(Kind::Float) / 255.0
}

#[cfg(test)]
mod tests {
    use super::*;
    use rand::{Rng, SeedableRng};
    use rand_chacha::ChaCha8Rng;

    #[test]
    fn traversals_sweep_one_latent_per_row_from_seeded_bases() {
        let vs = nn::VarStore::new(Device::Cpu);
        let generator = Generator::new(vs.root(), 3, Precision::F32);
        let image = 48 * 48 * 3;
        let (latents, bases, steps) = (3, 2, 5);
        let images = traversals(&generator, latents, bases, steps, 7);
        assert_eq!(images.len(), (latents * bases * steps) as usize * image);
        assert_eq!(images, traversals(&generator, latents, bases, steps, 7));
        assert_ne!(images, traversals(&generator, latents, bases, steps, 8));
        let at = |row: usize, step: usize| &images[(row * 5 + step) * image..][..image];
        for row in 0..6 {
            assert_ne!(at(row, 0), at(row, 4), "row {row} sweeps its latent");
        }
        // The two bases of a latent differ; so do rows sweeping different latents from the same base.
        assert_ne!(at(0, 2), at(1, 2));
        assert_ne!(at(0, 0), at(2, 0));
    }

    #[test]
    fn leaky_relu_has_the_slope_asked_for_and_its_gradient() {
        let x = Tensor::from_slice(&[-3.0f32, -0.5, 0.0, 0.25, 2.0]).set_requires_grad(true);
        let y = x.leaky_relu_with_slope(0.2);
        let want = [-0.6f32, -0.1, 0.0, 0.25, 2.0];
        let got = Vec::<f32>::try_from(&y.detach()).unwrap();
        for (g, w) in got.iter().zip(want) {
            assert!((g - w).abs() < 1e-6, "{got:?}");
        }
        let grad = Tensor::run_backward(&[y.sum(Kind::Float)], &[&x], false, false);
        let grad = Vec::<f32>::try_from(&grad[0]).unwrap();
        for (g, w) in grad.iter().zip([0.2f32, 0.2, 0.2, 1.0, 1.0]) {
            assert!((g - w).abs() < 1e-6, "{grad:?}");
        }
    }

    #[test]
    fn shapes_follow_the_reference_architecture() {
        tch::manual_seed(0);
        let model = RankPairing::new(4, &[0, 1, 2, 3], RankPairingConfig::default(), Device::Cpu);
        let z = Tensor::randn([5, 4], (Kind::Float, Device::Cpu));
        let images = model.generator.forward(&z, true);
        assert_eq!(images.size(), [5, 3, 48, 48]);
        let (lo, hi) = (
            images.min().double_value(&[]),
            images.max().double_value(&[]),
        );
        assert!((0.0..=1.0).contains(&lo) && (0.0..=1.0).contains(&hi));
        let (mean, std) = model.encoder.forward(&images, false);
        assert_eq!(mean.size(), [5, 4]);
        assert!(std.min().double_value(&[]) > 0.0);
        let y = Tensor::ones([5, 4], (Kind::Float, Device::Cpu));
        assert_eq!(
            model
                .discriminator
                .logit(&images, &images, &y, false)
                .size(),
            [5]
        );
        let params = |vs: &nn::VarStore| {
            vs.trainable_variables()
                .iter()
                .map(|t| t.numel())
                .sum::<usize>()
        };
        // Encoder: convs 3->32->32->64->64 (k4, with bias), 576->128, 128->8.
        let encoder = (3 * 32 + 32 * 32 + 32 * 64 + 64 * 64) * 16
            + 32
            + 32
            + 64
            + 64
            + 576 * 128
            + 128
            + 128 * 8
            + 8;
        assert_eq!(params(&model.encoder_vs), encoder);
    }

    #[test]
    fn bf16_gradients_follow_the_fp32_ones() {
        // Same weights in both precisions; the bf16 pass keeps bf16 activations between the
        // convolutions, so this checks that gradients still reach every layer through them.
        let model = |precision| {
            RankPairing::new(
                2,
                &[0, 1],
                RankPairingConfig {
                    precision,
                    ..Default::default()
                },
                Device::Cpu,
            )
        };
        let exact = model(Precision::F32);
        // Every weight, spectral-norm vector and input from one seeded stream, not torch's generator,
        // which parallel tests share: the same numbers on every run (spectral normalisation makes the
        // weights' scale irrelevant).
        let mut rng = ChaCha8Rng::seed_from_u64(11);
        let mut uniform = |shape: &[i64], scale: f32| {
            let n: i64 = shape.iter().product();
            let v: Vec<f32> = (0..n).map(|_| rng.gen_range(-scale..scale)).collect();
            Tensor::from_slice(&v).view(shape)
        };
        let variables = exact.discriminator_vs.variables();
        let mut names: Vec<&String> = variables.keys().collect();
        names.sort();
        for name in names {
            let mut v = variables[name].shallow_clone();
            let values = uniform(&v.size(), 0.1);
            tch::no_grad(|| v.copy_(&values));
        }
        let a = (uniform(&[6, 3, 48, 48], 0.5) + 0.5).contiguous();
        let b = (uniform(&[6, 3, 48, 48], 0.5) + 0.5).contiguous();
        let bf16 = crate::cpu::bf16_convolutions_or_skip(
            "rank_pairing::bf16_gradients_follow_the_fp32_ones (its bf16 half)",
        );
        // Copied before either forward pass, whose power iteration moves the stored vectors.
        let approx = bf16.then(|| {
            let mut approx = model(Precision::Bf16);
            approx
                .discriminator_vs
                .copy(&exact.discriminator_vs)
                .unwrap();
            approx
        });
        let y =
            Tensor::from_slice(&[1f32, 0., 0., 1., 1., 1., 0., 0., 1., 0., 0., 1.]).view([6, 2]);
        let grads = |m: &RankPairing| {
            let vars = m.discriminator_vs.variables();
            let mut names: Vec<_> = vars.keys().filter(|n| !n.contains("sn_")).collect();
            names.sort();
            let vars: Vec<_> = names.iter().map(|n| &vars[*n]).collect();
            // A training forward: one power iteration from the stored (random) vectors gives a sigma
            // estimate that both precisions share.
            let loss = m
                .discriminator
                .logit(&a, &b, &y, true)
                .square()
                .sum(Kind::Float);
            Tensor::run_backward(&[loss], &vars, false, false)
        };
        // In fp32 on every CPU: every layer gets a gradient.
        let fp32 = grads(&exact);
        for g in &fp32 {
            let norm = g.norm().double_value(&[]);
            assert!(norm.is_finite() && norm > 0.0, "fp32 gradient norm {norm}");
        }
        let Some(approx) = approx else {
            return;
        };
        let cosine = |a: &Tensor, b: &Tensor| {
            ((a * b).sum(Kind::Float) / (a.norm() * b.norm())).double_value(&[])
        };
        let bf16 = grads(&approx);
        // A broken path through the bf16 activations gives a cosine near 0; with these seeded numbers
        // rounding alone gives 0.9948 at the least per tensor and 0.9996 over all of them (with
        // torch's shared generator instead, random inits went as low as 0.976).
        for (g32, g16) in fp32.iter().zip(&bf16) {
            let c = cosine(g32, g16);
            assert!(
                c > 0.98,
                "cosine {c} for a gradient of shape {:?}",
                g32.size()
            );
        }
        let flat = |gs: &[Tensor]| {
            Tensor::cat(&gs.iter().map(|g| g.flatten(0, -1)).collect::<Vec<_>>(), 0)
        };
        let whole = cosine(&flat(&fp32), &flat(&bf16));
        assert!(whole > 0.98, "cosine {whole} of all gradients together");
    }

    #[test]
    fn the_subpixel_form_is_the_transposed_convolution() {
        tch::manual_seed(3);
        let x = channels_last(&Tensor::randn([2, 16, 12, 12], (Kind::Float, Device::Cpu)))
            .set_requires_grad(true);
        let w = Tensor::randn([16, 3, 6, 6], (Kind::Float, Device::Cpu)).set_requires_grad(true);
        let direct = x.conv_transpose2d(&w, None::<Tensor>, [4, 4], [1, 1], [0, 0], 1, [1, 1]);
        let subpixel = SubPixel::new(16, 3, 6, 4, 1, Device::Cpu).apply(&x, &w);
        assert_eq!(subpixel.size(), [2, 3, 48, 48]);
        assert_eq!(subpixel.stride(), [6912, 1, 144, 3], "channels-last");
        let largest = |t: &Tensor| t.abs().max().double_value(&[]);
        assert!(largest(&(&direct - &subpixel)) < 1e-5 * largest(&direct));
        let g = Tensor::randn([2, 3, 48, 48], (Kind::Float, Device::Cpu));
        let grads = |y: &Tensor| {
            Tensor::run_backward(&[(y * &g).sum(Kind::Float)], &[&x, &w], false, false)
        };
        for (a, b) in grads(&direct).iter().zip(&grads(&subpixel)) {
            assert!(largest(&(a - b)) < 1e-5 * largest(a));
        }
    }

    #[test]
    fn a_bf16_generator_applies_its_last_bias_in_fp32() {
        // A change of the last bias far below bf16's resolution at 1 (1/128) must move every pixel
        // by the sigmoid's slope times the change, as it does in fp32; rounded to bf16 with the
        // convolution's output, it leaves most pixels where they were.
        let model = RankPairing::new(
            2,
            &[0, 1],
            RankPairingConfig {
                precision: Precision::Bf16,
                ..Default::default()
            },
            Device::Cpu,
        );
        let z = Tensor::randn([4, 2], (Kind::Float, Device::Cpu));
        let mut bias = model.generator.deconv3.1.shallow_clone();
        let mut images = |bias_value: f64| {
            tch::no_grad(|| {
                let _ = bias.fill_(bias_value);
                model.generator.forward(&z, false)
            })
        };
        let step = 1e-3;
        let (before, after) = (images(1.0), images(1.0 + step));
        let expected = &before * (1.0 - &before) * step;
        let error = ((&after - &before) - &expected)
            .abs()
            .max()
            .double_value(&[]);
        assert!(
            error < 0.05 * expected.max().double_value(&[]),
            "largest deviation {error} from the fp32 slope"
        );
    }

    #[test]
    fn discriminator_logit_uses_the_rank_labels() {
        tch::manual_seed(0);
        let model = RankPairing::new(2, &[1], RankPairingConfig::default(), Device::Cpu);
        let a = Tensor::rand([3, 3, 48, 48], (Kind::Float, Device::Cpu));
        let b = Tensor::rand([3, 3, 48, 48], (Kind::Float, Device::Cpu));
        let ones = Tensor::ones([3, 1], (Kind::Float, Device::Cpu));
        let zeros = Tensor::zeros([3, 1], (Kind::Float, Device::Cpu));
        // Swapping the images is the same as flipping the label, up to the order of the float
        // additions (which the vector width and the thread split change; the weights and images
        // come from torch's generator, which the tests running beside this one share).
        let l1 = model.discriminator.logit(&a, &b, &ones, false);
        let l2 = model.discriminator.logit(&b, &a, &zeros, false);
        let scale = 1.0 + l1.abs().max().double_value(&[]);
        let gap = (&l1 - &l2).abs().max().double_value(&[]);
        assert!(
            gap <= 1e-4 * scale,
            "swapped logits differ by {gap} (scale {scale})"
        );
        assert!(!l1.allclose(
            &model.discriminator.logit(&a, &b, &zeros, false),
            1e-5,
            1e-6,
            false
        ));
    }

    #[test]
    fn an_unknown_label_is_the_mean_of_both_orders_and_ignores_the_order() {
        // "Same" and "Can't tell" enter as 0.5 (disentangle::UNKNOWN_LABEL): factor 0's term must
        // vanish, leaving factor 1's term and the unconditional part untouched.
        tch::manual_seed(1);
        let model = RankPairing::new(2, &[0, 1], RankPairingConfig::default(), Device::Cpu);
        let a = Tensor::rand([4, 3, 48, 48], (Kind::Float, Device::Cpu));
        let b = Tensor::rand([4, 3, 48, 48], (Kind::Float, Device::Cpu));
        let labels = |first: f32| {
            Tensor::from_slice(&[first, 1.0])
                .view([1, 2])
                .repeat([4, 1])
        };
        let logit = |x1: &Tensor, x2: &Tensor, first: f32| {
            model.discriminator.logit(x1, x2, &labels(first), false)
        };
        let unknown = logit(&a, &b, crate::disentangle::UNKNOWN_LABEL);
        let mean = (logit(&a, &b, 0.0) + logit(&a, &b, 1.0)) / 2.0;
        assert!(unknown.allclose(&mean, 1e-5, 1e-6, false));
        assert!(!logit(&a, &b, 0.0).allclose(&logit(&a, &b, 1.0), 1e-5, 1e-6, false));
        // With factor 0 unknown and factor 1's label flipped along with the images, the order of the
        // images no longer matters.
        let flipped = Tensor::from_slice(&[crate::disentangle::UNKNOWN_LABEL, 0.0])
            .view([1, 2])
            .repeat([4, 1]);
        let swapped = model.discriminator.logit(&b, &a, &flipped, false);
        assert!(unknown.allclose(&swapped, 1e-5, 1e-6, false));
    }

    #[test]
    fn training_steps_run_and_move_every_network() {
        tch::manual_seed(0);
        let mut model = RankPairing::new(
            3,
            &[0, 2],
            RankPairingConfig {
                batch: 8,
                ..Default::default()
            },
            Device::Cpu,
        );
        let snapshot = |vs: &nn::VarStore| {
            vs.trainable_variables()
                .iter()
                .map(|t| t.copy())
                .collect::<Vec<_>>()
        };
        let before = [
            snapshot(&model.generator_vs),
            snapshot(&model.discriminator_vs),
            snapshot(&model.encoder_vs),
        ];
        let x1 = Tensor::rand([8, 3, 48, 48], (Kind::Float, Device::Cpu));
        let x2 = Tensor::rand([8, 3, 48, 48], (Kind::Float, Device::Cpu));
        let y = Tensor::from_slice(&[
            1f32, 0., 0., 1., 1., 1., 0., 0., 1., 0., 0., 1., 1., 1., 0., 0.,
        ])
        .view([8, 2]);
        for _ in 0..3 {
            assert!(model.train_step(&x1, &x2, &y).all_finite());
        }
        let after = [
            snapshot(&model.generator_vs),
            snapshot(&model.discriminator_vs),
            snapshot(&model.encoder_vs),
        ];
        for (net, (b, a)) in ["generator", "discriminator", "encoder"]
            .iter()
            .zip(before.iter().zip(&after))
        {
            assert!(
                b.iter().zip(a).all(|(x, y)| !x.equal(y)),
                "every {net} variable changes"
            );
        }
    }

    #[test]
    fn the_discriminator_learns_at_its_own_rate() {
        let mut model = RankPairing::new(
            2,
            &[0, 1],
            RankPairingConfig {
                batch: 4,
                discriminator_lr: 0.0,
                ..Default::default()
            },
            Device::Cpu,
        );
        let weights = |vs: &nn::VarStore| {
            Tensor::cat(
                &vs.trainable_variables()
                    .iter()
                    .map(|t| t.flatten(0, -1))
                    .collect::<Vec<_>>(),
                0,
            )
        };
        let nets = |m: &RankPairing| {
            [
                weights(&m.discriminator_vs),
                weights(&m.generator_vs),
                weights(&m.encoder_vs),
            ]
        };
        let before = nets(&model);
        let x = Tensor::rand([4, 3, 48, 48], (Kind::Float, Device::Cpu));
        let y = Tensor::from_slice(&[1f32, 0., 0., 1., 1., 1., 0., 0.]).view([4, 2]);
        model.train_step(&x, &x.flip([0]), &y);
        let after = nets(&model);
        assert!(before[0].equal(&after[0]), "a zero rate leaves D as it was");
        assert!(!before[1].equal(&after[1]) && !before[2].equal(&after[2]));
    }
}
