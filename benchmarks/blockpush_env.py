"""Block Pushing (pybullet): env steps/s with both camera views rendered, and the oracle vs a random policy.

    OMP_NUM_THREADS=1 python benchmarks/blockpush_env.py [--steps 100 --episodes 50]

Throughput: the oracle drives one env for ``--steps`` steps (resetting when an episode ends) at each image
size; "steps/s" includes physics (12 substeps at 120 Hz, IK), the oracle and TinyRenderer drawing both 
views. The same loop without rendering, and at 96 px with the arm's full visual meshes (``light_arm=False``),
are printed for comparison. Each figure is the best of two runs.

Policies: seeds 0 .. N-1, state-only (no rendering), through the one episode loop (dynamo.envs.episode): the
oracle in the mode ``MODES[seed % 4]`` and a uniform random policy (the env's action space seeded with the
episode seed, as ``dynamo eval`` does),
reported with the paper's metric (mean blocks in target, 0-2) and the fractions with >= 1 and with 2.
"""

from __future__ import annotations

import argparse
import collections
import os
import time

os.environ.setdefault("OMP_NUM_THREADS", "1")

import numpy as np  # noqa: E402

from dynamo.envs import blockpush as bp  # noqa: E402
from dynamo.envs.episode import run_episode  # noqa: E402
from dynamo.eval.rollout import RandomPolicy  # noqa: E402


def steps_per_s(steps: int, **env_kw) -> float:
    best = 0.0
    env = bp.make_env(**env_kw)
    ex = bp.make_expert(env)
    for _ in range(2):
        obs, _ = env.reset(seed=0)
        ex.reset()
        t0 = time.perf_counter()
        for _ in range(steps):
            obs, _, term, trunc, _ = env.step(ex.act(obs))
            if term or trunc:
                obs, _ = env.reset(seed=1)
                ex.reset()
        best = max(best, steps / (time.perf_counter() - t0))
    env.close()
    return best


def policies(n: int) -> None:
    env = bp.make_env(image_size=32, render=False)
    random = RandomPolicy()
    random.bind_env(env)
    rows = {}
    for name, policy in (("oracle", bp.make_expert(env)), ("random", random)):
        per, modes, lengths = [], collections.Counter(), []
        t0 = time.perf_counter()
        for s in range(n):
            # the one episode loop: the oracle takes its mode from the reset seed, the action space is seeded with it
            ep = run_episode(env, policy, s, env.cfg.max_steps, record=False)
            if name == "oracle":
                modes["-".join(policy.mode)] += 1
            per.append(bp.episode_metrics(ep["infos"]))
            lengths.append(len(ep["infos"]))
        agg = bp.aggregate_metrics(per)
        rows[name] = agg
        print(f"{name:7s} blocks_in_target_mean {agg['blocks_in_target_mean']:.3f}  p1 {agg['p1']:.2f}"
              f"  p2 {agg['p2']:.2f}  episodes {agg['episodes']}  mean steps {np.mean(lengths):.1f} (max {max(lengths)})"
              f"  [{time.perf_counter() - t0:.0f} s]")
        if modes:
            print(f"        modes: {dict(modes)}")
    env.close()


def main():
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--steps", type=int, default=100)
    ap.add_argument("--episodes", type=int, default=50)
    ap.add_argument("--skip-policies", action="store_true")
    args = ap.parse_args()

    print(f"env steps/s (oracle driving, {args.steps} steps, best of 2)")
    base = steps_per_s(args.steps, image_size=96, render=False)
    print(f"  no rendering         {base:7.1f}")
    rates = {}
    for size in (96, 224):
        rates[size] = steps_per_s(args.steps, image_size=size)
        print(f"  2 views at {size:3d} px    {rates[size]:7.1f}   ({rates[size] / base:.2f}x of no rendering)")
    full = steps_per_s(args.steps, image_size=96, light_arm=False)
    print(f"  2 views at  96 px, full arm meshes {full:7.1f}   (light meshes are {rates[96] / full:.1f}x faster)")
    print(f"  224 px / 96 px rate: {rates[224] / rates[96]:.2f}")
    if not args.skip_policies:
        print(f"\npolicies over seeds 0..{args.episodes - 1} (state-only)")
        policies(args.episodes)


if __name__ == "__main__":
    main()
