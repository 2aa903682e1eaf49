"""At the state where an argmax VQ-BeT stands still, what do the nearest demo states do? (kitchen, state policies)"""
import sys, numpy as np, torch
from dynamo.data.store import EpisodeStore
from dynamo.envs.base import env_module
from dynamo.envs.episode import run_episode
from dynamo.eval.rollout import eval_seed
from dynamo.policies.deploy import load_policy
path, data, n_eps = sys.argv[1], sys.argv[2], int(sys.argv[3])
store = EpisodeStore(data)
S = store.array("state").astype(np.float64); A = store.array("action").astype(np.float64)
ends = np.asarray(store.episode_ends); starts = np.r_[0, ends[:-1]]
ep_of = np.searchsorted(ends, np.arange(len(S)), side="right"); t_of = np.arange(len(S)) - starts[ep_of]
keep = [i for i in range(30) if i not in (26, 27, 28, 29)]
mu, sd = S.mean(0), S.std(0) + 1e-6
Z = ((S - mu) / sd)[:, keep]
nxt = np.minimum(np.arange(len(S)) + 1, ends[ep_of] - 1)
move = np.linalg.norm(S[nxt, :7] - S[:, :7], axis=1)
pol = load_policy(path, overrides={"temperature": 0})
env = env_module("kitchen").make_env(image_size=16, render=False)
for i in range(n_eps):
    run = run_episode(env, pol, eval_seed(0, i), 400, record=False)
    st, act = run["state"], run["action"]
    for t in (len(act) - 1,):
        z = ((st[t] - mu) / sd)[keep]
        d = np.linalg.norm(Z - z, axis=1); nn = np.argsort(d)[:8]
        print(f"episode {i} ({run['infos'][-1]['completed']}) step {t}: policy |a_arm| {np.linalg.norm(act[t,:7]):.3f}, "
              f"arm moves {np.linalg.norm(st[t,:7]-st[t-1,:7]):.4f}; grip a {act[t,7:].round(2).tolist()}")
        for j in nn:
            print(f"   demo {ep_of[j]:3d} step {t_of[j]:3d} dist {d[j]:.2f}: |a_arm| {np.linalg.norm(A[j,:7]):.3f} "
                  f"moves {move[j]:.4f}; |a - a_policy| {np.linalg.norm(A[j]-act[t]):.3f}; grip a {A[j,7:].round(2).tolist()}")
