"""Where an argmax VQ-BeT stalls in the kitchen: its code probabilities and the actions of each code pair there."""
import sys, numpy as np, torch
from dynamo.envs.base import env_module
from dynamo.envs.episode import run_episode
from dynamo.eval.rollout import eval_seed
from dynamo.policies.deploy import load_policy
from dynamo.policies.vqbet.modeling import offsets_at

path, n_eps = sys.argv[1], int(sys.argv[2]) if len(sys.argv) > 2 else 3
pol = load_policy(path, overrides={"temperature": 0})
m = pol.model
rec = []
orig = m._trunk
def trunk(obs, goal):
    y = orig(obs, goal)
    with torch.no_grad():
        yl = y[:, -1]
        c1 = m.code_head(yl).argmax(-1) if m.sequential else None
        rec.append((m._logits(yl, c1)[:, None].clone() if m.sequential else m._logits(yl)[:, None].clone(), m._offsets(yl)[:, None].clone()))
    return y
m._trunk = trunk
mod = env_module("kitchen"); env = mod.make_env(image_size=16, render=False)
torch.set_printoptions(precision=3, sci_mode=False)
for i in range(n_eps):
    rec.clear()
    run = run_episode(env, pol, eval_seed(0, i), 400, record=False)
    act = run["action"]; st = run["state"]
    done = run["infos"][-1].get("completed", [])
    print(f"episode {i}: completed {done}, steps {len(act)}")
    for t in (len(rec) - 1,):
        lg, off = rec[t]; lg, off = lg[:, 0], off[:, 0]
        p = torch.softmax(lg[0], -1)                       # (G, C)
        for g in range(p.shape[0]):
            v, ix = p[g].topk(4)
            print(f"  t={t} layer {g}: top codes {ix.tolist()} probs {v.numpy().round(3).tolist()}, entropy {float(-(p[g]*p[g].clamp_min(1e-9).log()).sum()):.2f}")
        C = p.shape[1]
        norms = np.zeros((C, C))
        with torch.no_grad():
            for a_ in range(C):
                codes = torch.tensor([[a_, b] for b in range(C)])
                offs = off.expand(C, *off.shape[1:])
                acts = m.vqvae.decode(codes) + offsets_at(offs, codes)
                norms[a_] = acts[:, 0, :7].norm(dim=-1).numpy()
        a0, b0 = p.argmax(-1).tolist()
        joint = (p[0][:, None] * p[1][None]).numpy()
        print(f"  argmax pair ({a0},{b0}): |a_arm| {norms[a0,b0]:.3f}; executed |a_arm| last 20 steps mean {np.linalg.norm(act[-20:,:7],axis=1).mean():.3f}")
        for a_ in p[0].topk(3).indices.tolist():
            print(f"   primary {a_} (p={float(p[0][a_]):.3f}): |a_arm| over secondaries min {norms[a_].min():.2f} median {np.median(norms[a_]):.2f} max {norms[a_].max():.2f}; at argmax secondary {norms[a_, b0]:.3f}")
    # how the primary-code distribution evolved: entropy every 25 steps
    ent = [float(-(torch.softmax(l[0,0,0],-1)*torch.log_softmax(l[0,0,0],-1)).sum()) for l,_ in rec]
    print("  primary entropy every 25 steps:", np.round(ent[::25], 2).tolist())
    am = [int(l[0,0,0].argmax()) for l,_ in rec]
    print("  primary argmax every 10 steps:", am[::10])
