"""Normalisation from dataset statistics, kept as buffers so it travels with the weights.

- embeddings (and proprioception): z-score, ``(x - mean) / std`` per dimension (std floored at 1e-2 x its mean,
  so constant dimensions of an embedding do not blow up);
- actions: min-max to [-1, 1] per dimension, as Diffusion Policy does (a span floored at 1e-4).
"""

from __future__ import annotations

import numpy as np
import torch
import torch.nn as nn


class Normalizer(nn.Module):
    """y = (x - shift) / scale, per last dimension; ``unnormalize`` inverts it."""

    def __init__(self, dim: int):
        super().__init__()
        self.register_buffer("shift", torch.zeros(dim))
        self.register_buffer("scale", torch.ones(dim))

    @classmethod
    def zscore(cls, x: np.ndarray) -> "Normalizer":
        x = np.asarray(x, dtype=np.float64).reshape(-1, np.shape(x)[-1])
        n = cls(x.shape[1])
        std = x.std(0)
        std = np.maximum(std, 1e-2 * max(float(std.mean()), 1e-6))
        n.shift.copy_(torch.as_tensor(x.mean(0), dtype=torch.float32))
        n.scale.copy_(torch.as_tensor(std, dtype=torch.float32))
        return n

    @classmethod
    def minmax(cls, x: np.ndarray) -> "Normalizer":
        x = np.asarray(x, dtype=np.float64).reshape(-1, np.shape(x)[-1])
        n = cls(x.shape[1])
        lo, hi = x.min(0), x.max(0)
        half = np.maximum((hi - lo) / 2, 1e-4)
        n.shift.copy_(torch.as_tensor((hi + lo) / 2, dtype=torch.float32))
        n.scale.copy_(torch.as_tensor(half, dtype=torch.float32))
        return n

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        return (x - self.shift) / self.scale

    def unnormalize(self, y: torch.Tensor) -> torch.Tensor:
        return y * self.scale + self.shift
