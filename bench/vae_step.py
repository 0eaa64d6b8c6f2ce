"""Baseline for `wsc bench vae`: the observation beta-VAE of wsc (models/src/vae.rs) in PyTorch, same
architecture, batch and optimiser, timed per training step. Prints one JSON line."""

import argparse
import json
import math
import time

import torch
from torch import nn


class Vae(nn.Module):
    def __init__(self, latents):
        super().__init__()
        self.enc = nn.Sequential(nn.Conv2d(3, 16, 5, 3), nn.ReLU(), nn.Conv2d(16, 32, 3, 2), nn.ReLU(),
                                 nn.Conv2d(32, 64, 3, 2), nn.ReLU(), nn.Flatten(), nn.Linear(576, 576))
        self.mu, self.logvar = nn.Linear(576, latents), nn.Linear(576, latents)
        self.fc = nn.Linear(latents, 576)
        self.dec = nn.Sequential(nn.ConvTranspose2d(64, 32, 3, 2), nn.ReLU(), nn.ConvTranspose2d(32, 16, 3, 2),
                                 nn.ReLU(), nn.ConvTranspose2d(16, 3, 6, 3))

    def loss(self, x, beta):
        h = self.enc(x)
        mu, logvar = self.mu(h), self.logvar(h).abs() + math.log(1e-3)
        z = mu + torch.randn_like(mu) * (0.5 * logvar).exp()
        logits = self.dec(torch.relu(self.fc(z)).view(-1, 64, 3, 3))
        kl = 0.5 * (logvar.exp() + mu ** 2 - 1 - logvar).sum(1).mean()
        recon = nn.functional.binary_cross_entropy_with_logits(logits, x, reduction="sum") / x.shape[0]
        return recon + beta * kl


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
