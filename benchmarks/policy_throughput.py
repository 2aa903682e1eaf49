"""Policy training throughput on cached features: steps/s of the one policy loop (dynamo.policies.train.fit) and
where a step's time goes, measured in one run.

Prints, for each feature size (ground-truth state, a ResNet18 embedding):
  fit_steps_per_s            the loop as `dynamo train-policy` runs it (batch gather, normalisation, loss,
                             backward, clipping, AdamW, schedule, logging)
  compute_steps_per_s        forward + backward + AdamW alone on one fixed batch
  loop_vs_compute            fit / compute (1 = the loop adds nothing; the rest is gather + bookkeeping)
  and the share of a step each part takes.

    python benchmarks/policy_throughput.py [--policy mlp] [--steps 300] [--frames 14298] [--episodes 100]
"""

import argparse
import json
import time

import numpy as np
import torch

from dynamo.data.windows import PolicyWindows
from dynamo.policies import fit, make_policy_config, make_policy


def timed(fn, n):
    fn()
    t = time.perf_counter()
    for _ in range(n):
        fn()
    return (time.perf_counter() - t) / n


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--policy", default="mlp")
    ap.add_argument("--preset", default="pusht")
    ap.add_argument("--steps", type=int, default=300)
    ap.add_argument("--frames", type=int, default=14298, help="steps of the dataset (100 Push-T demos)")
    ap.add_argument("--episodes", type=int, default=100)
    args = ap.parse_args()
    rng = np.random.default_rng(0)
    ends = np.linspace(0, args.frames, args.episodes + 1)[1:].astype(np.int64)
    rows = []
    for name, dim in (("state", 5), ("resnet18", 512)):
        feats = rng.normal(size=(args.frames, dim)).astype(np.float32)
        acts = rng.normal(size=(args.frames, 2)).astype(np.float32)
        cfg = make_policy_config(args.policy, args.preset, steps=args.steps)
        cfg.obs_dim, cfg.action_dim = dim, 2
        torch.manual_seed(0)
        pol = make_policy(args.policy, cfg)
        win = PolicyWindows(feats, acts, ends, cfg.obs_horizon, cfg.pred_horizon)
        t = time.perf_counter()
        fit(pol, win, progress=False)
        t_fit = (time.perf_counter() - t) / args.steps
        # the parts of one step, on the phase the loop trains first
        ph = pol.phases(args.steps)[0]
        opt = torch.optim.AdamW(ph.params, lr=1e-4)           # the loop's optimiser (dynamo.policies.train.fit)
        gen = torch.Generator().manual_seed(0)
        idx = torch.randint(len(win), (min(cfg.batch_size, len(win)),), generator=gen)
        batch = pol.normalize_batch(win.batch(idx), train=True)

        def gather():
            i = torch.randint(len(win), (min(cfg.batch_size, len(win)),), generator=gen)
            pol.normalize_batch(win.batch(i), train=True)

        def fwd_bwd():
            loss, _ = ph.loss_fn(batch)
            opt.zero_grad(set_to_none=True)
            loss.backward()

        def step():
            opt.step()

        n = max(20, args.steps // 5)
        t_g, t_fb, t_o = timed(gather, n), timed(fwd_bwd, n), timed(step, n)
        t_c = t_fb + t_o
        rows.append({"features": name, "dim": dim, "fit_steps_per_s": 1 / t_fit, "compute_steps_per_s": 1 / t_c,
                     "loop_vs_compute": t_c / t_fit, "share_gather": t_g / t_fit, "share_fwd_bwd": t_fb / t_fit,
                     "share_optimizer": t_o / t_fit, "batch_size": cfg.batch_size})
    res = {"policy": args.policy, "preset": args.preset, "threads": torch.get_num_threads(), "rows": rows}
    for r in rows:
        print("  ".join(f"{k} {v:.3f}" if isinstance(v, float) else f"{k} {v}" for k, v in r.items()))
    print(json.dumps(res))


if __name__ == "__main__":
    main()
