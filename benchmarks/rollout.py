"""Rollout speed: raw Push-T env steps/s with and without rendering (96 px), and the evaluation harness's
env steps/s (random policy, 1 and 2 workers, incl. process start-up).

    python benchmarks/rollout.py [--steps 600] [--image-size 96]
"""

import argparse
import os
import time

os.environ.setdefault("OMP_NUM_THREADS", "1")

from dynamo.envs import pusht  # noqa: E402
from dynamo.eval.rollout import RandomPolicy, evaluate  # noqa: E402


def raw_rate(steps: int, size: int, render: bool) -> float:
    env = pusht.make_env(image_size=size, render=render)
    env.reset(seed=0)
    env.action_space.seed(0)
    t0 = time.perf_counter()
    for t in range(steps):
        _, _, term, trunc, _ = env.step(env.action_space.sample())
        if term or trunc:
            env.reset(seed=t)
    return steps / (time.perf_counter() - t0)


def main():
    p = argparse.ArgumentParser()
    p.add_argument("--steps", type=int, default=600)
    p.add_argument("--image-size", type=int, default=96)
    p.add_argument("--episodes", type=int, default=4)
    args = p.parse_args()
    print(f"load average before: {os.getloadavg()[0]:.1f} on {os.cpu_count()} cores")
    with_r = raw_rate(args.steps, args.image_size, True)
    without = raw_rate(args.steps, args.image_size, False)
    print(f"env steps/s at {args.image_size} px: {with_r:.0f} with rendering, {without:.0f} without "
          f"(rendering = {1e3 * (1 / with_r - 1 / without):.1f} ms/frame)")
    for w in (1, 2):
        r = evaluate("pusht", RandomPolicy, args.episodes, workers=w, image_size=args.image_size, progress=False)
        s = r["summary"]
        print(f"harness, random policy, workers={w}: {s['steps']} steps in {s['seconds']:.1f} s -> "
              f"{s['env_steps_per_s']:.0f} env steps/s (incl. worker start-up)")
    print(f"load average after: {os.getloadavg()[0]:.1f}")


if __name__ == "__main__":
    main()
