//! Spectral normalisation (Miyato et al. 2018), which libtorch's C++ API does not provide: the weight is
//! divided by an estimate of its largest singular value, refined by one power iteration per training
//! forward pass with persistent vectors `u` and `v` stored beside the weight (not trained). Evaluation
//! uses the stored vectors without iterating, so it is deterministic and changes nothing.

use std::ffi::c_char;

use tch::{nn, Kind, Tensor};
use torch_sys::C_tensor;

use crate::compute::Precision;
use crate::conv_leaky::{conv_leaky, WeightGradient};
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

    /// `W / sigma` in fp32, laid out as the weight is. With `train`, first one power iteration updates
    /// the stored `u` and `v`.
    pub fn normalised(&self, train: bool) -> Tensor {
        self.normalised_as(train, Precision::F32, false)
    }

    /// `W / sigma` in `precision`, channels-last if asked (for a convolution's weight), as one autograd
    /// node (`models/csrc/spectral_norm.cpp`). The graph holds this call's vectors, not the stored
    /// ones: training changes those in place at the next forward, which a caller may run before
    /// backpropagating through this one (the discriminator's second pass of a step). The gradient
    /// flows through W in both numerator and sigma, as in the reference implementations.
    ///
    /// As autograd's graph of `W / (u . M v)` followed by a cast and a layout copy, the same formula
    /// took a dozen nodes a layer (the division's, the matrix-vector products', the dot product's,
    /// the cast's, the permutations'), each a pass over the weight; the node's backward is two
    /// kernels, a dot product and one rank-one update (bench/RESULTS.md).
    pub fn normalised_as(&self, train: bool, precision: Precision, channels_last: bool) -> Tensor {
        // SAFETY: the weight and both vectors are live tensors of this layer for the whole call.
        unsafe {
            crate::native::tensor_from("spectral_normalised", |out| {
                wsc_spectral_normalised(
                    self.weight.as_ptr(),
                    self.u.as_ptr(),
                    self.v.as_ptr(),
                    train,
                    precision == Precision::Bf16,
                    channels_last,
                    out,
                )
            })
        }
    }
}

extern "C" {
    fn wsc_spectral_normalised(
        weight: *const C_tensor,
        u: *const C_tensor,
        v: *const C_tensor,
        train: bool,
        bf16: bool,
        channels_last: bool,
        out: *mut *mut C_tensor,
    ) -> *mut c_char;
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
        let weight = self.weight.normalised_as(train, precision, false);
        precision.linear(x, &weight, self.bias.as_ref())
    }

    pub fn spectral(&self) -> &SpectralWeight {
        &self.weight
    }
}

