"""Hand-written code vs the maintained library that does the same job, timed on the same batch in one run.

1. Augmentations: dynamo.ssl.augment.Augment (BYOL's view 1 and view 2) vs the same pipeline in kornia.augmentation
   (RandomResizedCrop, RandomHorizontalFlip, ColorJitter (torchvision's formulas), RandomGrayscale,
   RandomGaussianBlur, RandomSolarize), per-image random parameters in both. The random draws differ, so outputs
   are compared op by op with the same parameters (blur with one sigma per image, hue, saturation, grayscale).
2. ViT: dynamo.encoders.vit.ViTEncoder vs timm's VisionTransformer with the same architecture, our state dict
   loaded into it (strict), and timm fed our normalised input: max |difference| of the cls embeddings, parameter
   counts, then forward time.

kornia and timm are not dependencies of dynamo: install them (or put them on PYTHONPATH) to run this.

    OMP_NUM_THREADS=1 python benchmarks/libraries.py [--iters 5] [--threads 1] [--json]

Ratios are library time / ours: above 1 means ours is faster.
"""

import argparse
import json
import math
import time

import numpy as np
import torch


def timed_pair(f_ours, f_lib, iters):
    """Median seconds of each, the two alternated call by call (the cores are shared: load hits both alike)."""
    ts = ([], [])
    with torch.no_grad():
        f_ours(), f_lib()                 # warm-up
        for i in range(2 * iters):
            fn, store = (f_ours, ts[0]) if i % 2 == 0 else (f_lib, ts[1])
            t = time.perf_counter()
            fn()
            store.append(time.perf_counter() - t)
    return float(np.median(ts[0])), float(np.median(ts[1]))


