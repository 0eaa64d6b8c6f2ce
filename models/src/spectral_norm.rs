//! Spectral normalisation (Miyato et al. 2018), which libtorch's C++ API does not provide: the weight is
//! divided by an estimate of its largest singular value, refined by one power iteration per training
//! forward pass with persistent vectors `u` and `v` stored beside the weight (not trained). Evaluation
//! uses the stored vectors without iterating, so it is deterministic and changes nothing.

use tch::{nn, Kind, Tensor};

use crate::compute::{channels_last, Precision};
use crate::init::glorot_uniform;

/// A weight of shape `(out, ...)` under spectral normalisation, viewed as an `out x rest` matrix.
#[derive(Debug)]
pub struct SpectralWeight {
    weight: Tensor,
    u: Tensor,
    v: Tensor,
}

const EPS: f64 = 1e-12;

fn l2_normalise(x: &Tensor) -> Tensor {
    x / (x.norm() + EPS)
}

impl SpectralWeight {
    pub fn new(path: &nn::Path, shape: &[i64], fan_in: i64, fan_out: i64) -> Self {
        let weight = glorot_uniform(path, "weight", shape, fan_in, fan_out);
        let rows = shape[0];
        let cols: i64 = shape[1..].iter().product();
        let mut u = path.zeros_no_train("sn_u", &[rows]);
        let mut v = path.zeros_no_train("sn_v", &[cols]);
        tch::no_grad(|| {
            u.copy_(&l2_normalise(&Tensor::randn(
                [rows],
                (Kind::Float, path.device()),
            )));
            v.copy_(&l2_normalise(&Tensor::randn(
                [cols],
                (Kind::Float, path.device()),
            )));
        });
        Self { weight, u, v }
    }

    /// Current estimate of the largest singular value (from the stored vectors).
    pub fn sigma(&self) -> f64 {
        tch::no_grad(|| {
            self.u
                .dot(&self.weight.flatten(1, -1).mv(&self.v))
                .double_value(&[])
        })
    }

    /// `W / sigma`. With `train`, first one power iteration updates the stored `u` and `v`.
    pub fn normalised(&self, train: bool) -> Tensor {
        let matrix = self.weight.flatten(1, -1);
        // The graph must not hold the stored u and v: they change in place at the next training forward,
        // which a caller may run before backpropagating through this one.
        // Training uses this iteration's fresh vectors, evaluation copies of the stored ones.
        let (u, v) = if train {
            tch::no_grad(|| {
                let v = l2_normalise(&matrix.tr().mv(&self.u));
                let u = l2_normalise(&matrix.mv(&v));
                self.v.shallow_clone().copy_(&v);
                self.u.shallow_clone().copy_(&u);
                (u, v)
            })
        } else {
            (self.u.copy(), self.v.copy())
        };
        // The gradient flows through W in both numerator and sigma, as in the reference implementations.
        let sigma = u.dot(&matrix.mv(&v));
        &self.weight / sigma
    }
}

/// A spectrally normalised dense layer.
#[derive(Debug)]
pub struct SnLinear {
    weight: SpectralWeight,
    bias: Option<Tensor>,
}

impl SnLinear {
    pub fn new(path: nn::Path, inputs: i64, outputs: i64, bias: bool) -> Self {
        let weight = SpectralWeight::new(&path, &[outputs, inputs], inputs, outputs);
        let bias = bias.then(|| path.zeros("bias", &[outputs]));
        Self { weight, bias }
    }

    pub fn forward(&self, x: &Tensor, train: bool, precision: Precision) -> Tensor {
        precision.linear(x, &self.weight.normalised(train), self.bias.as_ref())
    }

    pub fn spectral(&self) -> &SpectralWeight {
        &self.weight
    }
}

/// A spectrally normalised 4x4, stride-2 convolution with TF "SAME" padding (48 -> 24 -> 12 -> 6 -> 3).
#[derive(Debug)]
pub struct SnConv {
    weight: SpectralWeight,
    bias: Tensor,
    weight_gradient_by_matmul: bool,
}

impl SnConv {
    pub const KERNEL: i64 = 4;

    pub fn new(path: nn::Path, inputs: i64, outputs: i64) -> Self {
        let k = Self::KERNEL;
        let weight = SpectralWeight::new(
            &path,
            &[outputs, inputs, k, k],
            inputs * k * k,
            outputs * k * k,
        );
        let bias = path.zeros("bias", &[outputs]);
        Self {
            weight,
            bias,
            weight_gradient_by_matmul: false,
        }
    }

    /// In bf16, forms the weight gradient as one product of the output gradient with the input's
    /// patches instead of oneDNN's backward-weights kernel, which runs at under 0.1 TFLOP/s on small
    /// images: for the discriminator's last layer (128 -> 128 channels, 6x6 -> 3x3, 256 images) the
    /// layer's forward + backward went from 21.8 to 13.5 ms on one thread in PyTorch, though the
    /// forward now also computes that product (bench/RESULTS.md). Slower on larger images, where the
    /// patches are many (4x the input).
    pub fn with_weight_gradient_by_matmul(mut self) -> Self {
        self.weight_gradient_by_matmul = true;
        self
    }

