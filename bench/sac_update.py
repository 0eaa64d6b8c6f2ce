"""One SAC update in PyTorch with the networks, batch and optimisers of wsc's learner (models/src/sac.rs):
tanh-Gaussian policy and twin Q, hidden (400, 300), Adam 1e-3, automatic entropy, Polyak 0.001; rlkit's
SACTrainer order: one policy sample, the temperature step, every other loss formed with the networks as they
were (critics against the clipped double-Q soft target), then the policy, critic and target steps. Written
the way a PyTorch user writes it (concatenated inputs, autograd over every parameter). The batch is built
from numpy arrays each update (the baseline's "batch fetch"). Prints one JSON line with ms_per_iter.
"""

import argparse
import copy
import json
import math
import time

import numpy as np
import torch
from torch import nn


def mlp(inputs, hidden, outputs):
    layers, width = [], inputs
    for h in hidden:
        layers += [nn.Linear(width, h), nn.ReLU()]
        width = h
    return nn.Sequential(*layers), nn.Linear(width, outputs)


class Policy(nn.Module):
    def __init__(self, inputs, actions, hidden):
        super().__init__()
        self.trunk, self.mean = mlp(inputs, hidden, actions)
        self.log_std = nn.Linear(hidden[-1], actions)

    def sample(self, x):
        h = self.trunk(x)
        mean, log_std = self.mean(h), self.log_std(h).clamp(-20, 2)
        noise = torch.randn_like(mean)
        action = torch.tanh(mean + noise * log_std.exp())
        gaussian = (-0.5 * noise**2 - log_std - 0.5 * math.log(2 * math.pi)).sum(1, keepdim=True)
        return action, gaussian - torch.log(1 - action**2 + 1e-6).sum(1, keepdim=True)


class Critic(nn.Module):
    def __init__(self, inputs, hidden):
        super().__init__()
        self.trunk, self.out = mlp(inputs, hidden, 1)

    def forward(self, x, a):
        return self.out(self.trunk(torch.cat([x, a], 1)))


def main():
    p = argparse.ArgumentParser()
    p.add_argument("--iters", type=int, default=50)
    p.add_argument("--warmup", type=int, default=5)
    p.add_argument("--batch", type=int, default=1024)
    p.add_argument("--inputs", type=int, default=258)
    p.add_argument("--actions", type=int, default=2)
    p.add_argument("--threads", type=int, default=2)
    a = p.parse_args()
    torch.set_num_threads(a.threads)
    torch.manual_seed(0)
    hidden = (400, 300)
    policy = Policy(a.inputs, a.actions, hidden)
    critics = [Critic(a.inputs + a.actions, hidden) for _ in range(2)]
    targets = [copy.deepcopy(c) for c in critics]
    for t in targets:
        t.requires_grad_(False)
    log_alpha = torch.zeros(1, requires_grad=True)
    opt_pi = torch.optim.Adam(policy.parameters(), lr=1e-3)
    opt_q = [torch.optim.Adam(c.parameters(), lr=1e-3) for c in critics]
    opt_alpha = torch.optim.Adam([log_alpha], lr=1e-3)
    rng = np.random.default_rng(0)
    n = a.batch
    arrays = {
        "latents": rng.standard_normal((n, a.inputs - 2), dtype=np.float32),
        "next_latents": rng.standard_normal((n, a.inputs - 2), dtype=np.float32),
        "goals": rng.random((n, 2), dtype=np.float32),
        "actions": rng.uniform(-1, 1, (n, a.actions)).astype(np.float32),
        "rewards": -rng.random((n, 1), dtype=np.float32),
    }

    def update():
        b = {k: torch.from_numpy(v) for k, v in arrays.items()}
        x = torch.cat([b["latents"], b["goals"]], 1)
        x2 = torch.cat([b["next_latents"], b["goals"]], 1)
        act, log_pi = policy.sample(x)
        alpha_loss = -(log_alpha * (log_pi.detach() + (-a.actions))).mean()
        opt_alpha.zero_grad()
        alpha_loss.backward()
        opt_alpha.step()
        alpha = log_alpha.detach().exp()
        with torch.no_grad():
            a2, log_pi2 = policy.sample(x2)
            q2 = torch.min(targets[0](x2, a2), targets[1](x2, a2)) - alpha * log_pi2
            target = b["rewards"] + 0.99 * q2
        q_losses = [((c(x, b["actions"]) - target) ** 2).mean() for c in critics]
        q = torch.min(critics[0](x, act), critics[1](x, act))
        policy_loss = (alpha * log_pi - q).mean()
        opt_pi.zero_grad()
        policy_loss.backward()
        opt_pi.step()
        for loss, o in zip(q_losses, opt_q):
            o.zero_grad()
            loss.backward()
            o.step()
        with torch.no_grad():
            for t, c in zip(targets, critics):
                for pt, pc in zip(t.parameters(), c.parameters()):
                    pt.mul_(0.999).add_(pc, alpha=0.001)

    for _ in range(a.warmup):
        update()
    start = time.perf_counter()
    for _ in range(a.iters):
        update()
    seconds = time.perf_counter() - start
    print(json.dumps({"iters": a.iters, "ms_per_iter": 1000 * seconds / a.iters, "torch": torch.__version__}))


if __name__ == "__main__":
    main()
