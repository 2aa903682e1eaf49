"""Franka Kitchen (plain mujoco): env steps/s with and without rendering, and the expert vs a random policy.

    OMP_NUM_THREADS=1 python benchmarks/kitchen_env.py [--steps 150] [--sizes 64 96 128 224]
        [--expert-episodes 0] [--random-episodes 0] [--seed0 0] [--out results.json]

Throughput: the scripted expert drives one env for ``--steps`` steps (resetting when an episode ends) at each
image size; "steps/s" includes physics (40 substeps of 2 ms), the expert's controller and mujoco's offscreen
render of one view (MUJOCO_GL, default egl). The same loop without rendering (``render=False``), and at 96 px
with the arm's full 130k-triangle visual meshes (``light_arm=False``), are measured too. Each figure is the
best of two runs. Prints one JSON object (and writes it to ``--out``); ``ratio_vs_no_render`` is
render steps/s / no-render steps/s.

Policies (state-only, no rendering): the expert on seeds ``seed0 .. seed0+N-1`` (its 4 planned tasks per
seed), and a uniform random policy (the env's action space seeded with the episode seed) over full episodes,
reported with the paper's metric (mean completed tasks, at most 4), the fraction with each number of tasks (``tasks_completed_hist``) and the success rate.
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import time

os.environ.setdefault("OMP_NUM_THREADS", "1")

import numpy as np  # noqa: E402

from dynamo.envs import kitchen as kt  # noqa: E402
from dynamo.envs.episode import run_episode  # noqa: E402
from dynamo.eval.rollout import RandomPolicy  # noqa: E402


def steps_per_s(steps: int, **env_kw) -> float:
    env = kt.make_env(**env_kw)
    ex = kt.make_expert(env)
    best = 0.0
    for rep in range(2):
        obs, _ = env.reset(seed=rep)
        ex.reset()
        t0 = time.perf_counter()
        for _ in range(steps):
            obs, _, term, trunc, _ = env.step(ex.act(obs))
            if term or trunc:
                obs, _ = env.reset(seed=rep + 100)
                ex.reset()
        best = max(best, steps / (time.perf_counter() - t0))
    env.close()
    return best


def evaluate(policy_name: str, seeds: list[int]) -> dict:
    env = kt.make_env(image_size=16, render=False)
    if policy_name == "expert":
        policy = kt.make_expert(env)
    else:
        policy = RandomPolicy()
        policy.bind_env(env)
    per, lengths = [], []
    t0 = time.perf_counter()
    for s in seeds:
        ep = run_episode(env, policy, s, env.max_steps, record=False)     # the one loop (seeds the action space)
        per.append(kt.episode_metrics(ep["infos"]))
        lengths.append(len(ep["infos"]))
    env.close()
    agg = kt.aggregate_metrics(per)
    agg.update(seeds=[seeds[0], seeds[-1]], mean_steps=float(np.mean(lengths)), max_steps=int(max(lengths)),
               wall_s=round(time.perf_counter() - t0, 1))
    if policy_name == "expert":
        agg["failed_seeds"] = [s for s, m in zip(seeds, per) if not m["success"]]
    else:
        agg["completions"] = {s: m["completed"] for s, m in zip(seeds, per) if m["completed"]}
    return agg


def main():
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--steps", type=int, default=150)
    ap.add_argument("--sizes", type=int, nargs="*", default=[64, 96, 128, 224])
    ap.add_argument("--expert-episodes", type=int, default=0)
    ap.add_argument("--random-episodes", type=int, default=0)
    ap.add_argument("--seed0", type=int, default=0)
    ap.add_argument("--out", default=None)
    args = ap.parse_args()

    import mujoco

    out = {"mujoco": mujoco.__version__, "MUJOCO_GL": os.environ.get("MUJOCO_GL"), "cpu": platform.processor(),
           "omp_threads": os.environ.get("OMP_NUM_THREADS"), "steps": args.steps}
    base = steps_per_s(args.steps, image_size=64, render=False)
    out["steps_per_s"] = {"no_render": round(base, 1)}
    out["ratio_vs_no_render"] = {}
    for size in args.sizes:
        r = steps_per_s(args.steps, image_size=size)
        out["steps_per_s"][f"render_{size}"] = round(r, 1)
        out["ratio_vs_no_render"][f"render_{size}"] = round(r / base, 3)
    full = steps_per_s(args.steps, image_size=96, light_arm=False)
    out["steps_per_s"]["render_96_full_arm_meshes"] = round(full, 1)
    out["ratio_vs_no_render"]["render_96_full_arm_meshes"] = round(full / base, 3)
    if args.expert_episodes:
        out["expert"] = evaluate("expert", list(range(args.seed0, args.seed0 + args.expert_episodes)))
    if args.random_episodes:
        out["random"] = evaluate("random", list(range(args.seed0, args.seed0 + args.random_episodes)))
    text = json.dumps(out, indent=1)
    print(text)
    if args.out:
        with open(args.out, "w") as f:
            f.write(text + "\n")


if __name__ == "__main__":
    main()