    /// `x` should be channels-last (see [`channels_last`]); so is the output, which stays in the
    /// layer's precision so that a stack of convolutions casts only at its input (the dense layer after
    /// it returns fp32).
    pub fn forward(&self, x: &Tensor, train: bool, precision: Precision) -> Tensor {
        let weight = precision.cast(&channels_last(&self.weight.normalised(train)));
        let bias = precision.cast(&self.bias);
        let x = precision.cast(x);
        // For k = 4, s = 2 and an even input, SAME pads one pixel on each side.
        let conv = |w: &Tensor, b: Option<&Tensor>| x.conv2d(w, b, [2, 2], [1, 1], [1, 1], 1);
        if !(self.weight_gradient_by_matmul
            && precision == Precision::Bf16
            && weight.requires_grad())
        {
            return conv(&weight, Some(&bias));
        }
        // The convolution gives the value and the input's gradient; a product that adds exactly zero
        // gives the weight's. The bias is added apart, so the convolution's backward forms no weight
        // or bias gradient at all.
        let out = conv(&weight.detach(), None) + bias.view([1, -1, 1, 1]);
        let (n, o) = (x.size()[0], weight.size()[0]);
        let side = out.size()[2];
        let product = patches(&x.detach())
            .matmul(&weight.permute([0, 2, 3, 1]).reshape([o, -1]).tr())
            .view([n, side, side, o])
            .permute([0, 3, 1, 2]);
        out + (&product - product.detach())
    }
}

/// The 4x4 stride-2 SAME patches of a channels-last `x` (N, C, H, W), one row per output pixel,
/// (kernel row, kernel column, channel) along it: the layout of a channels-last weight's rows.
fn patches(x: &Tensor) -> Tensor {
    let k = SnConv::KERNEL;
    let channels = x.size()[1];
    let padded = x.permute([0, 2, 3, 1]).constant_pad_nd([0, 0, 1, 1, 1, 1]);
    padded
        .unfold(1, k, 2)
        .unfold(2, k, 2)
        .permute([0, 1, 2, 4, 5, 3])
        .reshape([-1, k * k * channels])
}

#[cfg(test)]
mod tests {
    use super::*;
    use tch::Device;

    fn top_singular_value(w: &Tensor) -> f64 {
        w.matmul(&w.tr())
            .linalg_eigvalsh("L")
            .max()
            .double_value(&[])
            .sqrt()
    }

    #[test]
    fn power_iteration_converges_to_the_top_singular_value() {
        tch::manual_seed(0);
        let vs = nn::VarStore::new(Device::Cpu);
        let layer = SnLinear::new(vs.root() / "fc", 20, 30, true);
        let exact = tch::no_grad(|| {
            let w = vs.variables()["fc.weight"].shallow_clone();
            top_singular_value(&w)
        });
        for _ in 0..50 {
            let _ = layer.forward(
                &Tensor::zeros([1, 20], (Kind::Float, Device::Cpu)),
                true,
                Precision::F32,
            );
        }
        assert!(
            (layer.spectral().sigma() - exact).abs() < 1e-3 * exact,
            "{} vs {exact}",
            layer.spectral().sigma()
        );
        // Normalised, the top singular value is 1.
        let top = tch::no_grad(|| top_singular_value(&layer.spectral().normalised(false)));
        assert!((top - 1.0).abs() < 1e-3, "{top}");
    }

    #[test]
    fn the_weight_gradient_by_matmul_is_the_convolutions() {
        tch::manual_seed(2);
        let vs = nn::VarStore::new(Device::Cpu);
        let plain = SnConv::new(vs.root() / "c", 16, 32);
        let by_matmul = SnConv {
            weight: SpectralWeight {
                weight: plain.weight.weight.shallow_clone(),
                u: plain.weight.u.shallow_clone(),
                v: plain.weight.v.shallow_clone(),
            },
            bias: plain.bias.shallow_clone(),
            weight_gradient_by_matmul: true,
        };
        let x = channels_last(&Tensor::randn([8, 16, 6, 6], (Kind::Float, Device::Cpu)))
            .set_requires_grad(true);
        let g = Tensor::randn([8, 32, 3, 3], (Kind::Float, Device::Cpu));
        let run = |conv: &SnConv| {
            let y = conv
                .forward(&x, false, Precision::Bf16)
                .to_kind(Kind::Float);
            let grads = Tensor::run_backward(
                &[(&y * &g).sum(Kind::Float)],
                &[&x, &conv.weight.weight, &conv.bias],
                false,
                false,
            );
            (y, grads)
        };
        let ((y1, g1), (y2, g2)) = (run(&plain), run(&by_matmul));
        let relative = |a: &Tensor, b: &Tensor| {
            (a - b).abs().max().double_value(&[]) / a.abs().max().double_value(&[])
        };
        // bf16 results rounded in other places: within a few of its 2^-8 steps.
        assert!(relative(&y1, &y2) < 2e-2, "output {}", relative(&y1, &y2));
        for (name, (a, b)) in ["input", "weight", "bias"].iter().zip(g1.iter().zip(&g2)) {
            assert!(relative(a, b) < 2e-2, "{name} gradient {}", relative(a, b));
        }
    }

    #[test]
    fn evaluation_leaves_the_estimate_untouched() {
        tch::manual_seed(1);
        let vs = nn::VarStore::new(Device::Cpu);
        let conv = SnConv::new(vs.root() / "c", 3, 8);
        let x = Tensor::rand([2, 3, 48, 48], (Kind::Float, Device::Cpu));
        let before = conv.weight.sigma();
        let a = conv.forward(&x, false, Precision::F32);
        let b = conv.forward(&x, false, Precision::F32);
        assert!(a.equal(&b));
        assert_eq!(before, conv.weight.sigma());
        assert_eq!(a.size(), [2, 8, 24, 24]);
        let _ = conv.forward(&x, true, Precision::F32);
        assert_ne!(before, conv.weight.sigma());
    }
}
