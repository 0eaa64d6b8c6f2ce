"""Baseline for `wsc bench e2e`: the whole WSC training loop in one Python process, written the way a
PyTorch user writes it (as rlkit does): act, step, render, encode, store, sample, relabel and update, one
after the other.

Each env step samples an action from the tanh-Gaussian policy on (VAE mean of the frame, goal), does one
control step as bench/env_step.py does, renders the new frame and encodes it with the observation VAE
(its mean, the observation latent) and the disentangled encoder e(s) (its mean on the factors of interest,
the achieved goal), and stores the transition in a preallocated numpy ring buffer. Once the buffer holds
`--warmup` transitions, every env step is followed by `--updates-per-step` SAC updates as in
bench/sac_update.py, on batches drawn uniformly and relabelled as wsc's replay does (rollout goal, a
fresh goal from Uniform[0, 1]^|I|, or a future achieved goal of the same episode). The networks keep
their random weights: the figures are speeds, and the work per step does not depend on the values.

After the warm-up and `--settle-s` seconds, env steps and updates are counted over a window of
`--seconds`. `wsc bench e2e` writes the XML and the start state as `wsc bench env` does and runs this
script; it prints one JSON line.
"""

import argparse
import json
import os
import sys
import time

os.environ.setdefault("MUJOCO_GL", "egl")
import mujoco  # noqa: E402
import numpy as np  # noqa: E402
import torch  # noqa: E402

from torch_nets import Encoder, Sac, Vae  # noqa: E402


class Env:
    """One control step as in bench/env_step.py: mocap move, gripper servos, substeps, render, factors."""

    def __init__(self, a):
        self.m = m = mujoco.MjModel.from_xml_path(a.xml)
        self.d = mujoco.MjData(m)
        self.renderer = mujoco.Renderer(m, 48, 48)
        self.camera = mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_CAMERA, "view")
        names = [mujoco.mj_id2name(m, mujoco.mjtObj.mjOBJ_BODY, i) for i in range(m.nbody)]
        self.tracked = [
            i for i, n in enumerate(names) if n == "hand" or (n or "").startswith("puck") or n == "obj"
        ]
        hinge = mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_JOINT, "hinge")
        self.hinge_adr = m.jnt_qposadr[hinge] if hinge >= 0 else None
        self.lo = np.array(a.box[0::2])
        self.hi = np.array(a.box[1::2])
        self.axes = a.action_axes
        self.scale = a.scale
        self.substeps = a.substeps
        self.gripper_travel = m.actuator_ctrlrange[0][1] if m.nu else 0.0
        with open(a.state) as f:
            self.state = json.load(f)
        self.mocap = None

    def reset(self):
        m, d = self.m, self.d
        # Clears time and the solver's warm start left by the previous episode.
        mujoco.mj_resetData(m, d)
        d.qpos[:] = self.state["qpos"]
        d.qvel[:] = self.state["qvel"]
        d.ctrl[:] = self.state["ctrl"]
        d.mocap_pos[0] = self.state["mocap_pos"]
        mujoco.mj_forward(m, d)
        self.mocap = d.mocap_pos[0].copy()
        return self.observe()

    def step(self, action):
        m, d = self.m, self.d
        action = np.clip(action, -1.0, 1.0)
        delta = np.zeros(3)
        for value, axis in zip(action, self.axes):
            if axis == "g":
                d.ctrl[:] = self.gripper_travel * (value + 1.0) / 2.0
            else:
                delta["xyz".index(axis)] = value * self.scale
        self.mocap = np.clip(self.mocap + delta, self.lo, self.hi)
        d.mocap_pos[0] = self.mocap
        for _ in range(self.substeps):
            mujoco.mj_step(m, d)
        mujoco.mj_kinematics(m, d)
        return self.observe()

    def observe(self):
        self.renderer.update_scene(self.d, camera=self.camera)
        image = self.renderer.render()
        factors = [self.d.xpos[i].copy() for i in self.tracked]
        if self.hinge_adr is not None:
            factors.append(self.d.qpos[self.hinge_adr])
        return image, factors


class Replay:
    """A preallocated ring buffer of transitions with wsc's relabelling at sample time."""

    def __init__(self, capacity, latents, actions, goal_dim, horizon, rollout, prior, rng):
        self.capacity, self.horizon, self.goal_dim = capacity, horizon, goal_dim
        self.rollout, self.prior, self.rng = rollout, prior, rng
        self.latents = np.zeros((capacity, latents), np.float32)
        self.next_latents = np.zeros((capacity, latents), np.float32)
        self.actions = np.zeros((capacity, actions), np.float32)
        self.achieved_next = np.zeros((capacity, goal_dim), np.float32)
        self.goals = np.zeros((capacity, goal_dim), np.float32)
        self.episode = np.zeros(capacity, np.int64)
        self.step = np.zeros(capacity, np.int64)
        self.size = 0
        self.next = 0
        self.last_episode = -1
        self.last_step = -1

    def add(self, latent, action, next_latent, achieved_next, goal, episode, step):
        i = self.next
        self.latents[i] = latent
        self.actions[i] = action
        self.next_latents[i] = next_latent
        self.achieved_next[i] = achieved_next
        self.goals[i] = goal
        self.episode[i] = episode
        self.step[i] = step
        self.last_episode, self.last_step = episode, step
        self.next = (i + 1) % self.capacity
        self.size = min(self.size + 1, self.capacity)

    def sample(self, n):
        rng = self.rng
        idx = rng.integers(0, self.size, n)
        goals = self.goals[idx]
        u = rng.random(n)
        prior = (u >= self.rollout) & (u < self.rollout + self.prior)
        future = u >= self.rollout + self.prior
        goals[prior] = rng.random((int(prior.sum()), self.goal_dim), dtype=np.float32)
        # A uniformly chosen transition k in t..last of the same episode; its achieved next goal is
        # e_I(s_{k+1}) with k+1 in t+1..T. Episodes are stored contiguously and overwritten oldest
        # first, so while step t of an episode is stored, all its later stored steps are as well.
        t = self.step[idx]
        last = np.where(self.episode[idx] == self.last_episode, self.last_step, self.horizon - 1)
        k = t + (rng.random(n) * (last - t + 1)).astype(np.int64)
        goals[future] = self.achieved_next[((idx + k - t) % self.capacity)[future]]
        rewards = -np.linalg.norm(self.achieved_next[idx] - goals, axis=1, keepdims=True)
        return {
            "latents": self.latents[idx],
            "next_latents": self.next_latents[idx],
            "goals": goals,
            "actions": self.actions[idx],
            "rewards": rewards.astype(np.float32),
        }


