//! How the heavy operations run: memory layout and arithmetic precision.
//!
//! tch has no `MemoryFormat` API, but a channels-last tensor is just an NCHW view with NHWC strides, which
//! libtorch's convolutions recognise and route to oneDNN's channels-last kernels. tch's autocast is
//! CUDA-only, so bf16 is done by hand the way CPU autocast does it: convolutions and matrix products take
//! bf16 copies of their inputs and weights (gradients still reach the fp32 master weights through the
//! casts), the activations between stacked convolutions stay bf16, and everything else (dense-layer
//! outputs, BatchNorm, losses, the optimiser) is fp32.

use tch::{Kind, Tensor};

/// Arithmetic of convolutions and dense layers.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, serde::Serialize, serde::Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum Precision {
    #[default]
    #[serde(alias = "F32")]
    F32,
    /// bfloat16 products with fp32 accumulation in oneDNN (AMX on CPUs that have it).
    #[serde(alias = "Bf16")]
    Bf16,
}

impl Precision {
    /// `x` in this precision (no copy for fp32).
    pub fn cast(self, x: &Tensor) -> Tensor {
        match self {
            Precision::F32 => x.shallow_clone(),
            Precision::Bf16 => x.to_kind(Kind::BFloat16),
        }
    }

    /// A result back in fp32.
    pub fn uncast(self, x: Tensor) -> Tensor {
        match self {
            Precision::F32 => x,
            Precision::Bf16 => x.to_kind(Kind::Float),
        }
    }

    /// `x W^T + b` in this precision, result in fp32.
    pub fn linear(self, x: &Tensor, weight: &Tensor, bias: Option<&Tensor>) -> Tensor {
        let bias = bias.map(|b| self.cast(b));
        self.uncast(self.cast(x).linear(&self.cast(weight), bias.as_ref()))
    }
}

/// Keeps freed memory in the process for reuse instead of handing it back to the kernel.
///
/// A training step allocates and frees the same tensors (activations, gradients, temporaries, a few
/// hundred KiB to a few MiB each) every iteration. glibc serves blocks that large with `mmap` and
/// unmaps them on `free`, so every step pays page faults and zeroing for memory it just released:
/// 25% of a batch-256 SAC update in bf16 here (`wsc bench sac`, bench/RESULTS.md). Blocks up to
/// 32 MiB now come from the heap, and the heap is trimmed only when more than 1 GiB lies free at its
/// top. Call it once at start-up, before threads exist; it returns whether glibc took both settings
/// (elsewhere it does nothing and returns false).
pub fn keep_freed_memory() -> bool {
    #[cfg(all(target_os = "linux", target_env = "gnu"))]
    {
        // SAFETY: mallopt only changes allocator parameters; called before other threads allocate.
        unsafe {
            libc::mallopt(libc::M_MMAP_THRESHOLD, 32 << 20) == 1
                && libc::mallopt(libc::M_TRIM_THRESHOLD, 1 << 30) == 1
        }
    }
    #[cfg(not(all(target_os = "linux", target_env = "gnu")))]
    {
        false
    }
}

/// `f` over `images` in batches of 256 along the first dimension, without gradients, concatenated.
/// Encoding a whole dataset at once would hold every activation of every image.
pub fn in_batches(images: &Tensor, f: impl Fn(&Tensor) -> Tensor) -> Tensor {
    tch::no_grad(|| {
        let n = images.size()[0];
        let chunks: Vec<Tensor> = (0..n)
            .step_by(256)
            .map(|start| f(&images.narrow(0, start, (n - start).min(256))))
            .collect();
        Tensor::cat(&chunks, 0)
    })
}

/// The same values, laid out NHWC in memory.
pub fn channels_last(x: &Tensor) -> Tensor {
    x.permute([0, 2, 3, 1]).contiguous().permute([0, 3, 1, 2])
}

#[cfg(test)]
mod tests {
    use super::*;
    use tch::Device;

    #[test]
    fn values_stay_and_strides_become_nhwc() {
        let x = Tensor::rand([2, 3, 4, 5], (Kind::Float, Device::Cpu));
        let y = channels_last(&x);
        assert!(x.equal(&y));
        assert_eq!(y.size(), [2, 3, 4, 5]);
        assert_eq!(y.stride(), [60, 1, 15, 3]);
    }

    #[test]
    fn bf16_products_are_close_and_come_back_as_fp32() {
        let x = Tensor::rand([8, 16], (Kind::Float, Device::Cpu));
        let w = Tensor::rand([4, 16], (Kind::Float, Device::Cpu));
        let exact = Precision::F32.linear(&x, &w, None);
        let approx = Precision::Bf16.linear(&x, &w, None);
        assert_eq!(approx.kind(), Kind::Float);
        assert!(approx.allclose(&exact, 2e-2, 5e-2, false));
    }
}