/// A spectrally normalised 4x4, stride-2 convolution with TF "SAME" padding (48 -> 24 -> 12 -> 6 -> 3),
/// followed by the leaky ReLU every stack puts after it, computed as one node (see [`conv_leaky`]).
#[derive(Debug)]
pub struct SnConv {
    weight: SpectralWeight,
    bias: Tensor,
    weight_gradient: WeightGradient,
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
            weight_gradient: WeightGradient::Native,
        }
    }

    /// In bf16, forms the weight gradient as a forward convolution over the batch instead of oneDNN's
    /// backward-weights kernel (see [`WeightGradient::ByConvolution`]): for the discriminator's last
    /// layer (128 -> 128 channels, 6x6 -> 3x3, 256 images) forward + backward take 7.0 to 7.6 ms against
    /// 12.3 to 13.1 ms with oneDNN's kernel (bench/RESULTS.md). Slower on larger images.
    pub fn with_weight_gradient_by_convolution(mut self) -> Self {
        self.weight_gradient = WeightGradient::ByConvolution;
        self
    }

    /// `leaky_relu(conv(x), slope)`. `x` should be channels-last; so is the output, which stays in the
    /// layer's precision so that a stack of convolutions casts only at its input (the dense layer after
    /// it returns fp32).
    pub fn forward_leaky(
        &self,
        x: &Tensor,
        train: bool,
        precision: Precision,
        slope: f64,
    ) -> Tensor {
        let weight = self.weight.normalised_as(train, precision, true);
        let bias = precision.cast(&self.bias);
        let x = precision.cast(x);
        conv_leaky(&x, &weight, &bias, slope, self.weight_gradient)
    }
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

    /// `W / sigma` through autograd's own operations, with the power iteration from `u`; and the
    /// refined vectors.
    fn by_autograd(w: &Tensor, u: &Tensor) -> (Tensor, Tensor, Tensor) {
        let matrix = w.flatten(1, -1);
        let (u, v) = tch::no_grad(|| {
            let v = l2_normalise(&matrix.tr().mv(u));
            (l2_normalise(&matrix.mv(&v)), v)
        });
        let sigma = u.dot(&matrix.mv(&v));
        (w / sigma, u, v)
    }

    #[test]
    fn the_node_matches_autograd_in_value_gradient_and_stored_vectors() {
        tch::manual_seed(4);
        for (precision, tolerance) in [(Precision::F32, 1e-5), (Precision::Bf16, 1e-2)] {
            let vs = nn::VarStore::new(Device::Cpu);
            let layer = SpectralWeight::new(&vs.root(), &[6, 5, 4, 4], 80, 96);
            let u_before = layer.u.copy();
            let w = layer.weight.detach().copy().set_requires_grad(true);
            let (expected, u, v) = by_autograd(&w, &u_before);
            let got = layer.normalised_as(true, precision, true);
            assert_eq!(got.size(), [6, 5, 4, 4]);
            assert_eq!(got.stride(), [80, 1, 20, 5], "channels-last");
            assert_eq!(got.kind(), precision.cast(&w).kind());
            let largest = |t: &Tensor| t.abs().max().double_value(&[]);
            let error = |a: &Tensor, b: &Tensor| {
                largest(&(a.to_kind(Kind::Float) - b.to_kind(Kind::Float))) / largest(b)
            };
            assert!(error(&got, &expected) < tolerance, "{precision:?} value");
            assert!(error(&layer.u, &u) < 1e-6 && error(&layer.v, &v) < 1e-6);

            let g = Tensor::randn([6, 5, 4, 4], (Kind::Float, Device::Cpu));
            let loss = |y: &Tensor| (y.to_kind(Kind::Float) * &g).sum(Kind::Float);
            let want = Tensor::run_backward(&[loss(&expected)], &[&w], false, false);
            let have = Tensor::run_backward(&[loss(&got)], &[&layer.weight], false, false);
            assert!(
                error(&have[0], &want[0]) < tolerance,
                "{precision:?} gradient off by {}",
                error(&have[0], &want[0])
            );
        }
    }

    #[test]
    fn a_frozen_weight_gets_no_gradient_node() {
        let vs = nn::VarStore::new(Device::Cpu);
        let layer = SnLinear::new(vs.root() / "fc", 3, 2, false);
        for t in vs.trainable_variables() {
            let _ = t.set_requires_grad(false);
        }
        assert!(!layer.spectral().normalised(true).requires_grad());
        let _ = layer.spectral().weight.set_requires_grad(true);
        assert!(layer.spectral().normalised(true).requires_grad());
    }

    #[test]
    fn evaluation_leaves_the_estimate_untouched() {
        tch::manual_seed(1);
        let vs = nn::VarStore::new(Device::Cpu);
        let conv = SnConv::new(vs.root() / "c", 3, 8);
        let x = Tensor::rand([2, 3, 48, 48], (Kind::Float, Device::Cpu));
        let before = conv.weight.sigma();
        let a = conv.forward_leaky(&x, false, Precision::F32, 0.2);
        let b = conv.forward_leaky(&x, false, Precision::F32, 0.2);
        assert!(a.equal(&b));
        assert_eq!(before, conv.weight.sigma());
        assert_eq!(a.size(), [2, 8, 24, 24]);
        let _ = conv.forward_leaky(&x, true, Precision::F32, 0.2);
        assert_ne!(before, conv.weight.sigma());
    }
}
