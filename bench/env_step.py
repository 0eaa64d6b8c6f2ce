"""Baseline for `wsc bench env`: the same MJCF stepped and rendered by the official `mujoco` Python package.

One control step is what wsc's Rust environment does per step: move the mocap target by clip(a)*scale
(clipped to the hand box), set the gripper servos when there are any, run the physics substeps, recompute
positions (mj_kinematics), render 48x48 RGB from the `view` camera, and read the factors (hand, objects,
door hinge). `wsc bench env` writes the XML, the state after reset and the action sequence (the same ones the Rust side
uses)
and runs this script; it prints one JSON line.

The substeps are a Python loop over mj_step, as in the reference implementation (mujoco-py's
`do_simulation` steps `frame_skip` times from Python).
"""

import argparse
import json
import os
import time

os.environ.setdefault("MUJOCO_GL", "egl")
import mujoco  # noqa: E402
import numpy as np  # noqa: E402


def main():
    p = argparse.ArgumentParser()
    p.add_argument("--xml", required=True)
    p.add_argument("--actions", required=True, help="raw little-endian float32, (warmup + steps) x action dim")
    p.add_argument("--state", required=True, help="JSON with qpos, qvel, mocap_pos, ctrl to start from")
    p.add_argument("--steps", type=int, required=True)
    p.add_argument("--warmup", type=int, default=20)
    p.add_argument("--substeps", type=int, default=50)
    p.add_argument("--scale", type=float, default=0.02)
    p.add_argument("--box", type=float, nargs=6, required=True, help="xmin xmax ymin ymax zmin zmax")
    p.add_argument("--action-axes", required=True, help="mocap axis per action entry, g for gripper, e.g. xy or yzg")
    a = p.parse_args()

    m = mujoco.MjModel.from_xml_path(a.xml)
    d = mujoco.MjData(m)
    renderer = mujoco.Renderer(m, 48, 48)
    camera = mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_CAMERA, "view")
    names = [mujoco.mj_id2name(m, mujoco.mjtObj.mjOBJ_BODY, i) for i in range(m.nbody)]
    tracked = [i for i, n in enumerate(names) if n == "hand" or (n or "").startswith("puck") or n == "obj"]
    hinge = mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_JOINT, "hinge")
    hinge_adr = m.jnt_qposadr[hinge] if hinge >= 0 else None
    lo = np.array(a.box[0::2])
    hi = np.array(a.box[1::2])
    axis_of = {"x": 0, "y": 1, "z": 2}
    with open(a.state) as f:
        state = json.load(f)
    d.qpos[:] = state["qpos"]
    d.qvel[:] = state["qvel"]
    d.ctrl[:] = state["ctrl"]
    d.mocap_pos[0] = state["mocap_pos"]
    mujoco.mj_forward(m, d)
    mocap = d.mocap_pos[0].copy()
    actions = np.fromfile(a.actions, dtype="<f4").reshape(a.steps + a.warmup, len(a.action_axes))
    gripper_travel = m.actuator_ctrlrange[0][1] if m.nu else 0.0

    def step(action):
        nonlocal mocap
        action = np.clip(action, -1.0, 1.0)
        delta = np.zeros(3)
        for value, axis in zip(action, a.action_axes):
            if axis == "g":
                d.ctrl[:] = gripper_travel * (value + 1.0) / 2.0
            else:
                delta[axis_of[axis]] = value * a.scale
        mocap = np.clip(mocap + delta, lo, hi)
        d.mocap_pos[0] = mocap
        for _ in range(a.substeps):
            mujoco.mj_step(m, d)
        mujoco.mj_kinematics(m, d)
        renderer.update_scene(d, camera=camera)
        image = renderer.render()
        factors = [d.xpos[i].copy() for i in tracked]
        if hinge_adr is not None:
            factors.append(d.qpos[hinge_adr])
        return image, factors

    for i in range(a.warmup):
        step(actions[i])
    start = time.perf_counter()
    for i in range(a.warmup, a.warmup + a.steps):
        step(actions[i])
    seconds = time.perf_counter() - start
    print(json.dumps({"steps": a.steps, "seconds": seconds, "ms_per_step": 1000.0 * seconds / a.steps,
                      "mujoco": mujoco.__version__}))


if __name__ == "__main__":
    main()
