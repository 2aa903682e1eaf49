"""Image augmentations of the contrastive baselines (BYOL, MoCo-v3), batched with per-image random parameters.

torchvision's v2 transforms draw one set of random parameters per call, so a batched tensor would get the same
crop and jitter for every image; these modules draw them per image and apply them in one batched pass (GPU-
friendly at batch 1024). Each op follows torchvision's definition (``torchvision.transforms.v2.functional``):
the tests check brightness, contrast, saturation, hue, grayscale, solarize and flip against it.

    RandomResizedCrop(scale=(0.08, 1), ratio=(3/4, 4/3)) -> output the input's size (bilinear)
    RandomHorizontalFlip(0.5)
    RandomApply(ColorJitter(0.4, 0.4, 0.2, 0.1), p=0.8)   (one random order of the four per batch)
    RandomGrayscale(0.2)
    GaussianBlur(kernel ~ 10% of the image, sigma in (0.1, 2.0) * size / 224), p = 1.0 | 0.1
    RandomSolarize(threshold 0.5), p = 0.0 | 0.2

BYOL (Grill et al. 2020, Table 6) and MoCo-v3 (Chen et al. 2021) use the same two asymmetric views:
view 1 always blurred and never solarised, view 2 blurred with p 0.1 and solarised with p 0.2.
The blur is sized to the image (the papers' 23-px kernel and sigma 0.1..2 are for 224 px), so 64-px frames
are blurred as much, relative to their size, as 224-px ones.

Input: (N, 3, H, W) uint8 or float in [0, 255]; output float in [0, 255] (what the encoders take).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import torch
import torch.nn as nn
import torch.nn.functional as F

GRAY_WEIGHTS = (0.2989, 0.587, 0.114)  # torchvision's rgb_to_grayscale


@dataclass
class AugConfig:
    crop_scale: tuple = (0.08, 1.0)
    crop_ratio: tuple = (3 / 4, 4 / 3)
    flip_p: float = 0.5
    jitter_p: float = 0.8
    brightness: float = 0.4
    contrast: float = 0.4
    saturation: float = 0.2
    hue: float = 0.1
    gray_p: float = 0.2
    blur_p: float = 1.0
    blur_sigma: tuple = (0.1, 2.0)    # at 224 px; scaled by size / 224
    solarize_p: float = 0.0


def byol_views(**overrides) -> tuple[AugConfig, AugConfig]:
    """BYOL's / MoCo-v3's asymmetric pair of view distributions (T and T')."""
    return (AugConfig(blur_p=1.0, solarize_p=0.0, **overrides), AugConfig(blur_p=0.1, solarize_p=0.2, **overrides))


# ---- functional ops with a per-image parameter (x in [0, 1], (N, 3, H, W); f (N,)) ---------------------------
def _b(f: torch.Tensor) -> torch.Tensor:
    return f.view(-1, 1, 1, 1)


def grayscale(x: torch.Tensor) -> torch.Tensor:
    r, g, b = x.unbind(1)
    return (GRAY_WEIGHTS[0] * r + GRAY_WEIGHTS[1] * g + GRAY_WEIGHTS[2] * b).unsqueeze(1)


def adjust_brightness(x, f):
    return (x * _b(f)).clamp(0, 1)


def adjust_contrast(x, f):
    mean = grayscale(x).mean(dim=(1, 2, 3), keepdim=True)
    return (_b(f) * x + (1 - _b(f)) * mean).clamp(0, 1)


def adjust_saturation(x, f):
    return (_b(f) * x + (1 - _b(f)) * grayscale(x)).clamp(0, 1)


def rgb_to_hsv(x: torch.Tensor) -> torch.Tensor:
    """torchvision's _rgb_to_hsv: h = (2 c + (x_{c+1} - x_{c+2}) / (max - min)) / 6 mod 1 for the max channel c
    (r before g before b on ties), s = (max - min) / max, v = max."""
    maxc, c = x.max(dim=1, keepdim=True)                     # first maximum: r, then g, then b
    cr = maxc - x.amin(dim=1, keepdim=True)
    s = cr / torch.where(cr > 0, maxc, torch.ones_like(maxc))
    d = x.roll(-1, dims=1) - x.roll(-2, dims=1)              # (g - b, b - r, r - g)
    h = (2.0 * c + d.gather(1, c) / torch.where(cr > 0, cr, torch.ones_like(cr))) / 6.0
    return torch.cat([torch.fmod(h + 1.0, 1.0), s, maxc], dim=1)


def hsv_to_rgb(x: torch.Tensor) -> torch.Tensor:
    """Channel c = v - v s clamp(min(k, 4 - k), 0, 1), k = (n_c + 6 h) mod 6, n = (5, 3, 1): the sector formula
    of torchvision's _hsv_to_rgb in closed form (one pass over the three channels)."""
    h, s, v = x[:, 0:1], x[:, 1:2], x[:, 2:3]
    n = torch.tensor([5.0, 3.0, 1.0], device=x.device, dtype=x.dtype).view(1, 3, 1, 1)
    k = torch.remainder(n + 6.0 * h, 6.0)
    return v - v * s * torch.minimum(k, 4.0 - k).clamp(0.0, 1.0)


def adjust_hue(x, f):
    """f in [-0.5, 0.5]: rotation of the hue circle."""
    hsv = rgb_to_hsv(x)
    h = torch.remainder(hsv[:, 0] + f.view(-1, 1, 1), 1.0)
    return hsv_to_rgb(torch.stack([h, hsv[:, 1], hsv[:, 2]], dim=1))


def solarize(x, mask, threshold: float = 0.5):
    return torch.where(_b(mask) & (x >= threshold), 1.0 - x, x)


def gaussian_blur(x: torch.Tensor, sigma: torch.Tensor, kernel_size: int) -> torch.Tensor:
    """Separable Gaussian blur with one sigma per image, reflect padding (torchvision's gaussian_blur)."""
    N, C, H, W = x.shape
    half = (kernel_size - 1) * 0.5
    t = torch.linspace(-half, half, kernel_size, device=x.device, dtype=x.dtype)
    k = torch.exp(-0.5 * (t[None] / sigma[:, None]).pow(2))
    k = (k / k.sum(dim=1, keepdim=True)).repeat_interleave(C, dim=0)          # (N C, K)
    pad = kernel_size // 2
    y = F.pad(x.reshape(1, N * C, H, W), (pad, pad, pad, pad), mode="reflect")
    y = F.conv2d(y, k.view(N * C, 1, 1, kernel_size), groups=N * C)
    y = F.conv2d(y, k.view(N * C, 1, kernel_size, 1), groups=N * C)
    return y.view(N, C, H, W)


def resized_crop_boxes(n: int, scale, ratio, generator=None, device=None) -> torch.Tensor:
    """RandomResizedCrop's box sampling for square-normalised images: (n, 4) = (cx, cy, w, h), fractions of the side.

    Like torchvision: up to 10 tries of (area ~ U(scale), log aspect ~ U(log ratio)); images with no valid try
    fall back to the whole image (torchvision's fallback for a square image whose ratio range contains 1).
    """
    tries = 10
    area = torch.empty(n, tries, device=device).uniform_(scale[0], scale[1], generator=generator)
    logr = torch.empty(n, tries, device=device).uniform_(math.log(ratio[0]), math.log(ratio[1]), generator=generator)
    r = logr.exp()
    w, h = (area * r).sqrt(), (area / r).sqrt()
    ok = (w <= 1) & (h <= 1)
    first = torch.where(ok.any(1), ok.float().argmax(1), torch.zeros(n, dtype=torch.long, device=device))
    w = torch.where(ok.any(1), w.gather(1, first[:, None])[:, 0], torch.ones(n, device=device))
    h = torch.where(ok.any(1), h.gather(1, first[:, None])[:, 0], torch.ones(n, device=device))
    u = torch.rand(n, 2, device=device, generator=generator)
    cx, cy = w / 2 + u[:, 0] * (1 - w), h / 2 + u[:, 1] * (1 - h)
    return torch.stack([cx, cy, w, h], dim=1)


def crop_resize(x: torch.Tensor, boxes: torch.Tensor, flip: torch.Tensor | None = None) -> torch.Tensor:
    """Crop each image to its box (cx, cy, w, h in fractions) and resize to the input size, bilinear; optional flip."""
    N = x.shape[0]
    cx, cy, w, h = boxes.unbind(1)
    sx = torch.where(flip, -w, w) if flip is not None else w
    theta = torch.zeros(N, 2, 3, device=x.device, dtype=x.dtype)
    theta[:, 0, 0], theta[:, 0, 2] = sx, 2 * cx - 1
    theta[:, 1, 1], theta[:, 1, 2] = h, 2 * cy - 1
    grid = F.affine_grid(theta, list(x.shape), align_corners=False)
    return F.grid_sample(x, grid, mode="bilinear", padding_mode="border", align_corners=False)


def _on(x: torch.Tensor, mask: torch.Tensor, fn) -> torch.Tensor:
    """fn applied to the images where mask is True only (fn: (n, 3, H, W), idx -> (n, 3, H, W))."""
    idx = mask.nonzero().squeeze(1)
    if idx.numel() == 0:
        return x
    if idx.numel() == x.shape[0]:
        return fn(x, idx)
    out = x.clone()
    out[idx] = fn(x[idx], idx).to(out.dtype)   # ops under bf16 autocast (blur's conv) return bf16
    return out


class Augment(nn.Module):
    """One view distribution: (N, 3, H, W) [0, 255] -> augmented (N, 3, H, W) float [0, 255], per-image randomness."""

    def __init__(self, cfg: AugConfig | None = None):
        super().__init__()
        self.cfg = cfg or AugConfig()

    @torch.no_grad()
    def forward(self, x: torch.Tensor) -> torch.Tensor:
        c = self.cfg
        x = x.float() / 255.0
        N, _, H, W = x.shape
        dev = x.device

        def coin(p):
            return torch.rand(N, device=dev) < p

        def unif(lo, hi):
            return torch.empty(N, device=dev).uniform_(lo, hi)

        boxes = resized_crop_boxes(N, c.crop_scale, c.crop_ratio, device=dev)
        x = crop_resize(x, boxes, flip=coin(c.flip_p))

        # ColorJitter (brightness, contrast, saturation, hue) in one random order, on the jittered images
        jit = coin(c.jitter_p)
        factors = {"brightness": unif(max(0.0, 1 - c.brightness), 1 + c.brightness),
                   "contrast": unif(max(0.0, 1 - c.contrast), 1 + c.contrast),
                   "saturation": unif(max(0.0, 1 - c.saturation), 1 + c.saturation),
                   "hue": unif(-c.hue, c.hue)}
        ops = {"brightness": adjust_brightness, "contrast": adjust_contrast, "saturation": adjust_saturation,
               "hue": adjust_hue}
        strengths = {"brightness": c.brightness, "contrast": c.contrast, "saturation": c.saturation, "hue": c.hue}
        names = list(ops)
        for i in torch.randperm(4).tolist():
            name = names[i]
            if strengths[name] > 0:
                x = _on(x, jit, lambda y, idx, n=name: ops[n](y, factors[n][idx]))

        x = _on(x, coin(c.gray_p), lambda y, idx: grayscale(y).expand(-1, 3, -1, -1))

        size = min(H, W)
        k = max(3, int(round(0.1 * size)) // 2 * 2 + 1)
        lo, hi = (sg * size / 224.0 for sg in c.blur_sigma)
        sigma = unif(lo, hi).clamp_min(1e-3)
        x = _on(x, coin(c.blur_p), lambda y, idx: gaussian_blur(y, sigma[idx], k))

        x = _on(x, coin(c.solarize_p), lambda y, idx: solarize(y, torch.ones(len(idx), dtype=torch.bool, device=dev)))
        return x.clamp(0, 1) * 255.0
