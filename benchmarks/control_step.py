"""One control step on CPU, batch 1: frozen ResNet18 at 96 px + each policy head (goal: < 20 ms per step).

A control step is ``DeployedPolicy.act(obs)``: encode the frame, push it into the history, and, when the action
queue is empty, predict a chunk (every ``action_horizon`` steps). Reported per policy, with the paper's Push-T
sizes (Tables 11-13; embedding 512, action 2; kNN over 20 000 stored frames):

    median    median wall time of a step (most steps: encoder + history + pop from the queue)
    mean      mean wall time of a step over whole re-planning cycles (what a control loop sees on average)
    replan    median wall time of a step that predicts a chunk (the worst step)
    cpu       mean process CPU time per step (robust to other processes on a shared machine)
    head      median wall time of the head's chunk prediction alone (act_chunk on a ready history)

The head's weights are random: the compute is the same as a trained one's. Usage:
    python benchmarks/control_step.py [--threads 1] [--image-size 96] [--cycles 6]
"""

from __future__ import annotations

import argparse
import time

import numpy as np
import torch


def build(name: str, embed_dim: int, action_dim: int, **kw):
    from dynamo.policies.factory import make_policy_config, make_policy

    cfg = make_policy_config(name, "pusht", obs_dim=embed_dim, action_dim=action_dim, **kw)
    pol = make_policy(name, cfg)
    if name == "knn":
        pol.keys = torch.randn(20000, cfg.obs_horizon * embed_dim)
        pol.values = torch.randn(20000, cfg.pred_horizon, action_dim)
    return pol.eval()


def time_policy(deployed, obs, cycles: int) -> dict:
    deployed.reset()
    deployed.act(obs)  # warm-up (first chunk, allocator)
    deployed.reset()
    n = cycles * deployed.action_horizon
    walls = []
    c0 = time.process_time()
    for _ in range(n):
        t = time.perf_counter()
        deployed.act(obs)
        walls.append(time.perf_counter() - t)
    cpu = (time.process_time() - c0) / n
    walls = np.asarray(walls) * 1e3
    replan = walls[:: deployed.action_horizon]
    hist = torch.zeros(1, deployed.obs_horizon, deployed.model.config.obs_dim)
    heads = []
    for _ in range(5):
        t = time.perf_counter()
        deployed.model.act_chunk(hist)
        heads.append(time.perf_counter() - t)
    return {"median_ms": np.median(walls), "mean_ms": walls.mean(), "replan_ms": np.median(replan),
            "cpu_ms": cpu * 1e3, "head_ms": np.median(heads) * 1e3}


def main():
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--threads", type=int, default=1)
    ap.add_argument("--image-size", type=int, default=96)
    ap.add_argument("--cycles", type=int, default=6, help="re-planning cycles timed per policy")
    args = ap.parse_args()
    torch.set_num_threads(args.threads)

    from dynamo.encoders import load_encoder
    from dynamo.data.features import embed_frames
    from dynamo.policies.deploy import DeployedPolicy
    from dynamo.utils import bf16_supported

    enc = load_encoder("random").to(memory_format=torch.channels_last)  # as DeployedPolicy holds it
    S = args.image_size
    rng = np.random.default_rng(0)
    obs = {"pixels": rng.integers(0, 256, (1, S, S, 3), dtype=np.uint8), "state": np.zeros(5, np.float32)}
    meta = {"image_size": [S, S], "n_views": 1, "encoder": "random"}
    for _ in range(3):
        embed_frames(enc, obs["pixels"][None])
    ts = []
    for _ in range(15):
        t = time.perf_counter()
        embed_frames(enc, obs["pixels"][None])
        ts.append(time.perf_counter() - t)
    enc_ms = float(np.median(ts)) * 1e3
    print(f"control step at {S} px, batch 1, {args.threads} thread(s), bf16 autocast: {bf16_supported('cpu')}")
    print(f"  encoder (ResNet18) alone: {enc_ms:.1f} ms (median)")
    print(f"  {'policy':<28} {'median':>8} {'mean':>8} {'replan':>8} {'cpu':>8} {'head':>8}   (ms)")
    rows = [
        ("vqbet", {}, "VQ-BeT (Table 11)"),
        ("diffusion", {}, "Diffusion, 100 DDPM steps"),
        ("diffusion", {"num_inference_steps": 10}, "Diffusion, 10 DDPM steps"),
        ("mlp", {}, "MLP (Table 13)"),
        ("knn", {}, "kNN (20k frames)"),
    ]
    for name, kw, label in rows:
        pol = DeployedPolicy(build(name, enc.embed_dim, 2, **kw), meta, encoder=enc)
        r = time_policy(pol, obs, args.cycles)
        ok = "ok" if r["mean_ms"] < 20 else "mean over 20 ms"
        print(f"  {label:<28} {r['median_ms']:8.1f} {r['mean_ms']:8.1f} {r['replan_ms']:8.1f} {r['cpu_ms']:8.1f} "
              f"{r['head_ms']:8.1f}   {ok}")


if __name__ == "__main__":
    main()
