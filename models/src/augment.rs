//! Augmentation of the discriminator's input pairs, against a discriminator that memorises a small
//! training set (differentiable augmentation, Zhao et al. 2020; Karras et al. 2020).
//!
//! A rank label compares one factor across the two images of a pair. Shifting both images by the same
//! offset moves every object in them equally, so the order of each position factor (and of the light)
//! between the two images is unchanged and the labels stay true. The shift is applied to real and
//! generated pairs alike, in the discriminator's step and in the generator's, so the generator is
//! still pushed towards the unshifted images.

use tch::{Device, Kind, Tensor};

/// Shifts pair i, `(x1[i], x2[i])` (N x C x H x W), by one whole-pixel offset drawn uniformly from
/// [-max_shift, max_shift] along each axis, the same for both images; pixels shifted in from outside
/// repeat the edge (the table, in every scene here). Gradients flow to both inputs. Offsets come from
/// torch's generator, so `tch::manual_seed` makes them repeatable.
pub fn shift_pairs(x1: &Tensor, x2: &Tensor, max_shift: i64) -> (Tensor, Tensor) {
    if max_shift == 0 {
        return (x1.shallow_clone(), x2.shallow_clone());
    }
    let [n, _, h, w] = x1.size()[..] else {
        panic!(
            "shift_pairs takes N x C x H x W images, got {:?}",
            x1.size()
        );
    };
    assert_eq!(
        x1.size(),
        x2.size(),
        "the two sides of a pair differ in shape"
    );
    let device = x1.device();
    let offsets = |shape: [i64; 3]| {
        Tensor::randint_low(-max_shift, max_shift + 1, shape, (Kind::Int64, device))
    };
    let rows = (arange(h, device).view([1, h, 1]) + offsets([n, 1, 1])).clamp(0, h - 1);
    let cols = (arange(w, device).view([1, 1, w]) + offsets([n, 1, 1])).clamp(0, w - 1);
    let batch = arange(n, device).view([n, 1, 1]);
    let shift = |x: &Tensor| {
        x.permute([0, 2, 3, 1])
            .index(&[Some(&batch), Some(&rows), Some(&cols)])
            .permute([0, 3, 1, 2])
            .contiguous()
    };
    (shift(x1), shift(x2))
}

fn arange(n: i64, device: Device) -> Tensor {
    Tensor::arange(n, (Kind::Int64, device))
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Images whose pixel (c, y, x) holds 1000 c + 100 y + x plus a per-image offset, so a shifted copy
    /// shows its offset in every pixel.
    fn coded_images(n: i64, base: f64) -> Tensor {
        let c = Tensor::arange(3, (Kind::Float, Device::Cpu)).view([1, 3, 1, 1]) * 1000.0;
        let y = Tensor::arange(8, (Kind::Float, Device::Cpu)).view([1, 1, 8, 1]) * 100.0;
        let x = Tensor::arange(8, (Kind::Float, Device::Cpu)).view([1, 1, 1, 8]);
        let i = Tensor::arange(n, (Kind::Float, Device::Cpu)).view([n, 1, 1, 1]) * 10_000.0;
        c + y + x + i + base
    }

    #[test]
    fn both_images_of_a_pair_move_by_the_same_offset_within_the_bound() {
        tch::manual_seed(3);
        let n = 64;
        let x1 = coded_images(n, 0.0);
        let x2 = coded_images(n, 0.5);
        let (s1, s2) = shift_pairs(&x1, &x2, 2);
        assert_eq!(s1.size(), x1.size());
        // Same shift on both sides: the difference is the constant 0.5 everywhere.
        assert!((&s2 - &s1 - 0.5).abs().max().double_value(&[]) < 1e-6);
        let mut moved = 0;
        for i in 0..n {
            // An interior pixel (4, 4) of channel 1 reveals the offsets (|offset| <= 2 keeps it inside).
            let v = s1.double_value(&[i, 1, 4, 4]) - 10_000.0 * i as f64 - 1000.0;
            let (dy, dx) = (
                (v / 100.0).round() as i64 - 4,
                (v % 100.0).round() as i64 - 4,
            );
            assert!(
                dy.abs() <= 2 && dx.abs() <= 2,
                "offset ({dy}, {dx}) for pair {i}"
            );
            moved += i64::from(dy != 0 || dx != 0);
            // Every pixel of the image moved by that offset, edges repeated, channels untouched.
            for (y, x) in [(0, 0), (7, 7), (2, 5)] {
                let want = 10_000.0 * i as f64
                    + 2000.0
                    + 100.0 * (y + dy).clamp(0, 7) as f64
                    + (x + dx).clamp(0, 7) as f64;
                assert_eq!(s1.double_value(&[i, 2, y, x]), want);
            }
        }
        assert!(moved > n / 2, "only {moved} of {n} pairs moved");
    }

    #[test]
    fn a_zero_bound_leaves_the_images_alone_and_gradients_flow() {
        let x1 = coded_images(4, 0.0).set_requires_grad(true);
        let x2 = coded_images(4, 1.0);
        let (s1, _) = shift_pairs(&x1, &x2, 0);
        assert!(s1.equal(&x1));
        let (s1, _) = shift_pairs(&x1, &x2, 3);
        s1.sum(Kind::Float).backward();
        // Each output pixel draws on one input pixel, so the gradient sums to the pixel count.
        let total = x1.grad().sum(Kind::Float).double_value(&[]);
        assert_eq!(total, (4 * 3 * 8 * 8) as f64);
    }
}