def main():
    p = argparse.ArgumentParser()
    p.add_argument("--xml", required=True)
    p.add_argument("--state", required=True, help="JSON with qpos, qvel, mocap_pos, ctrl to start from")
    p.add_argument("--substeps", type=int, default=50)
    p.add_argument("--scale", type=float, default=0.02)
    p.add_argument("--box", type=float, nargs=6, required=True, help="xmin xmax ymin ymax zmin zmax")
    p.add_argument("--action-axes", required=True, help="mocap axis per action entry, g for gripper, e.g. xy")
    p.add_argument("--horizon", type=int, default=50)
    p.add_argument("--latents", type=int, default=256)
    p.add_argument("--factors", type=int, default=4, help="outputs of the disentangled encoder (K)")
    p.add_argument("--interest", default="2,3", help="encoder outputs that form the goal (I), e.g. 2,3")
    p.add_argument("--capacity", type=int, default=100000)
    p.add_argument("--warmup", type=int, default=1000, help="stored transitions before the first update")
    p.add_argument("--updates-per-step", type=int, default=1)
    p.add_argument("--batch", type=int, default=256)
    p.add_argument("--rollout-fraction", type=float, default=0.2)
    p.add_argument("--prior-fraction", type=float, default=0.5)
    p.add_argument("--settle-s", type=float, default=20.0)
    p.add_argument("--seconds", type=float, default=60.0)
    p.add_argument("--threads", type=int, default=os.cpu_count())
    a = p.parse_args()
    interest = [int(i) for i in a.interest.split(",")]
    if a.capacity < a.horizon or a.warmup < 1 or a.warmup > a.capacity:
        p.error("need horizon <= capacity and 1 <= warmup <= capacity")
    if not interest or any(i < 0 or i >= a.factors for i in interest):
        p.error(f"--interest {a.interest} must name encoder outputs 0 to {a.factors - 1}")
    torch.set_num_threads(a.threads)
    torch.manual_seed(0)
    rng = np.random.default_rng(0)

    goal_dim, action_dim = len(interest), len(a.action_axes)
    inputs = a.latents + goal_dim
    vae, encoder = Vae(a.latents).eval(), Encoder(a.factors).eval()
    sac = Sac(inputs, action_dim)
    replay = Replay(
        a.capacity, a.latents, action_dim, goal_dim, a.horizon, a.rollout_fraction, a.prior_fraction, rng
    )
    # The renderer comes after the optimisers (in Sac): Adam's constructor imports triton, and loading triton's
    # library once Mesa's EGL driver is in the process segfaults.
    env = Env(a)

    def encode(image):
        x = torch.from_numpy(image).permute(2, 0, 1).unsqueeze(0).float().div_(255.0)
        with torch.no_grad():
            latent = vae.mean(x)[0].numpy()
            achieved = encoder(x)[0][0, interest].numpy()
        return latent, achieved

    def sample_action(latent, goal):
        x = torch.from_numpy(np.concatenate([latent, goal])).unsqueeze(0)
        with torch.no_grad():
            return sac.policy.sample(x)[0][0].numpy()

    def update():
        sac.update({k: torch.from_numpy(v) for k, v in replay.sample(a.batch).items()})

    episode, step = 0, 0
    goal = rng.random(goal_dim, dtype=np.float32)
    latent, _ = encode(env.reset()[0])
    env_steps = updates = 0
    settle_until = window_start = None
    while True:
        if step == a.horizon:
            episode, step = episode + 1, 0
            goal = rng.random(goal_dim, dtype=np.float32)
            latent, _ = encode(env.reset()[0])
        action = sample_action(latent, goal)
        next_latent, achieved_next = encode(env.step(action)[0])
        replay.add(latent, action, next_latent, achieved_next, goal, episode, step)
        latent, step = next_latent, step + 1
        env_steps += 1
        if replay.size >= a.warmup:
            for _ in range(a.updates_per_step):
                update()
                updates += 1
        now = time.perf_counter()
        if settle_until is None and replay.size >= a.warmup:
            settle_until = now + a.settle_s
            print(f"warm-up done: {replay.size} transitions; settling {a.settle_s} s", file=sys.stderr)
        elif window_start is None and settle_until is not None and now >= settle_until:
            window_start, steps0, updates0 = now, env_steps, updates
            print(f"window started: measuring {a.seconds} s", file=sys.stderr)
        elif window_start is not None and now - window_start >= a.seconds:
            break
    seconds = now - window_start
    steps, n_updates = env_steps - steps0, updates - updates0
    print(
        json.dumps(
            {
                "env_steps_per_s": steps / seconds,
                "updates_per_s": n_updates / seconds,
                "env_steps": steps,
                "updates": n_updates,
                "seconds": seconds,
                "threads": a.threads,
                "batch": a.batch,
                "torch": torch.__version__,
            }
        )
    )


if __name__ == "__main__":
    main()
