"""How much of a rank-pairing iteration the convolutions alone cost, in PyTorch (bench/RESULTS.md).

The networks' 4x4 stride-2 convolutions on the batches of one iteration (discriminator: 256 images in
step A, 128 in step B; encoder: 64), bf16 or fp32, channels-last, with no activations, normalisation
or optimiser. Then per discriminator layer over 256 images: forward, backward-data and backward-weights
separately, and the weight gradient formed as im2col + one matmul instead.

    python bench/disentangle_convs.py [--threads 2] [--reps 10]
"""

import argparse
import time

import torch
import torch.nn.functional as F

DISCRIMINATOR = [64, 64, 128, 128]
ENCODER = [32, 32, 64, 64]


def ms(f, reps):
    for _ in range(3):
        f()
    start = time.perf_counter()
    for _ in range(reps):
        f()
    return (time.perf_counter() - start) * 1000 / reps


def conv_chain(channels, batch, dtype, input_grad):
    """Forward + backward through the stack; weight gradients always, the image's only if asked."""
    weights, inputs = [], 3
    for c in channels:
        w = torch.randn(c, inputs, 4, 4, dtype=dtype).to(memory_format=torch.channels_last)
        weights.append(w.requires_grad_())
        inputs = c
    x = torch.rand(batch, 3, 48, 48, dtype=dtype).to(memory_format=torch.channels_last)
    x.requires_grad_(input_grad)

    def run():
        h = x
        for w in weights:
            h = F.conv2d(h, w, stride=2, padding=1)
        h.sum().backward()

    return run


def im2col(x):
    """NHWC patches of a 4x4 stride-2 SAME conv, one row per output pixel, (kh, kw, c) innermost."""
    n, cin = x.shape[0], x.shape[1]
    padded = F.pad(x.permute(0, 2, 3, 1), (0, 0, 1, 1, 1, 1))
    patches = padded.unfold(1, 4, 2).unfold(2, 4, 2).permute(0, 1, 2, 4, 5, 3)
    out = patches.shape[1]
    return patches.reshape(n * out * out, 16 * cin)


def weight_grad_im2col(x, g, cout):
    """dW as one matmul over the patches."""
    cin = x.shape[1]
    grads = g.permute(0, 2, 3, 1).reshape(-1, cout)
    return (grads.t() @ im2col(x)).view(cout, 4, 4, cin).permute(0, 3, 1, 2)


def main():
    parser = argparse.ArgumentParser()
    parser.add_argument("--threads", type=int, default=2)
    parser.add_argument("--reps", type=int, default=10)
    args = parser.parse_args()
    torch.set_num_threads(args.threads)
    torch.manual_seed(0)

    for dtype in (torch.bfloat16, torch.float32):
        name = str(dtype).removeprefix("torch.")
        chains = [
            ("discriminator, step A (256 images)", DISCRIMINATOR, 256, False),
            ("discriminator, step B (128 images, input gradient)", DISCRIMINATOR, 128, True),
            ("encoder (64 images)", ENCODER, 64, False),
        ]
        for label, channels, batch, input_grad in chains:
            t = ms(conv_chain(channels, batch, dtype, input_grad), args.reps)
            print(f"{name} {label}: {t:.1f} ms")

    print(
        "discriminator layers over 256 images, bf16 (ms): forward, backward-data, backward-weights,"
        " im2col+matmul weights, the matmul alone (GFLOP/s)"
    )
    inputs, size = 3, 48
    for cout in DISCRIMINATOR:
        x = torch.rand(256, inputs, size, size, dtype=torch.bfloat16).to(memory_format=torch.channels_last)
        w = torch.randn(cout, inputs, 4, 4, dtype=torch.bfloat16).to(memory_format=torch.channels_last)
        y = F.conv2d(x, w, stride=2, padding=1)
        g = torch.randn_like(y)

        def backward(mask):
            return torch.ops.aten.convolution_backward(
                g, x, w, None, [2, 2], [1, 1], [1, 1], False, [0, 0], 1, mask
            )

        cols = im2col(x)
        grads = g.permute(0, 2, 3, 1).reshape(-1, cout)
        exact = backward([False, True, False])[1].float()
        mine = weight_grad_im2col(x, g, cout).float()
        error = ((exact - mine).abs().max() / exact.abs().max()).item()
        times = [
            ms(lambda: F.conv2d(x, w, stride=2, padding=1), args.reps),
            ms(lambda: backward([True, False, False]), args.reps),
            ms(lambda: backward([False, True, True]), args.reps),
            ms(lambda: weight_grad_im2col(x, g, cout), args.reps),
            ms(lambda: grads.t() @ cols, args.reps),
        ]
        gflops = 2 * cols.shape[0] * cols.shape[1] * cout / times[-1] / 1e6
        print(
            f"  {inputs:>3} -> {cout:>3} at {size}x{size}: "
            + "  ".join(f"{t:6.2f}" for t in times)
            + f" ({gflops:.0f})   (im2col relative error {error:.1e})"
        )
        inputs, size = cout, size // 2


if __name__ == "__main__":
    main()
