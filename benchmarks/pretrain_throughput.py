"""DynaMo training throughput vs the bare encoder, and loader throughput vs training, measured in one run.

Prints three ratios (goals from the issues):
  dynamo_vs_encoder = DynaMo training frames/s / bare encoder forward+backward frames/s   (goal >= 0.9)
  loader_vs_train   = loader frames/s / DynaMo training frames/s                           (goal >= 10)
                      lazy (zarr reads), ram (numpy gather) and device (frames held as one torch tensor on
                      --device, gathered there: what the trainer uses on a GPU when they fit)
  windows_reuse_vs_per_window = windows/s trained with segments of --segment frames (each frame encoded once)
                      / windows/s with one window per sample (today's sampler), about the same windows per step
                      (goal >= 3 at L = 16, h = 5)
Same resolution, dtype (bf16 autocast where the CPU/GPU supports it) and thread count for all, and
``paper_epochs_per_hour``: the paper's epochs (every window once) of --epoch-frames frames in --epoch-episodes
episodes (default: 100 Push-T expert demos, 90% for training) that this machine trains in an hour with segments.

    python benchmarks/pretrain_throughput.py [--image-size 64] [--windows 12] [--segment 16] [--device cuda]
"""

import argparse
import json
import tempfile
import time

import numpy as np
import torch

from dynamo.config import make_config
from dynamo.data.writer import write_store
from dynamo.data.windows import WindowBatches
from dynamo.envs.toy import expert_episode
from dynamo.ssl.dynamo import DynaMo
from dynamo.utils import make_adamw
from dynamo.utils import bf16_supported


