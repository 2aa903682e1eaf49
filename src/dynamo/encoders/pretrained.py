"""Pretrained representations (paper Table 1): R3M, VC-1 and MVP from local files in their release layouts.

Each loader reads the file its project publishes, maps its keys onto our encoders and checks that every weight
found a place (a file of another layout is an error, not a silent partial load). Nothing is downloaded, except
for ``imagenet`` named without a path: :func:`imagenet_hub_file` gets torchvision's file through its weights API
(``ResNet18_Weights.IMAGENET1K_V1``), which keeps it in torch.hub's cache (``$TORCH_HOME/hub/checkpoints``).

    r3m:PATH   R3M (Nair et al. 2022), facebookresearch/r3m ``model.pt``: {"r3m": state dict} with keys
               ``module.convnet.<torchvision ResNet key>`` (+ ``module.lang_enc.*`` / ``module.lang_rew.*``, the
               language head, dropped). ResNet18, 34 or 50, told apart by the keys. R3M feeds the ResNet
               [0, 1] images normalised with ImageNet statistics, which is what our encoders do to [0, 255] input.
    vc1:PATH   VC-1 (Majumdar et al. 2023), facebookresearch/eai-vc ``vc1_vitb.pth``: {"model": MAE state dict}
               in timm's ViT layout (cls_token, pos_embed, patch_embed.proj, blocks.i.*, norm; decoder_* and
               mask_token dropped). Output: the final-norm cls token; images resized to the model's 224 px.
    mvp:PATH   MVP (Xiao et al. 2022; Radosavovic et al. 2022), ir413/mvp ``mae_pretrain_egosoup_vit_base.pth``:
               {"model": ViT state dict}, the same layout; MVP's ViT-S uses 12 heads (its vit_s16), ViT-B 12,
               ViT-L 16. Output: the final-norm cls token.

Its :data:`LOADERS` are :data:`dynamo.encoders.PRETRAINED_LOADERS`, so
``load_encoder("vc1:/path/vc1_vitb.pth")`` works from every CLI verb.
"""

from __future__ import annotations

import argparse
import re
from pathlib import Path

import torch
import torch.nn as nn
import torchvision

from dynamo.errors import DynamoError
from dynamo.encoders.layers import Normalize
from dynamo.encoders.resnet import ResNet18Encoder
from dynamo.encoders.vit import ViTEncoder
from dynamo.encoders.weights import read_state_dict

PUBLISHED = {   # where each representation's weights file is published (nothing is downloaded here)
    "imagenet": "torchvision's resnet18-f37072fd.pth (https://download.pytorch.org/models/resnet18-f37072fd.pth)",
    "r3m": ("model.pt of r3m_18 / r3m_34 / r3m_50 from https://github.com/facebookresearch/r3m (the Google Drive "
            "links in r3m/__init__.py; r3m_50: https://drive.google.com/uc?id=1Xu0ssuG0N1zjZS54wmWzJ7-nb0-7XzbA, "
            "r3m_18: https://drive.google.com/uc?id=1A1ic-p4KtYlKXdXHcV2QV0cUzI4kn0u-)"),
    "vc1": "vc1_vitb.pth from https://dl.fbaipublicfiles.com/eai-vc/vc1_vitb.pth (https://github.com/facebookresearch/eai-vc)",
    "mvp": ("mae_pretrain_egosoup_vit_base.pth (vitb-mae-egosoup) from "
            "https://berkeley.box.com/shared/static/0ckepd2ja3pi570z89ogd899cn387yut.pth (https://github.com/ir413/mvp)"),
}


def imagenet_hub_file(progress: bool = True) -> Path:
    """torchvision's ImageNet ResNet18 weights file in torch.hub's cache, downloaded there first if it is missing
    (by torchvision's weights API, which checks the sha256 prefix in the file name as its model builders do);
    offline without it, one line that says how to pass a local file instead."""
    from urllib.parse import urlparse

    from torch.hub import get_dir
    from torchvision.models import ResNet18_Weights

    weights = ResNet18_Weights.IMAGENET1K_V1
    path = Path(get_dir()) / "checkpoints" / Path(urlparse(weights.url).path).name
    if not path.is_file():
        try:
            weights.get_state_dict(progress=progress, check_hash=True)   # torch.hub.load_state_dict_from_url
        except Exception as e:  # URLError offline, RuntimeError on a wrong hash, OSError on a full disk
            why = f"{type(e).__name__}: {str(e).splitlines()[0][:160]}" if str(e) else type(e).__name__
            raise DynamoError(f"imagenet: {path.name} is not in torch.hub's cache ({path.parent}) and the download "
                              f"failed ({why}); pass a local file instead: imagenet:PATH (the file is "
                              f"{weights.url})") from None
        if not path.is_file():
            raise DynamoError(f"imagenet: torch.hub reported no error but {path} is missing")
    return path


def _read(name: str, path) -> dict[str, torch.Tensor]:
    path = Path(path)
    if not path.is_file():
        raise DynamoError(f"{path}: {name} weights file not found; it needs {PUBLISHED[name]}")
    # MAE-style checkpoints may carry their argparse.Namespace of training arguments beside the weights
    with torch.serialization.safe_globals([argparse.Namespace]):
        sd = read_state_dict(path)
    return {k: v for k, v in sd.items() if torch.is_tensor(v)}


