"""The Objective protocol: all that the one trainer (dynamo.train) needs from DynaMo or a baseline.

An objective is an ``nn.Module`` with

- ``encoder``: the module whose weights are the representation (saved as ``encoder.safetensors``);
- ``window``: how many consecutive frames each sample holds (DynaMo: obs_context; BYOL: 1; BYOL-T: 2; ...);
- ``forward(batch) -> dict``: scalar tensors; the trainer minimises ``out["loss"]`` and logs every other
  entry (``embed_std`` feeds the collapse guard). ``batch`` is a dict:

    ``frames``  (B, T, V, 3, H, W) uint8  T = window consecutive frames of one episode, V camera views
    ``action``  (B, T, da) float32        when the dataset has actions (only ground-truth-action variants use it)
    ``state``   (B, T, ds) float32        when the dataset has states (never used for pretraining)

- ``on_step(step, total_steps)``: called after each optimiser step (EMA target updates and schedules);
- ``encoder_config() -> dict``: what ``dynamo.encoders.load_encoder`` needs to rebuild the encoder
  (``{"arch": "resnet18", "arch_kwargs": {}}``).
"""

from __future__ import annotations

import torch
import torch.nn as nn


class Objective(nn.Module):
    encoder: nn.Module
    window: int = 1

    def forward(self, batch: dict) -> dict:  # pragma: no cover - interface
        raise NotImplementedError

    def on_step(self, step: int, total_steps: int) -> None:
        pass

    def configure_optimizer(self, cfg):
        """The optimiser the trainer steps: AdamW over the trainable parameters (fused where it can be). BYOL and
        MoCo-v3 override it with LARS, MAE with AdamW without decay on norms, biases and tokens."""
        from dynamo.utils import make_adamw

        return make_adamw([p for p in self.parameters() if p.requires_grad], cfg.lr, tuple(cfg.betas),
                          cfg.weight_decay)

    def encoder_config(self) -> dict:
        return dict(getattr(self, "_encoder_config", {"arch": "resnet18", "arch_kwargs": {}}))

    # ---- helpers shared by objectives ----
    def encode_frames(self, frames: torch.Tensor, encoder: nn.Module | None = None) -> torch.Tensor:
        """(B, T, V, 3, H, W) uint8 -> (B, T, V, D) embeddings, all frames through the encoder in one batch."""
        enc = encoder if encoder is not None else self.encoder
        B, T, V = frames.shape[:3]
        s = enc(frames.flatten(0, 2))
        return s.view(B, T, V, -1)


def embedding_std(s: torch.Tensor) -> torch.Tensor:
    """Mean over dimensions of the per-dimension std of a batch of embeddings (N, D)."""
    s = s.detach().float().reshape(-1, s.shape[-1])
    return s.std(dim=0).mean()


def direction_std(s: torch.Tensor) -> torch.Tensor:
    """Spread of embedding *directions*, the collapse signal for cosine losses: the per-dimension std of the
    L2-normalised embeddings times sqrt(D). About 1 for directions spread evenly over D dims, 0 when every
    embedding points the same way (a scale-free "embedding std")."""
    s = s.detach().float().reshape(-1, s.shape[-1])
    n = torch.nn.functional.normalize(s, dim=-1)
    return n.std(dim=0).mean() * s.shape[-1] ** 0.5
