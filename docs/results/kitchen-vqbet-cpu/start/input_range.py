"""How far out of its training range does the kitchen state head's input go in its own rollouts? Rolls the policy
out (EPISODES at evaluation seed 0, its own settings, torch seeded per episode as `dynamo eval` does) and prints, per
state dim, the z-score |(s - mean) / scale| the head reads (its own normaliser, fitted on the training demos): the
demos' own 99.9th percentile and max beside the rollouts' max and the share of rollout steps past the demos' max.
`python input_range.py POLICY DATA [--episodes 10]`."""

from __future__ import annotations

import argparse

import numpy as np
import torch

from dynamo.data.store import EpisodeStore
from dynamo.envs import base as envs
from dynamo.envs.episode import run_episode
from dynamo.eval.rollout import eval_seed
from dynamo.policies.deploy import load_policy

ap = argparse.ArgumentParser()
ap.add_argument("policy")
ap.add_argument("data")
ap.add_argument("--episodes", type=int, default=10)
a = ap.parse_args()

torch.set_num_threads(1)
dep = load_policy(a.policy)
store = EpisodeStore(a.data)
names = store.root.attrs["state_names"]
shift, scale = dep.model.obs_norm.shift.numpy(), dep.model.obs_norm.scale.numpy()
demo = np.abs((np.asarray(store.data["state"][:]) - shift) / scale)
env = envs.make_env("kitchen", render=False)
runs, tasks = [], []
for i in range(a.episodes):
    seed = eval_seed(0, i)
    torch.manual_seed(seed)
    ep = run_episode(env, dep, seed, 400, record=False)
    runs.append(np.abs((ep["state"] - shift) / scale))
    tasks.append(len(ep["infos"][-1]["completed"]))
roll = np.concatenate(runs)
print(f"{a.policy}: {a.episodes} rollouts (tasks {np.mean(tasks):.2f}), {len(roll)} steps; demos {len(demo)} steps")
print(f"{'state dim':22s} {'scale':>9s} {'demo p99.9':>10s} {'demo max':>9s} {'roll max':>9s} {'steps > demo max':>16s}")
for j, n in enumerate(names):
    over = float((roll[:, j] > demo[:, j].max() + 1e-6).mean())
    print(f"{n:22s} {scale[j]:9.2e} {np.percentile(demo[:, j], 99.9):10.2f} {demo[:, j].max():9.2f} "
          f"{roll[:, j].max():9.2f} {over:16.3f}")
