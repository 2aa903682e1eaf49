"""At a stall, is the resting history the cause? The policy's action given (a) the rollout's own 10-step history,
(b) the stalled state repeated, (c) the nearest demo state's own 10-step history (a moving arm), (d) that demo
history with its last state replaced by the stalled one."""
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
ep_of = np.searchsorted(ends, np.arange(len(S)), side="right")
keep = [i for i in range(30) if i not in (26, 27, 28, 29)]
mu, sd = S.mean(0), S.std(0) + 1e-6
Z = ((S - mu) / sd)[:, keep]
pol = load_policy(path, overrides={"temperature": 0}); m = pol.model; h = m.config.obs_horizon
def act(hist):
    with torch.no_grad():
        return m.act_chunk(torch.as_tensor(np.asarray(hist), dtype=torch.float32)[None])[0, 0].numpy()
env = env_module("kitchen").make_env(image_size=16, render=False)
for i in range(n_eps):
    run = run_episode(env, pol, eval_seed(0, i), 400, record=False)
    st = run["state"]; t = len(st) - 1
    z = ((st[t] - mu) / sd)[keep]; j = int(np.argmin(np.linalg.norm(Z - z, axis=1)))
    lo = max(starts[ep_of[j]], j - h + 1); demo_hist = [S[max(lo, k)] for k in range(j - h + 1, j + 1)]
    rows = {"own history": st[t - h + 1:t + 1], "stalled state x10": [st[t]] * h, "nearest demo's history": demo_hist,
            "demo history, last = stalled": demo_hist[:-1] + [st[t]]}
    print(f"episode {i} ({run['infos'][-1]['completed']}): nearest demo {ep_of[j]} step {j - starts[ep_of[j]]}, "
          f"its action |a_arm| {np.linalg.norm(A[j,:7]):.3f}, next {np.linalg.norm(A[min(j+1, ends[ep_of[j]]-1),:7]):.3f}; "
          f"own history spans {np.linalg.norm(st[t,:7]-st[t-h+1,:7]):.4f} rad, demo's {np.linalg.norm(demo_hist[-1][:7]-demo_hist[0][:7]):.4f}")
    for k, hist in rows.items():
        a = act(hist)
        print(f"   {k:30s} |a_arm| {np.linalg.norm(a[:7]):.3f}  |a - a_demo| {np.linalg.norm(a - A[j]):.3f}")
