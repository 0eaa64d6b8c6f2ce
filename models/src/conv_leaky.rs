//! The 4x4 stride-2 SAME convolution followed by a leaky ReLU, as one autograd node written in C++
//! (`models/csrc/conv_leaky.cpp`), for the spectrally normalised convolution stacks of the encoder and
//! the discriminator.
//!
//! What it does differently from `conv2d` followed by the leaky ReLU (bench/RESULTS.md has the
//! measurements):
//! * the forward pass is oneDNN's convolution with the activation as a post-op, so the leaky ReLU
//!   costs no pass over the activation of its own (a bf16 256 x 64 x 24 x 24 activation: 2.3 ms a pass
//!   in libtorch's kernel, which runs AVX2 code on this AVX-512 CPU);
//! * the backward pass applies the activation's mask with an AVX-512 BF16 kernel where the CPU has one,
//!   and forms the bias gradient as a sum: asked for the bias gradient, libtorch's oneDNN backward runs
//!   the whole weight-gradient kernel even when the weight's gradient is not wanted (the
//!   discriminator's frozen pass of the generator step);
//! * optionally ([`WeightGradient::ByConvolution`]) the weight gradient is a forward convolution over
//!   the batch (the images' channels as a batch, the images as channels, the output gradient as a
//!   2-dilated kernel) instead of oneDNN's backward-weights kernel, which runs at under 0.1 TFLOP/s on
//!   3x3 outputs.
//!
//! libtorch's C API, which tch binds, offers neither the fused kernel nor custom autograd functions,
//! hence the C++.

use std::ffi::c_char;

use tch::Tensor;
use torch_sys::C_tensor;

/// How the backward pass forms the weight gradient.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum WeightGradient {
    /// libtorch's convolution backward (oneDNN's backward-weights kernel).
    Native,
    /// A forward convolution over the batch; faster on small images with many channels (the last
    /// layer of each stack, 6x6 -> 3x3), slower on large ones. bf16 only: other dtypes get
    /// [`WeightGradient::Native`].
    ByConvolution,
}

extern "C" {
    fn wsc_conv_leaky(
        x: *const C_tensor,
        w: *const C_tensor,
        b: *const C_tensor,
        slope: f64,
        weight_gradient_by_convolution: bool,
        out: *mut *mut C_tensor,
    ) -> *mut c_char;
}