def _load_strict(module: nn.Module, sd: dict, name: str, path) -> None:
    missing, unexpected = module.load_state_dict(sd, strict=False)
    if missing or unexpected:
        raise DynamoError(f"{path}: not a {name} checkpoint in its release layout "
                          f"(missing {sorted(missing)[:3]}, unexpected {sorted(unexpected)[:3]})")
    try:
        module.load_state_dict(sd, strict=True)
    except RuntimeError as e:  # shape mismatches
        raise DynamoError(f"{path}: {name} weights do not fit ({str(e).splitlines()[-1].strip()[:200]})") from None


# ---- R3M ----------------------------------------------------------------------------------------------------
class ResNetEncoder(nn.Module):
    """torchvision ResNet-34/50 without the classifier, [0, 255] input: (B, 3, H, W) -> (B, 512 | 2048)."""

    def __init__(self, depth: int = 50):
        super().__init__()
        self.normalize = Normalize()
        net = getattr(torchvision.models, f"resnet{depth}")(weights=None)
        self.embed_dim = net.fc.in_features
        net.fc = nn.Identity()
        self.net = net

    def forward(self, x):
        return self.net(self.normalize(x))


def _resnet_depth(keys) -> int:
    blocks3 = {int(m.group(1)) for k in keys if (m := re.match(r"layer3\.(\d+)\.", k))}
    n3 = max(blocks3) + 1 if blocks3 else 0
    bottleneck = any(k.startswith("layer1.0.conv3.") for k in keys)
    depth = {(False, 2): 18, (False, 6): 34, (True, 6): 50, (True, 23): 101}.get((bottleneck, n3))
    if depth is None:
        raise DynamoError(f"R3M: cannot tell the ResNet depth from the keys (layer3 has {n3} blocks)")
    return depth


def load_r3m(path) -> nn.Module:
    sd = _read("r3m", path)
    conv = {}
    for k, v in sd.items():
        k = k[len("module."):] if k.startswith("module.") else k
        if k.startswith(("lang_enc.", "lang_rew.")):
            continue                                       # the language head of R3M's training objective
        if not k.startswith("convnet."):
            raise DynamoError(f"{path}: not an R3M checkpoint (key {k!r} is outside module.convnet.)")
        conv[k[len("convnet."):]] = v
    if not conv:
        raise DynamoError(f"{path}: no module.convnet.* weights: not an R3M checkpoint")
    depth = _resnet_depth(conv)
    enc = ResNet18Encoder() if depth == 18 else ResNetEncoder(depth)  # ResNet18: the same layout as arch resnet18
    _load_strict(enc.net, {k: v for k, v in conv.items() if not k.startswith("fc.")}, f"R3M ResNet{depth}", path)
    enc.arch = "resnet18" if depth == 18 else f"resnet{depth}"
    return enc


# ---- VC-1 and MVP (timm ViT layout) --------------------------------------------------------------------------
VC1_HEADS = {384: 6, 768: 12, 1024: 16}      # eai-vc vit_small / base / large
MVP_HEADS = {384: 12, 768: 12, 1024: 16}     # ir413/mvp vit_s16 / b16 / l16


def vit_from_state_dict(sd: dict, heads: dict, name: str, path) -> ViTEncoder:
    """Build the ViT that a timm-layout state dict describes (width, depth, patch, image size) and load it."""
    try:
        D = sd["cls_token"].shape[-1]
        w = sd["patch_embed.proj.weight"]
        n_pos = sd["pos_embed"].shape[1]
    except KeyError as e:
        raise DynamoError(f"{path}: not a {name} ViT checkpoint (no {e.args[0]})") from None
    patch = w.shape[-1]
    depth = len({int(m.group(1)) for k in sd if (m := re.match(r"blocks\.(\d+)\.", k))})
    grid = int(round((n_pos - 1) ** 0.5))
    if grid * grid != n_pos - 1:
        raise DynamoError(f"{path}: pos_embed has {n_pos} rows, not 1 + a square grid")
    mlp_ratio = sd["blocks.0.mlp.fc1.weight"].shape[0] / D if depth else 4.0
    kwargs = dict(img_size=grid * patch, patch_size=patch, embed_dim=D, depth=depth,
                  num_heads=heads.get(D, max(1, D // 64)), mlp_ratio=mlp_ratio,
                  qkv_bias="blocks.0.attn.qkv.bias" in sd, input_size=grid * patch)
    enc = ViTEncoder(**kwargs)
    _load_strict(enc, sd, name, path)
    enc.pos_embed.requires_grad_(False)
    enc.arch, enc.arch_kwargs = "vit", kwargs      # what its random init is built from (probe --plot)
    return enc


def _mae_encoder_keys(sd: dict) -> dict:
    sd = {k[len("module."):] if k.startswith("module.") else k: v for k, v in sd.items()}
    return {k: v for k, v in sd.items() if "decoder" not in k and "mask_token" not in k and not k.startswith("head.")}


def load_vc1(path) -> ViTEncoder:
    return vit_from_state_dict(_mae_encoder_keys(_read("vc1", path)), VC1_HEADS, "VC-1", path)


def load_mvp(path) -> ViTEncoder:
    return vit_from_state_dict(_mae_encoder_keys(_read("mvp", path)), MVP_HEADS, "MVP", path)


LOADERS = {"r3m": load_r3m, "vc1": load_vc1, "mvp": load_mvp}   # dynamo.encoders.PRETRAINED_LOADERS