def kornia_pipeline(cfg, size):
    import kornia.augmentation as K

    k = max(3, int(round(0.1 * size)) // 2 * 2 + 1)          # the kernel and sigma rule of dynamo.ssl.augment
    lo, hi = (max(sg * size / 224.0, 1e-3) for sg in cfg.blur_sigma)
    ops = [K.RandomResizedCrop((size, size), scale=cfg.crop_scale, ratio=cfg.crop_ratio),
           K.RandomHorizontalFlip(p=cfg.flip_p),
           K.ColorJitter(cfg.brightness, cfg.contrast, cfg.saturation, cfg.hue, p=cfg.jitter_p),
           K.RandomGrayscale(p=cfg.gray_p),
           K.RandomGaussianBlur((k, k), (lo, hi), p=cfg.blur_p)]
    if cfg.solarize_p > 0:
        ops.append(K.RandomSolarize(thresholds=0.0, additions=0.0, p=cfg.solarize_p))   # threshold exactly 0.5
    seq = torch.nn.Sequential(*ops)
    return lambda x: seq(x.float() / 255.0) * 255.0          # same contract as ours: [0, 255] in and out


def check_ops(size):
    """Max |ours - kornia| of each op at the same parameters, on random images in [0, 1]; kornia's functions are
    the ones its ColorJitter applies (torchvision's formulas)."""
    import kornia
    import kornia.enhance as E

    from dynamo.ssl import augment as A

    g = torch.Generator().manual_seed(0)
    x = torch.rand(8, 3, size, size, generator=g)
    f = torch.rand(8, generator=g)
    k = max(3, int(round(0.1 * size)) // 2 * 2 + 1)
    sigma = 0.1 + 2.0 * f
    blur_k = kornia.filters.gaussian_blur2d(x, (k, k), torch.stack([sigma, sigma], 1), border_type="reflect")
    hue = (f - 0.5) * 0.2
    return {
        "blur_per_image_sigma": (A.gaussian_blur(x, sigma, k) - blur_k).abs().max().item(),
        "hue": (A.adjust_hue(x, hue) - kornia.enhance.adjust_hue(x, hue * 2 * math.pi)).abs().max().item(),
        "brightness": (A.adjust_brightness(x, 0.5 + f)
                       - E.adjust_brightness_accumulative(x, 0.5 + f)).abs().max().item(),
        "contrast": (A.adjust_contrast(x, 0.5 + f)
                     - E.adjust_contrast_with_mean_subtraction(x, 0.5 + f)).abs().max().item(),
        "saturation": (A.adjust_saturation(x, 0.5 + f)
                       - E.adjust_saturation_with_gray_subtraction(x, 0.5 + f)).abs().max().item(),
        "grayscale (torchvision's 0.2989 vs kornia's 0.299)":
            (A.grayscale(x) - kornia.color.rgb_to_grayscale(x)).abs().max().item(),
    }


def bench_augment(a):
    from dynamo.ssl.augment import Augment, byol_views

    out = {}
    for size, batch in ((64, 128), (224, 32)):
        x = torch.randint(0, 256, (batch, 3, size, size), dtype=torch.uint8)
        row = {}
        for name, cfg in zip(("view1", "view2"), byol_views()):
            ours, lib = Augment(cfg), kornia_pipeline(cfg, size)
            assert lib(x).shape == ours(x).shape
            t_ours, t_lib = timed_pair(lambda: ours(x), lambda: lib(x), a.iters)
            row[name] = {"ours_ms": round(1e3 * t_ours, 1), "kornia_ms": round(1e3 * t_lib, 1),
                         "kornia_over_ours": round(t_lib / t_ours, 2)}
        out[f"{size}px_batch{batch}"] = row
    out["max_abs_diff_same_params"] = {k: float(f"{v:.2e}") for k, v in check_ops(64).items()}
    return out


def timm_twin(ours):
    """timm's VisionTransformer with our architecture and our weights (strict load)."""
    from timm.models.vision_transformer import VisionTransformer

    d = ours.embed_dim
    m = VisionTransformer(img_size=ours.img_size, patch_size=ours.patch_size, embed_dim=d,
                          depth=len(ours.blocks), num_heads=ours.blocks[0].attn.num_heads,
                          mlp_ratio=ours.blocks[0].mlp.fc1.out_features / d, qkv_bias=True, num_classes=0,
                          global_pool="token", dynamic_img_size=True)
    missing, unexpected = m.load_state_dict(ours.state_dict(), strict=True)
    assert not missing and not unexpected
    return m.eval()


def bench_vit(a):
    from dynamo.encoders.vit import build_vit

    out = {}
    for arch, size, batch, kw in (("vit_tiny", 64, 64, {}), ("vit_s16", 224, 8, {}), ("vit_tiny", 96, 64, {})):
        torch.manual_seed(0)
        ours = build_vit(arch, **kw).eval()
        lib = timm_twin(ours)
        x = torch.randint(0, 256, (batch, 3, size, size)).float()
        with torch.no_grad():
            diff = (ours(x) - lib(ours.prepare(x))).abs().max().item()
        n_ours = sum(p.numel() for p in ours.parameters())
        n_lib = sum(p.numel() for p in lib.parameters())
        t_ours, t_lib = timed_pair(lambda: ours(x), lambda: lib(ours.prepare(x)), a.iters)
        out[f"{arch}_{size}px_batch{batch}"] = {
            "params_ours": n_ours, "params_timm": n_lib, "max_abs_diff_cls": float(f"{diff:.2e}"),
            "ours_ms": round(1e3 * t_ours, 1), "timm_ms": round(1e3 * t_lib, 1),
            "timm_over_ours": round(t_lib / t_ours, 2)}
    return out


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--iters", type=int, default=5)
    ap.add_argument("--threads", type=int, default=1)
    ap.add_argument("--json", action="store_true")
    a = ap.parse_args()
    torch.set_num_threads(a.threads)
    import kornia
    import timm

    res = {"torch": torch.__version__, "kornia": kornia.__version__, "timm": timm.__version__,
           "threads": a.threads, "iters": a.iters, "augment": bench_augment(a), "vit": bench_vit(a)}
    print(json.dumps(res, indent=None if a.json else 1))


if __name__ == "__main__":
    main()