def timed(fn, iters, device="cpu"):
    """Median seconds of fn() after one warm-up call; on CUDA each call is waited for (kernels are queued)."""
    def sync():
        if str(device).startswith("cuda"):
            torch.cuda.synchronize()
    fn()  # warm-up
    sync()
    ts = []
    for _ in range(iters):
        t = time.perf_counter()
        fn()
        sync()
        ts.append(time.perf_counter() - t)
    return float(np.median(ts))


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--image-size", type=int, default=64)
    ap.add_argument("--windows", type=int, default=12, help="windows of obs_context frames per batch")
    ap.add_argument("--arch", default="resnet18")
    ap.add_argument("--iters", type=int, default=6)
    ap.add_argument("--episodes", type=int, default=12)
    ap.add_argument("--episode-len", type=int, default=143,
                    help="frames per synthetic episode (Push-T's mean); 0: the toy world's expert episodes")
    ap.add_argument("--segment", type=int, default=16, help="segment_len L for the frame-reuse row")
    ap.add_argument("--reuse-windows", type=int, default=36, help="windows per step in the frame-reuse row")
    ap.add_argument("--epoch-frames", type=int, default=14298, help="frames of the dataset an epoch is counted on")
    ap.add_argument("--epoch-episodes", type=int, default=100)
    ap.add_argument("--device", default=None, help="cpu | cuda (default: cuda when available)")
    args = ap.parse_args()
    cfg = make_config("toy", {"arch": args.arch, "batch_size": args.windows})
    device = args.device or ("cuda" if torch.cuda.is_available() else "cpu")
    bf16 = bf16_supported(device)
    with tempfile.TemporaryDirectory() as d:
        if args.episode_len:   # throughput does not depend on the pixels: episodes of Push-T's mean length
            rng = np.random.default_rng(0)
            S = args.image_size
            eps = ({"frames": rng.integers(0, 255, (args.episode_len, 1, S, S, 3), dtype=np.uint8),
                    "state": np.zeros((args.episode_len, 2), np.float32), "action": np.zeros((args.episode_len, 2), np.float32)}
                   for _ in range(args.episodes))
        else:                  # the toy world's expert demonstrations (short: they end on success)
            eps = ({k: e[k] for k in ("frames", "state", "action")}
                   for e in (expert_episode(s, args.image_size) for s in range(args.episodes)))
        store = write_store(f"{d}/data", eps)
        obj = DynaMo(cfg).to(device).train()
        opt = make_adamw(obj.parameters(), lr=1e-4)           # the trainer's optimiser
        wb = WindowBatches(store, np.arange(store.n_episodes), cfg.obs_context, args.windows, seed=0, cache_bytes=0)
        wb_ram = WindowBatches(store, np.arange(store.n_episodes), cfg.obs_context, args.windows, seed=0)
        # frames held on the device: on CUDA when they fit (the trainer's rule), forced on the CPU
        budget = None if device.startswith("cuda") else float("inf")
        wb_dev = WindowBatches(store, np.arange(store.n_episodes), cfg.obs_context, args.windows, seed=0,
                               device=device, device_frames=budget)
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

        def load_dev():
            step["i"] += 1
            wb_dev.load(wb_dev.batch(step["i"]))

        t_enc = timed(encoder_step, args.iters, device)
        t_dyn = timed(dynamo_step, args.iters, device)
        t_lazy = timed(load_lazy, args.iters * 3)
        t_ram = timed(load_ram, args.iters * 3)
        t_dev = timed(load_dev, args.iters * 3, device)

        # frame reuse: segments of L frames, every window inside trained on, at about the same windows per step
        wb_seg = WindowBatches(store, np.arange(store.n_episodes), cfg.obs_context, args.reuse_windows, seed=0,
                               segment=args.segment, device=device, device_frames=budget)
        seg = {k: v.to(device) for k, v in wb_seg.load(wb_seg.batch(0)).items()}
        n_seg_windows = int(seg["valid"].sum()) if "valid" in seg else len(seg["frames"])
        base = {k: v.to(device) for k, v in wb_ram.load(np.arange(args.reuse_windows) % len(wb_ram.starts)).items()}

        def step_on(b):
            def fn():
                with torch.autocast(device, dtype=torch.bfloat16, enabled=bf16):
                    out = obj(b)
                opt.zero_grad(set_to_none=True)
                out["loss"].backward()
                opt.step()
            return fn

        t_per_window = timed(step_on(base), args.iters, device)
        t_reuse = timed(step_on(seg), args.iters, device)
    h = cfg.obs_context
    epoch_windows = 0.9 * (args.epoch_frames - (h - 1) * args.epoch_episodes)
    res = {
        "device": device, "bf16": bf16, "threads": torch.get_num_threads(), "arch": args.arch,
        "frames_on_device": wb_dev.on_device,
        "image_size": args.image_size, "frames_per_batch": frames,
        "encoder_fwd_bwd_fps": frames / t_enc, "dynamo_train_fps": frames / t_dyn,
        "loader_lazy_fps": frames / t_lazy, "loader_ram_fps": frames / t_ram, "loader_device_fps": frames / t_dev,
    }
    res["dynamo_vs_encoder"] = res["dynamo_train_fps"] / res["encoder_fwd_bwd_fps"]
    res["loader_vs_train_lazy"] = res["loader_lazy_fps"] / res["dynamo_train_fps"]
    res["loader_vs_train_ram"] = res["loader_ram_fps"] / res["dynamo_train_fps"]
    res["loader_vs_train_device"] = res["loader_device_fps"] / res["dynamo_train_fps"]
    res.update(segment_len=args.segment, reuse_windows_per_step=n_seg_windows,
               reuse_frames_per_step=int(seg["frames"].shape[0] * seg["frames"].shape[1]),
               per_window_windows_per_s=args.reuse_windows / t_per_window, reuse_windows_per_s=n_seg_windows / t_reuse)
    res["windows_reuse_vs_per_window"] = res["reuse_windows_per_s"] / res["per_window_windows_per_s"]
    res["paper_epochs_per_hour"] = res["reuse_windows_per_s"] * 3600 / epoch_windows
    res["paper_epochs_per_hour_per_window"] = res["per_window_windows_per_s"] * 3600 / epoch_windows
    for k, v in res.items():
        print(f"{k:>24}: {v:.3f}" if isinstance(v, float) else f"{k:>24}: {v}")
    print(json.dumps(res))


if __name__ == "__main__":
    main()
