"""Closed-loop rollouts of a policy from the reset seeds of the demos it was trained on: does it solve the very
episodes it saw? A policy that fails there underfits (or its pipeline is broken); one that solves them but fails on
fresh seeds does not generalise from this many demos.

    OMP_NUM_THREADS=1 python benchmarks/train_seed_rollouts.py ENV POLICY [--episodes 8] [--data-seed 0] [--set temperature=0]

Candidate i of ``dynamo collect --seed K`` resets with seed K*100000+i; the stores used here kept every candidate
(the experts solved them all), so seed K*100000+i is training episode i. State-only policies roll out without
rendering.
"""

from __future__ import annotations

import argparse
import importlib

from dynamo.config import parse_sets
from dynamo.envs.base import get_spec
from dynamo.envs.episode import run_episode
from dynamo.policies.deploy import load_policy


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("env")
    ap.add_argument("policy")
    ap.add_argument("--episodes", type=int, default=8)
    ap.add_argument("--data-seed", type=int, default=0, help="the K of dynamo collect --seed K")
    ap.add_argument("--image-size", type=int, default=64)
    ap.add_argument("--set", action="append", default=[], metavar="KEY=VALUE", help="run-time settings (dynamo eval --set)")
    args = ap.parse_args()
    spec = get_spec(args.env)
    mod = importlib.import_module(spec.module)
    policy = load_policy(args.policy, overrides=parse_sets(args.set) or None)
    render = policy.meta.get("encoder") != "state"
    env = mod.make_env(image_size=args.image_size, render=render)
    per_episode = []
    for i in range(args.episodes):
        seed = args.data_seed * 100_000 + i
        ep = run_episode(env, policy, seed=seed, max_steps=spec.max_steps, record=False)
        per_episode.append(mod.episode_metrics(ep["infos"]))
        print(i, seed, {k: v for k, v in per_episode[-1].items() if isinstance(v, (int, float, bool))}, flush=True)
    summary = mod.aggregate_metrics(per_episode)
    print({k: v for k, v in summary.items() if isinstance(v, (int, float))})


if __name__ == "__main__":
    main()
