"""LIBERO Goal: both cameras rendered by robosuite vs dynamo's SceneRenderer (full and decimated meshes).

    OMP_NUM_THREADS=1 python benchmarks/libero_render.py [--sizes 64 128] [--steps 15] [--renders 30]
        [--png libero_render.png] [--out results.json]

For each image size: (a) robosuite's own rendering -- env steps/s of LIBERO's ``OffScreenRenderEnv`` with both
camera observations vs the same env without cameras, and robosuite's two-camera render alone
(``sim.render`` for each camera); then ``SceneRenderer`` with (b) the full meshes (``decimate=None``), (c) meshes
decimated to a tenth; (d) = (c) with robosuite's 4x multisampling (the default is none), (e) = (d) with
reflections on (the stove's top); otherwise shadows, reflections and skybox off.
"renders/s" counts calls that produce both cameras; "x_robosuite" is renders/s over robosuite's renders/s;
"env_steps_s" is the env stepped without cameras plus one render per step (1 / (1/steps + 1/renders)).
Similarity: mean absolute pixel difference (0-255) per camera between each variant and robosuite's own frames
(flipped the right way up) of the same state. Each timing is the best of two runs. ``--png``: rows robosuite,
(b), (d), (e), (c); columns agentview, wrist; one block per size (64 px shown 2x).
"""

from __future__ import annotations

import argparse
import json
import os
import time

os.environ.setdefault("OMP_NUM_THREADS", "1")
os.environ.setdefault("MUJOCO_GL", "egl")

import numpy as np  # noqa: E402

from dynamo.envs.libero_render import CAMERAS, SceneRenderer  # noqa: E402
from libero.libero import get_libero_path  # noqa: E402
from libero.libero.envs import OffScreenRenderEnv  # noqa: E402

BDDL = os.path.join(get_libero_path("bddl_files"), "libero_goal", "put_the_bowl_on_the_plate.bddl")
VARIANTS = {"full": dict(decimate=None), "decimated_msaa4": dict(decimate=0.1, msaa=4),
            "decimated_msaa4_reflections": dict(decimate=0.1, msaa=4, reflections=True), "decimated": dict(decimate=0.1)}


def best_rate(fn, n: int) -> float:
    fn()
    best = 0.0
    for _ in range(2):
        t0 = time.perf_counter()
        for _ in range(n):
            fn()
        best = max(best, n / (time.perf_counter() - t0))
    return best


def make_env(size: int | None):
    kw = dict(camera_heights=size, camera_widths=size) if size else dict(has_offscreen_renderer=False,
                                                                         use_camera_obs=False)
    env = OffScreenRenderEnv(bddl_file_name=BDDL, hard_reset=False, **kw)
    env.seed(0)
    env.reset()
    for _ in range(5):
        obs, *_ = env.step(np.zeros(7))
    return env, obs


def main():
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--sizes", type=int, nargs="+", default=[64, 128])
    ap.add_argument("--steps", type=int, default=15)
    ap.add_argument("--renders", type=int, default=30)
    ap.add_argument("--png", default=None)
    ap.add_argument("--out", default=None)
    args = ap.parse_args()
    zero = np.zeros(7)

    state_env, _ = make_env(None)
    no_cam = best_rate(lambda: state_env.step(zero), 4 * args.steps)
    state_env.close()
    res = {"env_steps_s_no_camera": round(no_cam, 1)}
    blocks = []
    for S in args.sizes:
        env, obs = make_env(S)
        sim = env.env.sim
        rs_steps = best_rate(lambda: env.step(zero), args.steps)
        rs_render = best_rate(lambda: [sim.render(camera_name=c, width=S, height=S) for c in CAMERAS], args.steps)
        ref = np.stack([obs[f"{c}_image"][::-1] for c in CAMERAS])          # robosuite's, the right way up
        qpos = sim.data.qpos.copy()
        r = {"robosuite": {"env_steps_s": round(rs_steps, 2), "renders_s": round(rs_render, 2)}}
        rows = [ref]
        for name, kw in VARIANTS.items():
            t0 = time.perf_counter()
            sr = SceneRenderer(sim, S, **kw)
            build = time.perf_counter() - t0
            fps = best_rate(lambda: sr.render(qpos), args.renders)
            frames = sr.render(qpos)
            mad = np.abs(frames.astype(np.int16) - ref).mean(axis=(1, 2, 3))
            r[name] = {"renders_s": round(fps, 1), "x_robosuite": round(fps / rs_render, 1),
                       "env_steps_s": round(1 / (1 / no_cam + 1 / fps), 1), "build_s": round(build, 1),
                       "mad": dict(zip(CAMERAS, mad.round(2).tolist()))}
            rows.append(frames)
            if name != "decimated":
                sr.close()
                continue
            # fixtures are placed by model.body_pos at each reset: how far they move, and the pictures' difference
            env.reset()
            stale = sr.render(sim.data.qpos)
            moved = np.abs(sr.model.body_pos - sim.model.body_pos).max()
            sr.sync(sim)
            synced = sr.render(sim.data.qpos)
            r["reset_body_pos_change_m"] = round(float(moved), 4)
            r["reset_unsynced_mad"] = np.abs(stale.astype(np.int16) - synced).mean(axis=(1, 2, 3)).round(2).tolist()
            sr.close()
        res[S] = r
        print(S, json.dumps(r), flush=True)
        block = np.concatenate([np.concatenate(list(f), axis=1) for f in rows], axis=0)
        blocks.append(block.repeat(max(1, 128 // S), 0).repeat(max(1, 128 // S), 1))
        env.close()
    print(json.dumps(res, indent=1))
    if args.out:
        with open(args.out, "w") as f:
            json.dump(res, f, indent=1)
    if args.png:
        import imageio.v3 as iio

        iio.imwrite(args.png, np.concatenate(blocks, axis=1))


if __name__ == "__main__":
    main()
