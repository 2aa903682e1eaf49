"""Image encoders f: o_t -> s_t.

Every encoder takes images as uint8 or float tensors in [0, 255], shape (B, 3, H, W), and returns (B, embed_dim).
Normalisation (ImageNet mean/std) happens inside, so callers never normalise.
"""

from __future__ import annotations

import torch
import torch.nn as nn
import torchvision

IMAGENET_MEAN = (0.485, 0.456, 0.406)
IMAGENET_STD = (0.229, 0.224, 0.225)


class Normalize(nn.Module):
    def __init__(self, mean=IMAGENET_MEAN, std=IMAGENET_STD):
        super().__init__()
        self.register_buffer("mean", torch.tensor(mean).view(1, 3, 1, 1) * 255.0, persistent=False)
        self.register_buffer("std", torch.tensor(std).view(1, 3, 1, 1) * 255.0, persistent=False)

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        return (x.float() - self.mean) / self.std


class ResNet18Encoder(nn.Module):
    """torchvision ResNet18 with the classifier removed: (B, 3, H, W) -> (B, 512)."""

    embed_dim = 512

    def __init__(self):
        super().__init__()
        self.normalize = Normalize()
        net = torchvision.models.resnet18(weights=None)
        net.fc = nn.Identity()
        self.net = net

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        return self.net(self.normalize(x))


class SmallCNNEncoder(nn.Module):
    """A 4-layer CNN for fast tests and tiny CPU runs: (B, 3, H, W) -> (B, embed_dim)."""

    def __init__(self, embed_dim: int = 64, width: int = 32):
        super().__init__()
        self.embed_dim = embed_dim
        self.normalize = Normalize()
        c = width
        self.net = nn.Sequential(
            nn.Conv2d(3, c, 3, 2, 1), nn.GroupNorm(8, c), nn.ReLU(),
            nn.Conv2d(c, 2 * c, 3, 2, 1), nn.GroupNorm(8, 2 * c), nn.ReLU(),
            nn.Conv2d(2 * c, 2 * c, 3, 2, 1), nn.GroupNorm(8, 2 * c), nn.ReLU(),
            nn.Conv2d(2 * c, 4 * c, 3, 2, 1), nn.GroupNorm(8, 4 * c), nn.ReLU(),
            nn.AdaptiveAvgPool2d(1), nn.Flatten(), nn.Linear(4 * c, embed_dim),
        )

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        return self.net(self.normalize(x))


ARCHS = {"resnet18": ResNet18Encoder, "small_cnn": SmallCNNEncoder}


def build_encoder(arch: str = "resnet18", **kwargs) -> nn.Module:
    if arch not in ARCHS:
        from dynamo import DynamoError

        raise DynamoError(f"unknown encoder architecture {arch!r}; known: {', '.join(ARCHS)}")
    return ARCHS[arch](**kwargs)
