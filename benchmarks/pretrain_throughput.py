"""DynaMo training throughput vs the bare encoder, and loader throughput vs training, measured in one run.

Prints two ratios (goals from the issue):
  dynamo_vs_encoder = DynaMo training frames/s / bare encoder forward+backward frames/s   (goal >= 0.9)
  loader_vs_train   = loader frames/s / DynaMo training frames/s                           (goal >= 10)
Same batch, resolution, dtype (bf16 autocast where the CPU/GPU supports it) and thread count for both.

    python benchmarks/pretrain_throughput.py [--image-size 64] [--windows 12] [--arch resnet18] [--iters 6]
"""

import argparse
import json
import tempfile
import time

import numpy as np
import torch

from dynamo.config import make_config
from dynamo.data.store import write_store
from dynamo.data.windows import WindowBatches
from dynamo.envs.toy import expert_episode
from dynamo.ssl.dynamo import DynaMo
from dynamo.utils import bf16_supported


def timed(fn, iters):
    fn()  # warm-up
    ts = []
    for _ in range(iters):
        t = time.perf_counter()
        fn()
        ts.append(time.perf_counter() - t)
    return float(np.median(ts))


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--image-size", type=int, default=64)
    ap.add_argument("--windows", type=int, default=12, help="windows of obs_context frames per batch")
    ap.add_argument("--arch", default="resnet18")
    ap.add_argument("--iters", type=int, default=6)
    ap.add_argument("--episodes", type=int, default=30)
    args = ap.parse_args()
    cfg = make_config("toy", {"arch": args.arch, "batch_size": args.windows})
    device = "cuda" if torch.cuda.is_available() else "cpu"
    bf16 = bf16_supported(device)
    with tempfile.TemporaryDirectory() as d:
        store = write_store(f"{d}/toy", ({k: e[k] for k in ("frames", "state", "action")}
                                         for e in (expert_episode(s, args.image_size) for s in range(args.episodes))))
        obj = DynaMo(cfg).to(device).train()
        opt = torch.optim.AdamW(obj.parameters(), lr=1e-4)
        wb = WindowBatches(store, np.arange(store.n_episodes), cfg.obs_context, args.windows, seed=0, cache_bytes=0)
        wb_ram = WindowBatches(store, np.arange(store.n_episodes), cfg.obs_context, args.windows, seed=0)
        batch = {k: v.to(device) for k, v in wb_ram.load(wb_ram.batch(0)).items()}
        frames = args.windows * cfg.obs_context

        def dynamo_step():
            with torch.autocast(device, dtype=torch.bfloat16, enabled=bf16):
                out = obj(batch)
            opt.zero_grad(set_to_none=True)
            out["loss"].backward()
            torch.nn.utils.clip_grad_norm_(obj.parameters(), 0.1)
            opt.step()
            obj.on_step(1, 10)

        enc = obj.encoder
        x = batch["frames"].flatten(0, 2)

        def encoder_step():
            with torch.autocast(device, dtype=torch.bfloat16, enabled=bf16):
                s = enc(x)
            opt.zero_grad(set_to_none=True)
            s.float().pow(2).mean().backward()
            opt.step()

        step = {"i": 0}

        def load_lazy():
            step["i"] += 1
            wb.load(wb.batch(step["i"]))

        def load_ram():
            step["i"] += 1
            wb_ram.load(wb_ram.batch(step["i"]))

        t_enc = timed(encoder_step, args.iters)
        t_dyn = timed(dynamo_step, args.iters)
        t_lazy = timed(load_lazy, args.iters * 3)
        t_ram = timed(load_ram, args.iters * 3)
    res = {
        "device": device, "bf16": bf16, "threads": torch.get_num_threads(), "arch": args.arch,
        "image_size": args.image_size, "frames_per_batch": frames,
        "encoder_fwd_bwd_fps": frames / t_enc, "dynamo_train_fps": frames / t_dyn,
        "loader_lazy_fps": frames / t_lazy, "loader_ram_fps": frames / t_ram,
    }
    res["dynamo_vs_encoder"] = res["dynamo_train_fps"] / res["encoder_fwd_bwd_fps"]
    res["loader_vs_train_lazy"] = res["loader_lazy_fps"] / res["dynamo_train_fps"]
    res["loader_vs_train_ram"] = res["loader_ram_fps"] / res["dynamo_train_fps"]
    for k, v in res.items():
        print(f"{k:>24}: {v:.3f}" if isinstance(v, float) else f"{k:>24}: {v}")
    print(json.dumps(res))


if __name__ == "__main__":
    main()
