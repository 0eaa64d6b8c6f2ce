"""The floor under one SAC update of `wsc bench sac`: its matrix products alone, timed with torch.

The shapes are those of one update at batch B with 256 + 2 inputs and hidden layers (400, 300) (push1's
policy and twin critics): the forward passes of the policy on s and s', of both target critics, of both
critics on (s, a) and of both critics' upper layers on (s, pi(s)); the weight and activation gradients
the backward pass forms. The output layers (2 or 1 columns wide) are left out. Nothing else of the update
is run, so the time is what the arithmetic costs at torch's BLAS speed on this CPU.

Usage: python bench/sac_products.py [--threads N] [--batch B] [--dtype float32|bfloat16]; prints one JSON
line. bfloat16 runs every product in bf16 (fp32 accumulation inside the kernels), a floor for
`precision = "bf16"`, which keeps the output layers, losses and optimiser in fp32.
"""

import argparse
import json
import time

import torch


def shapes(b):
    """(m, k, n) of every product [m, k] x [k, n] of one update."""
    out = []

    def forward(inputs):
        out.extend([(b, inputs, 400), (b, 400, 300)])

    def weight_grads(inputs):
        out.extend([(400, b, inputs), (300, b, 400)])

    forward(258)  # policy on s
    forward(258)  # policy on s'
    forward(260)  # target critic 1 on (s', a')
    forward(260)  # target critic 2
    forward(260)  # critic 1 on (s, a)
    forward(260)  # critic 2
    out.extend([(b, 400, 300), (b, 400, 300)])  # both critics' second layer on (s, pi(s))
    weight_grads(258)  # policy
    out.append((b, 300, 400))  # policy: gradient into its first hidden layer
    for _ in range(2):  # critics on (s, a)
        weight_grads(260)
        out.append((b, 300, 400))
    # Both critics on (s, pi(s)): activation gradients down to the actions.
    out.extend([(b, 300, 400), (b, 300, 400), (b, 400, 2), (b, 400, 2)])
    return out


def main():
    parser = argparse.ArgumentParser()
    parser.add_argument("--threads", type=int, default=1)
    parser.add_argument("--batch", type=int, default=256)
    parser.add_argument("--iters", type=int, default=100)
    parser.add_argument("--dtype", choices=["float32", "bfloat16"], default="float32")
    args = parser.parse_args()
    torch.set_num_threads(args.threads)
    dtype = getattr(torch, args.dtype)
    products = [(torch.randn(m, k, dtype=dtype), torch.randn(k, n, dtype=dtype)) for m, k, n in shapes(args.batch)]
    flop = sum(2 * a.shape[0] * a.shape[1] * b.shape[1] for a, b in products)
    for _ in range(20):
        for a, b in products:
            torch.mm(a, b)
    start = time.perf_counter()
    for _ in range(args.iters):
        for a, b in products:
            torch.mm(a, b)
    seconds = (time.perf_counter() - start) / args.iters
    print(json.dumps({
        "products": len(products),
        "gflop": flop / 1e9,
        "ms_per_update": seconds * 1e3,
        "gflop_per_s": flop / seconds / 1e9,
        "threads": torch.get_num_threads(),
        "dtype": args.dtype,
        "torch": torch.__version__,
    }))


if __name__ == "__main__":
    main()
