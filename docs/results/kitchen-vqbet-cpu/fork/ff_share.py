"""How much of the kitchen expert's action is the gravity feed-forward qfrc_bias / kp / dt / 2 (qvel = 0 here)?"""
import sys, numpy as np, mujoco
from dynamo.data.store import EpisodeStore
from dynamo.envs.kitchen import make_env
env = make_env(image_size=16, render=False); env.reset(seed=0)
m, d = env.model, env.data; kp = m.actuator_gainprm[:7, 0].copy(); dt = env.dt
def ff(q):
    d.qpos[:] = q; d.qvel[:] = 0; mujoco.mj_forward(m, d)
    return d.qfrc_bias[:7] / kp / dt / 2.0
store = EpisodeStore(sys.argv[1]); S = store.array("state").astype(np.float64); A = store.array("action").astype(np.float64)
F = np.stack([ff(q) for q in S[:, :30]])
a = A[:, :7]; mot = a - F
print(f"{sys.argv[1]}: |a_arm| mean {np.linalg.norm(a,axis=1).mean():.3f}, |ff| mean {np.linalg.norm(F,axis=1).mean():.3f}, "
      f"|a - ff| mean {np.linalg.norm(mot,axis=1).mean():.3f}")
print(f"  variance of a_arm {a.var(0).sum():.4f}; of ff {F.var(0).sum():.4f}; of a - ff {mot.var(0).sum():.4f}")
print(f"  mean squared norm: a {np.mean((a**2).sum(1)):.4f}, ff {np.mean((F**2).sum(1)):.4f}, a-ff {np.mean((mot**2).sum(1)):.4f}")
for path in sys.argv[2:]:
    import torch
    from dynamo.envs.episode import run_episode
    from dynamo.eval.rollout import eval_seed
    from dynamo.policies.deploy import load_policy
    pol = load_policy(path, overrides={"temperature": 0}); e2 = make_env(image_size=16, render=False)
    for i in range(2):
        run = run_episode(e2, pol, eval_seed(0, i), 400, record=False)
        q, act = run["state"][-1], run["action"][-1]
        f = ff(q)
        print(f"  {path} ep {i}: stall action arm {np.round(act[:7],3).tolist()}\n     ff at the stall {np.round(f,3).tolist()}; |a - ff| {np.linalg.norm(act[:7]-f):.3f}")
