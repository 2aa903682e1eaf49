"""Encoders and how to load one from a spec string.

Specs understood by :func:`load_encoder` (the ``--encoder`` flag of the CLI):

- ``RUN`` — a pretraining run folder (``encoder.safetensors`` + ``encoder.json``) written by ``dynamo pretrain``
- ``random`` or ``random:SEED`` — ResNet18 at torchvision's random init (seed 0 by default)
- ``imagenet:PATH`` — ResNet18 with ImageNet weights from a local torchvision state dict (.pth or .safetensors)
- ``imagenet`` — the same weights through torchvision's weights API (``ResNet18_Weights.IMAGENET1K_V1``): the file
  in torch.hub's cache (``$TORCH_HOME/hub/checkpoints``), downloaded there once (:func:`imagenet_hub_file`)
- further ``NAME:PATH`` loaders registered in :data:`PRETRAINED_LOADERS` (R3M, VC-1, MVP: dynamo.encoders.pretrained)
"""

from __future__ import annotations

import json
from pathlib import Path

import torch
import torch.nn as nn

from dynamo.errors import DynamoError
from dynamo.utils import file_hash
from dynamo.encoders.pretrained import LOADERS as PRETRAINED_LOADERS, imagenet_hub_file
from dynamo.encoders.resnet import ARCHS, ResNet18Encoder, SmallCNNEncoder  # noqa: F401
from dynamo.encoders.vit import build_vit
from dynamo.encoders.weights import read_state_dict

ENCODER_WEIGHTS = "encoder.safetensors"
ENCODER_CONFIG = "encoder.json"

# PRETRAINED_LOADERS: name -> fn(path) -> nn.Module (R3M, VC-1, MVP: dynamo.encoders.pretrained)


def build_encoder(arch: str = "resnet18", **kwargs) -> nn.Module:
    """An encoder at random init by architecture name: ``resnet18``, ``small_cnn`` or a ViT (``vit_*``)."""
    if arch.startswith("vit_"):  # ViTs (MAE, VC-1, MVP)
        return build_vit(arch, **kwargs)
    if arch not in ARCHS:
        raise DynamoError(f"unknown encoder architecture {arch!r}; known: {', '.join(ARCHS)}")
    return ARCHS[arch](**kwargs)


def load_resnet18_torchvision(path: str | Path) -> ResNet18Encoder:
    """ImageNet ResNet18 from torchvision's state-dict layout (conv1.weight, layer1.0..., fc.* ignored)."""
    sd = read_state_dict(path)
    sd = {k[len("module."):] if k.startswith("module.") else k: v for k, v in sd.items()}
    sd = {k: v for k, v in sd.items() if not k.startswith("fc.")}
    enc = ResNet18Encoder()
    missing, unexpected = enc.net.load_state_dict(sd, strict=False)
    if missing or unexpected:
        raise DynamoError(
            f"{path}: not a torchvision ResNet18 state dict (missing {missing[:3]}..., unexpected {unexpected[:3]}...)"
        )
    return enc


def save_encoder(encoder: nn.Module, run_dir: str | Path, config: dict) -> None:
    """Write encoder.safetensors + encoder.json atomically into run_dir."""
    from dynamo.utils import atomic_path, save_tensors, write_text

    run_dir = Path(run_dir)
    run_dir.mkdir(parents=True, exist_ok=True)
    sd = {k: v.detach().cpu().contiguous() for k, v in encoder.state_dict().items()}
    with atomic_path(run_dir / ENCODER_WEIGHTS) as tmp:
        save_tensors(tmp, sd)
    with atomic_path(run_dir / ENCODER_CONFIG) as tmp:
        write_text(tmp, json.dumps(config, indent=2))


def load_encoder(spec: str, device: str | torch.device = "cpu") -> nn.Module:
    """Encoder from a spec (see module doc), in eval mode, with ``.spec`` and ``.weights_hash`` attributes."""
    spec = str(spec)
    p = Path(spec)
    if p.is_dir():
        cfg_path, w_path = p / ENCODER_CONFIG, p / ENCODER_WEIGHTS
        if not cfg_path.is_file() or not w_path.is_file():
            raise DynamoError(f"{p}: not a pretraining run (needs {ENCODER_WEIGHTS} and {ENCODER_CONFIG})")
        try:
            cfg = json.loads(cfg_path.read_text())
        except json.JSONDecodeError as e:
            raise DynamoError(f"{cfg_path}: corrupt JSON ({e})") from None
        if not isinstance(cfg, dict) or not isinstance(cfg.get("arch_kwargs", {}), dict):
            raise DynamoError(f"{cfg_path}: not an encoder config (expected a JSON object with arch and arch_kwargs)")
        try:
            enc = _build_from_config(cfg)
        except (TypeError, ValueError) as e:   # arch_kwargs the architecture does not take
            raise DynamoError(f"{cfg_path}: cannot build the encoder it describes ({e})") from None
        sd = read_state_dict(w_path)
        try:
            enc.load_state_dict(sd)
        except RuntimeError as e:
            raise DynamoError(f"{w_path}: weights do not fit the encoder in {cfg_path.name} ({str(e).splitlines()[0]})") from None
        digest = file_hash(w_path)
    elif spec == "random" or spec.startswith("random:"):
        text = spec.split(":", 1)[1] if ":" in spec else "0"
        try:
            seed = int(text)
        except ValueError:
            raise DynamoError(f"--encoder {spec}: the seed of random:SEED must be an integer, got {text!r}") from None
        torch.manual_seed(seed)
        enc = ResNet18Encoder()
        digest = f"random-resnet18-{seed}"
    elif spec == "imagenet":            # torchvision's weights API and torch.hub's cache; the same hash as the file
        path = imagenet_hub_file()
        enc = load_resnet18_torchvision(path)
        digest = f"imagenet-{file_hash(path)}"
    elif ":" in spec:
        name, path = spec.split(":", 1)
        if name == "imagenet":
            enc = load_resnet18_torchvision(path)
        else:
            if name not in PRETRAINED_LOADERS:
                raise DynamoError(f"unknown encoder {name!r} in {spec!r}; known: imagenet, random, {', '.join(PRETRAINED_LOADERS) or '(none)'}")
            enc = PRETRAINED_LOADERS[name](path)
        digest = f"{name}-{file_hash(path)}"
    else:
        raise DynamoError(f"{spec}: no such run folder (or use random, imagenet, imagenet:PATH)")
    enc.spec = spec
    enc.weights_hash = digest
    return enc.to(device).eval()


def _build_from_config(cfg: dict) -> nn.Module:
    arch = cfg.get("arch", "resnet18")
    kwargs = cfg.get("arch_kwargs", {})
    if arch == "multiview":  # not used yet: views share one encoder
        arch = cfg["inner_arch"]
    return build_encoder(arch, **kwargs)
