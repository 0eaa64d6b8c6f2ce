"""Baseline for `wsc bench disentangle`: the rank-pairing networks of wsc (models/src/rank_pairing.rs) in
PyTorch, with the same batch, losses and optimiser, timed per iteration (discriminator + encoder step on 64
real and 64 fake pairs, then a generator step). Prints one JSON line.

Spectral norm is torch's own parametrisation (one power iteration per training forward, as in wsc).
"""

import argparse
import json
import time

import torch
from torch import nn
from torch.nn.utils.parametrizations import spectral_norm

from torch_nets import LEAK, Encoder, conv_stack


class Discriminator(nn.Module):
    def __init__(self, labelled):
        super().__init__()
        layers = [conv_stack([64, 64, 128, 128])]
        cin = 1152
        for _ in range(3):
            layers += [spectral_norm(nn.Linear(cin, 256)), nn.LeakyReLU(LEAK)]
            cin = 256
        layers.append(spectral_norm(nn.Linear(256, 1 + labelled, bias=False)))
        self.body = nn.Sequential(*layers)
        self.labelled = labelled

    def forward(self, x1, x2, y):
        n = x1.shape[0]
        s = self.body(torch.cat([x1, x2], 0))
        s1, s2 = s[:n], s[n:]
        ranked = ((2 * y - 1) * (s1[:, 1:] - s2[:, 1:])).sum(1)
        return s1[:, 0] + s2[:, 0] + ranked


class Generator(nn.Module):
    def __init__(self, k):
        super().__init__()
        self.fc = nn.Sequential(nn.Linear(k, 128), nn.ReLU(), nn.BatchNorm1d(128), nn.Linear(128, 576), nn.ReLU(),
                                nn.BatchNorm1d(576))
        self.deconv = nn.Sequential(
            nn.ConvTranspose2d(64, 32, 3, 2, 1, 1), nn.LeakyReLU(LEAK), nn.BatchNorm2d(32),
            nn.ConvTranspose2d(32, 16, 3, 2, 1, 1), nn.LeakyReLU(LEAK), nn.BatchNorm2d(16),
            nn.ConvTranspose2d(16, 3, 6, 4, 1, 0), nn.Sigmoid())

    def forward(self, z):
        return self.deconv(self.fc(z).view(-1, 64, 3, 3))


def main():
    p = argparse.ArgumentParser()
    p.add_argument("--iters", type=int, default=30)
    p.add_argument("--warmup", type=int, default=5)
    p.add_argument("--factors", type=int, default=4)
    p.add_argument("--threads", type=int, default=2)
    a = p.parse_args()
    torch.set_num_threads(a.threads)
    torch.manual_seed(0)
    k, batch = a.factors, 64
    g, d, e = Generator(k), Discriminator(k), Encoder(k)
    adam = lambda m: torch.optim.Adam(m.parameters(), lr=1e-3, betas=(0.5, 0.999))
    og, od, oe = adam(g), adam(d), adam(e)
    bce = nn.functional.binary_cross_entropy_with_logits
    x1, x2 = torch.rand(batch, 3, 48, 48), torch.rand(batch, 3, 48, 48)
    y = torch.rand(batch, k).round()

    def fake():
        z1, z2 = torch.randn(batch, k), torch.randn(batch, k)
        return z1, z2, (z1 < z2).float()

    def step():
        z1, z2, yf = fake()
        f1, f2 = g(z1).detach(), g(z2).detach()
        logits = torch.cat([d(x1, x2, y), d(f1, f2, yf)])
        targets = torch.cat([torch.ones(batch), torch.zeros(batch)])
        loss_d = bce(logits, targets)
        mean, std = e(f1)
        loss_e = (0.5 * ((z1 - mean) / std) ** 2 + std.log() + 0.9189385332046727).sum(1).mean()
        od.zero_grad(); loss_d.backward(); od.step()
        oe.zero_grad(); loss_e.backward(); oe.step()
        z1, z2, yf = fake()
        loss_g = bce(d(g(z1), g(z2), yf), torch.ones(batch))
        og.zero_grad(); loss_g.backward(); og.step()

    for _ in range(a.warmup):
        step()
    start = time.perf_counter()
    for _ in range(a.iters):
        step()
    seconds = time.perf_counter() - start
    print(json.dumps({"iters": a.iters, "ms_per_iter": 1000 * seconds / a.iters, "torch": torch.__version__}))


if __name__ == "__main__":
    main()
