"""Image encoders f: o_t -> s_t.

Every encoder takes images as uint8 or float tensors in [0, 255], shape (B, 3, H, W), and returns (B, embed_dim).
Normalisation (ImageNet mean/std) happens inside, so callers never normalise.
"""

from __future__ import annotations

import torch
import torch.nn as nn
import torchvision

from dynamo.encoders.layers import Normalize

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
    """A 4-stage CNN for fast tests and small CPU runs: (B, 3, H, W) -> (B, embed_dim).

    norm="group": GroupNorm + a final Linear (no batch statistics: DDP-equality tests).
    norm="batch": ResNet-like ending, conv -> BatchNorm -> ReLU -> global average pool, embed_dim channels,
    no Linear; about 15x cheaper than ResNet18 at 64 px, with the same kind of final layer.
    """

    def __init__(self, embed_dim: int = 64, width: int = 32, norm: str = "group"):
        super().__init__()
        self.embed_dim = embed_dim
        self.normalize = Normalize()
        c = width
        if norm == "group":
            def nl(ch):
                return nn.GroupNorm(8, ch)
        elif norm == "batch":
            nl = nn.BatchNorm2d
        else:
            raise ValueError(f"norm must be 'group' or 'batch', got {norm!r}")
        last = 4 * c if norm == "group" else embed_dim
        layers = [
            nn.Conv2d(3, c, 3, 2, 1), nl(c), nn.ReLU(),
            nn.Conv2d(c, 2 * c, 3, 2, 1), nl(2 * c), nn.ReLU(),
            nn.Conv2d(2 * c, 2 * c, 3, 1, 1), nl(2 * c), nn.ReLU(),
            nn.Conv2d(2 * c, 4 * c, 3, 2, 1), nl(4 * c), nn.ReLU(),
            nn.Conv2d(4 * c, last, 3, 2, 1), nl(last), nn.ReLU(),
            nn.AdaptiveAvgPool2d(1), nn.Flatten(),
        ]
        if norm == "group":
            layers.append(nn.Linear(4 * c, embed_dim))
        self.net = nn.Sequential(*layers)

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        return self.net(self.normalize(x))


ARCHS = {"resnet18": ResNet18Encoder, "small_cnn": SmallCNNEncoder}
