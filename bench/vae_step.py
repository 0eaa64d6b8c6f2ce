"""Baseline for `wsc bench vae`: the observation beta-VAE of wsc (models/src/vae.rs) in PyTorch, same
architecture, batch and optimiser, timed per training step. Prints one JSON line."""

import argparse
import json
import time

import torch

from torch_nets import Vae


def main():
    p = argparse.ArgumentParser()
    p.add_argument("--iters", type=int, default=50)
    p.add_argument("--warmup", type=int, default=5)
    p.add_argument("--latents", type=int, default=256)
    p.add_argument("--batch", type=int, default=128)
    p.add_argument("--threads", type=int, default=2)
    a = p.parse_args()
    torch.set_num_threads(a.threads)
    torch.manual_seed(0)
    vae = Vae(a.latents)
    opt = torch.optim.Adam(vae.parameters(), lr=1e-3)
    x = torch.rand(a.batch, 3, 48, 48)

    def step():
        loss = vae.loss(x, 20.0)
        opt.zero_grad()
        loss.backward()
        opt.step()

    for _ in range(a.warmup):
        step()
    start = time.perf_counter()
    for _ in range(a.iters):
        step()
    seconds = time.perf_counter() - start
    print(json.dumps({"iters": a.iters, "ms_per_iter": 1000 * seconds / a.iters, "torch": torch.__version__}))


if __name__ == "__main__":
    main()