/// `leaky_relu(conv2d(x, w, b, stride 2, padding 1), slope)` with gradients for every input that
/// requires one. `x` should be channels-last; `x`, `w` and `b` of one dtype; `slope` > 0 (the backward
/// pass reads the mask off the output).
///
/// # Panics
/// As tch's own operations do, with libtorch's message, when libtorch rejects the inputs.
pub fn conv_leaky(
    x: &Tensor,
    w: &Tensor,
    b: &Tensor,
    slope: f64,
    weight_gradient: WeightGradient,
) -> Tensor {
    assert!(
        slope > 0.0,
        "conv_leaky needs a positive slope, got {slope}"
    );
    // SAFETY: the three handles are live tch tensors for the duration of the call, which follows
    // `native::tensor_from`'s conventions.
    unsafe {
        crate::native::tensor_from("conv_leaky", |out| {
            wsc_conv_leaky(
                x.as_ptr(),
                w.as_ptr(),
                b.as_ptr(),
                slope,
                weight_gradient == WeightGradient::ByConvolution,
                out,
            )
        })
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::compute::channels_last;
    use crate::rank_pairing::LeakyRelu;
    use tch::{Device, Kind};

    struct Case {
        x: Tensor,
        w: Tensor,
        b: Tensor,
        g: Tensor,
    }

    fn case(kind: Kind, n: i64, inputs: i64, outputs: i64, side: i64) -> Case {
        let cpu = (Kind::Float, Device::Cpu);
        let make = |t: Tensor| channels_last(&t).to_kind(kind).set_requires_grad(true);
        Case {
            x: make(Tensor::randn([n, inputs, side, side], cpu)),
            w: make(Tensor::randn([outputs, inputs, 4, 4], cpu) * 0.1),
            b: (Tensor::randn([outputs], cpu) * 0.1)
                .to_kind(kind)
                .set_requires_grad(true),
            g: channels_last(&Tensor::randn([n, outputs, side / 2, side / 2], cpu)).to_kind(kind),
        }
    }

    /// Output and gradients of x, w, b, as fp32.
    fn run(c: &Case, f: impl Fn(&Case) -> Tensor) -> Vec<Tensor> {
        let y = f(c);
        let grads = Tensor::run_backward(
            &[&(&y * &c.g).sum(Kind::Float)],
            &[&c.x, &c.w, &c.b],
            false,
            false,
        );
        std::iter::once(y)
            .chain(grads)
            .map(|t| t.to_kind(Kind::Float))
            .collect()
    }

    fn unfused(c: &Case) -> Tensor {
        c.x.conv2d(&c.w, Some(&c.b), [2, 2], [1, 1], [1, 1], 1)
            .leaky_relu_with_slope(0.2)
    }

    /// [`run`] of the unfused layer and of the node.
    fn unfused_and_fused(c: &Case, how: WeightGradient) -> (Vec<Tensor>, Vec<Tensor>) {
        let fused = run(c, |c| conv_leaky(&c.x, &c.w, &c.b, 0.2, how));
        (run(c, unfused), fused)
    }

    /// fp32 on every CPU, and bf16 where oneDNN has bf16 kernels (elsewhere the skip is announced).
    fn kinds(test: &str) -> Vec<Kind> {
        let mut kinds = vec![Kind::Float];
        if crate::cpu::bf16_convolutions_or_skip(&format!("conv_leaky::{test} in bf16")) {
            kinds.push(Kind::BFloat16);
        }
        kinds
    }

    fn max_relative(a: &Tensor, b: &Tensor) -> f64 {
        (a - b).abs().max().double_value(&[]) / a.abs().max().double_value(&[])
    }

    /// Output and the three gradients within `tolerance` (largest difference over largest value).
    fn assert_close(expected: &[Tensor], fused: &[Tensor], tolerance: f64, context: &str) {
        for (name, (a, b)) in ["output", "x", "w", "b"]
            .iter()
            .zip(expected.iter().zip(fused))
        {
            let error = max_relative(a, b);
            assert!(error < tolerance, "{context} {name}: {error}");
        }
    }

    #[test]
    fn fp32_matches_the_unfused_layer() {
        tch::manual_seed(0);
        let c = case(Kind::Float, 4, 8, 16, 12);
        // ByConvolution falls back to the native weight gradient for 4-byte values.
        for how in [WeightGradient::Native, WeightGradient::ByConvolution] {
            let (expected, fused) = unfused_and_fused(&c, how);
            assert_close(&expected, &fused, 1e-5, &format!("fp32 {how:?}"));
        }
    }

    #[test]
    fn bf16_matches_the_unfused_layer_with_either_weight_gradient() {
        if !crate::cpu::bf16_convolutions_or_skip(
            "conv_leaky::bf16_matches_the_unfused_layer_with_either_weight_gradient",
        ) {
            return;
        }
        tch::manual_seed(1);
        // With 40 or 64 images and 32 or more channels the transposes behind the weight gradient by
        // convolution run whole 32 x 32 tiles (with 64 images streamed), and partial ones elsewhere.
        for (n, inputs, outputs, side) in [
            (8, 3, 16, 24),
            (8, 32, 64, 6),
            (40, 48, 32, 6),
            (64, 32, 64, 6),
        ] {
            let c = case(Kind::BFloat16, n, inputs, outputs, side);
            for how in [WeightGradient::Native, WeightGradient::ByConvolution] {
                let (expected, fused) = unfused_and_fused(&c, how);
                // The fused output is rounded to bf16 once (after the activation) instead of twice, and
                // the weight gradient by convolution sums in another order: within a few bf16 steps.
                assert_close(
                    &expected,
                    &fused,
                    2e-2,
                    &format!("{how:?} {n} x {inputs}->{outputs}"),
                );
            }
        }
    }

    #[test]
    fn the_input_gradient_is_exact() {
        // Rounding to bf16 keeps every value's sign, so the fused layer's mask (read off its output) is
        // the unfused one's, the mask kernel's products are libtorch's (one fp32 product rounded once),
        // and the same convolution backward follows: the input gradients agree bit for bit. Odd sizes
        // leave a tail after the kernel's 32-value steps.
        tch::manual_seed(2);
        for kind in kinds("the_input_gradient_is_exact") {
            let (expected, fused) =
                unfused_and_fused(&case(kind, 3, 5, 7, 10), WeightGradient::Native);
            assert!(
                expected[1].equal(&fused[1]),
                "{kind:?}: {}",
                max_relative(&expected[1], &fused[1])
            );
        }
    }

    #[test]
    fn gradients_flow_only_where_asked() {
        tch::manual_seed(3);
        for kind in kinds("gradients_flow_only_where_asked") {
            let c = case(kind, 2, 4, 8, 6);
            let frozen_w = c.w.detach();
            let frozen_b = c.b.detach();
            let y = conv_leaky(
                &c.x,
                &frozen_w,
                &frozen_b,
                0.2,
                WeightGradient::ByConvolution,
            );
            let gx = Tensor::run_backward(&[&(&y * &c.g).sum(Kind::Float)], &[&c.x], false, false);
            assert_eq!(gx[0].size(), c.x.size());
            assert!(!frozen_w.requires_grad());
        }
    }

    #[test]
    fn a_first_layer_gets_weight_and_bias_gradients_without_an_input_gradient() {
        tch::manual_seed(4);
        for kind in kinds("a_first_layer_gets_weight_and_bias_gradients_without_an_input_gradient")
        {
            let c = case(kind, 4, 3, 8, 12);
            let image = c.x.detach();
            let grads = |y: Tensor| {
                Tensor::run_backward(
                    &[&(&y * &c.g).sum(Kind::Float)],
                    &[&c.w, &c.b],
                    false,
                    false,
                )
            };
            let expected = grads(
                image
                    .conv2d(&c.w, Some(&c.b), [2, 2], [1, 1], [1, 1], 1)
                    .leaky_relu_with_slope(0.2),
            );
            for how in [WeightGradient::Native, WeightGradient::ByConvolution] {
                let fused = grads(conv_leaky(&image, &c.w, &c.b, 0.2, how));
                for (a, b) in expected.iter().zip(&fused) {
                    let (a, b) = (a.to_kind(Kind::Float), b.to_kind(Kind::Float));
                    assert!(
                        max_relative(&a, &b) < 2e-2,
                        "{kind:?} {how:?}: {}",
                        max_relative(&a, &b)
                    );
                }
            }
        }
    }

    #[test]
    #[should_panic(expected = "conv_leaky")]
    fn libtorch_errors_become_panics_with_its_message() {
        let cpu = (Kind::Float, Device::Cpu);
        let x = Tensor::zeros([1, 3, 8, 8], cpu);
        let w = Tensor::zeros([4, 5, 4, 4], cpu); // 5 input channels for a 3-channel image
        let b = Tensor::zeros([4], cpu);
        let _ = conv_leaky(&x, &w, &b, 0.2, WeightGradient::Native);
    }
}
