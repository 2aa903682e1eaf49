"""Batched per-image augmentation (dynamo.ssl.augment) vs a per-image loop over torchvision v2 transforms.

Both draw independent random parameters for every image (the loop calls the v2 Compose once per image, the
only way to get per-image randomness from v2 on a batched tensor). Prints images/s of each and the ratio.

    python benchmarks/augment_throughput.py [--image-size 64] [--batch 64] [--iters 5] [--device cpu]
"""

import argparse
import json
import time

import numpy as np
import torch
from torchvision.transforms import v2

from dynamo.ssl.augment import Augment, byol_views


def timed(fn, iters):
    fn()
    ts = []
    for _ in range(iters):
        t = time.perf_counter()
        fn()
        if torch.cuda.is_available():
            torch.cuda.synchronize()
        ts.append(time.perf_counter() - t)
    return float(np.median(ts))


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--image-size", type=int, default=64)
    ap.add_argument("--batch", type=int, default=64)
    ap.add_argument("--iters", type=int, default=5)
    ap.add_argument("--device", default="cuda" if torch.cuda.is_available() else "cpu")
    ap.add_argument("--threads", type=int, default=1)
    a = ap.parse_args()
    torch.set_num_threads(a.threads)
    s = a.image_size
    x = torch.randint(0, 256, (a.batch, 3, s, s), dtype=torch.uint8, device=a.device)
    cfg = byol_views()[0]
    ours = Augment(cfg)
    k = max(3, int(round(0.1 * s)) // 2 * 2 + 1)
    tv = v2.Compose([
        v2.RandomResizedCrop(s, scale=cfg.crop_scale, ratio=cfg.crop_ratio, antialias=True),
        v2.RandomHorizontalFlip(cfg.flip_p),
        v2.RandomApply([v2.ColorJitter(cfg.brightness, cfg.contrast, cfg.saturation, cfg.hue)], p=cfg.jitter_p),
        v2.RandomGrayscale(cfg.gray_p),
        v2.RandomApply([v2.GaussianBlur(k, tuple(sg * s / 224 for sg in cfg.blur_sigma))], p=cfg.blur_p),
    ])
    xf = x.float() / 255.0
    t_ours = timed(lambda: ours(x), a.iters)
    t_loop = timed(lambda: torch.stack([tv(img) for img in xf]), a.iters)
    print(json.dumps({"device": a.device, "image_size": s, "batch": a.batch,
                      "batched_images_per_s": round(a.batch / t_ours, 1),
                      "torchvision_loop_images_per_s": round(a.batch / t_loop, 1),
                      "batched_vs_loop": round(t_loop / t_ours, 2)}))


if __name__ == "__main__":
    main()
