"""Where a policy's rollouts leave its demonstrations: the distance of each rollout state to its nearest
demo state, over time, beside the tasks completed so far.

    python benchmarks/rollout_drift.py POLICY DATA [--episodes 10] [--seed 0] [--set temperature=0] [--ignore 26-29]

For each of ``--episodes`` evaluation episodes (the seeds ``dynamo eval --seed`` uses) it rolls the policy out
without pixels, then prints, every ``--every`` steps, the median over episodes of the nearest-demo distance (the
z-scored state, Euclidean, over the dims not in ``--ignore``; the demos' own step-to-step distance is printed as
the scale) and of the tasks completed; then, per episode, where it ends: the tasks it completed, the demo time of
the nearest demo state most often over its last ``--tail`` steps, the median distance there and how far the arm
(the first ``--arm`` dims) moves a step. The step where the distance grows names the failure: a drift before a
fork, or the fork itself.
The distance is always in the env's state, for a policy on pixels too (``--encoder`` a run or ``random``): then the
env renders at the policy's image size, as ``dynamo eval`` does, and the policy sees pixels while the script reads
the state beside them; so a state policy and a pixel policy are measured against the same demos in the same units.
The demo store may be state-only.
"""

from __future__ import annotations

import argparse
import json
from collections import Counter

import numpy as np
import torch


def main(argv=None) -> int:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("policy")
    p.add_argument("data")
    p.add_argument("--env", default=None, help="default: the store's env")
    p.add_argument("--episodes", type=int, default=5)
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--every", type=int, default=10)
    p.add_argument("--set", action="append", default=[], metavar="KEY=VALUE")
    p.add_argument("--ignore", default="", help="state dims left out of the distance, e.g. 26-29 or 3,5")
    p.add_argument("--tail", type=int, default=150)
    p.add_argument("--arm", type=int, default=7)
    p.add_argument("--json", default=None, help="also write the curves here")
    a = p.parse_args(argv)

    from dynamo.config import parse_sets
    from dynamo.data.store import EpisodeStore
    from dynamo.envs.base import env_module
    from dynamo.envs.episode import run_episode
    from dynamo.eval.rollout import eval_seed
    from dynamo.policies.deploy import load_policy

    store = EpisodeStore(a.data)
    env_name = a.env or store.attrs.get("env")
    demo = store.array("state").astype(np.float64)
    keep = [i for i in range(demo.shape[1]) if i not in _dims(a.ignore)]
    mu, sd = demo.mean(0), demo.std(0) + 1e-6
    demo_z = torch.from_numpy(((demo - mu) / sd)[:, keep])
    demo_t = np.concatenate([np.arange(n) for n in store.episode_lengths])
    steps = np.diff(demo_z.numpy(), axis=0)
    scale = float(np.median(np.linalg.norm(steps, axis=1)))
    policy = load_policy(a.policy, overrides=parse_sets(a.set) or None)
    mod = env_module(env_name)
    pixels = getattr(policy, "encoder", None) is not None
    env = (mod.make_env(image_size=policy.image_size or 96) if pixels     # the frames the policy was trained on
           else mod.make_env(image_size=16, render=False))                # the state only: no pixels to render
    curves, ends = [], []
    for i in range(a.episodes):
        run = run_episode(env, policy, eval_seed(a.seed, i), getattr(mod, "MAX_STEPS", 400))
        st = run["state"][: len(run["infos"])]
        z = torch.from_numpy(((st - mu) / sd)[:, keep])
        dd = torch.cdist(z, demo_z)
        d, nearest = dd.min(1).values.numpy(), dd.argmin(1).numpy()
        done = [len(info.get("completed", [])) for info in run["infos"]]
        curves.append((d, np.array(done)))
        tail = slice(max(0, len(d) - a.tail), len(d))
        t_mode, n_mode = Counter(demo_t[nearest[tail]].tolist()).most_common(1)[0]
        move = float(np.linalg.norm(np.diff(st[tail, : a.arm], axis=0), axis=1).mean())
        ends.append({"episode": i, "completed": list(run["infos"][-1].get("completed", [])), "demo_time": int(t_mode),
                     "demo_time_count": int(n_mode), "distance": float(np.median(d[tail])), "arm_move": move})
    env.close()
    T = max(len(d) for d, _ in curves)
    seen = f"pixels at {policy.image_size} px" if pixels else "the state"
    print(f"{a.policy} ({seen}) on {a.episodes} episodes (eval seed {a.seed}); "
          f"demo step-to-step distance (median) {scale:.3f}")
    print(" step  nearest-demo distance (median, max over episodes)  tasks done (median)")
    rows = []
    for t in range(0, T, a.every):
        ds = [d[t] for d, _ in curves if t < len(d)]
        ks = [k[t] for _, k in curves if t < len(k)]
        rows.append({"step": t, "distance_median": float(np.median(ds)), "distance_max": float(np.max(ds)),
                     "tasks_median": float(np.median(ks))})
        print(f" {t:4d}  {np.median(ds):8.3f} {np.max(ds):8.3f}  {np.median(ks):4.1f}")
    print(f" where each episode ends (its last {a.tail} steps):")
    for e in ends:
        print(f"  episode {e['episode']}: completed {e['completed']}; nearest demo time {e['demo_time']} "
              f"({e['demo_time_count']}x), distance {e['distance']:.2f}, arm moves {e['arm_move']:.4f} a step")
    if a.json:
        with open(a.json, "w") as f:
            json.dump({"scale": scale, "pixels": pixels, "rows": rows, "ends": ends}, f)
    return 0


def _dims(spec: str) -> set[int]:
    out: set[int] = set()
    for part in filter(None, spec.split(",")):
        lo, _, hi = part.partition("-")
        out.update(range(int(lo), int(hi or lo) + 1))
    return out


if __name__ == "__main__":
    raise SystemExit(main())
