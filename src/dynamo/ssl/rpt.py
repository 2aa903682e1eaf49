"""RPT (Radosavovic et al. 2023, "Robot learning with sensorimotor pre-training"), on observation tokens only.

RPT masks tokens of a sensorimotor sequence and a transformer reconstructs them; the paper's baseline uses the
observation tokens (no proprioception or actions). Here each frame of a window is one token from the
trainable encoder:

    s_t = f_theta(o_t), t = 1..h                   observation tokens            (B, h, d)
    M   ~ random subset of the positions (mask_ratio of them, at least one masked and one visible)
    u_t = mask_token if t in M else s_t            masked sequence
    s^  = T(u)                                     bidirectional transformer (dynamo.ssl.transformer, causal=False)
    s*_t = f_xi(o_t)                               target: EMA encoder (no gradient), MoCo-v3 schedule
    L   = mean_{t in M} 1 - cos(s^_t, s*_t)

RPT reconstructs the latents of a frozen pretrained encoder; with the encoder trained here, the target is
its momentum copy (as in data2vec / BYOL), which keeps the objective from collapsing. Views are folded into
the batch (one sequence per view).
"""

from __future__ import annotations

from dataclasses import dataclass

import torch
import torch.nn as nn
import torch.nn.functional as F

from dynamo.encoders import build_encoder
from dynamo.ssl.base import Objective, embedding_std
from dynamo.ssl.ema import ema_update, make_target, moco_beta
from dynamo.ssl.heads import method_options
from dynamo.ssl.transformer import CausalTransformer, TransformerConfig

DEFAULTS = dict(optimizer="adamw", lr=1e-4, weight_decay=0.0, batch_size=64, ema_beta=0.99)


@dataclass
class RPTOptions:
    window: int | None = None     # tokens per sequence; None: cfg.obs_context
    mask_ratio: float = 0.5
    target: str = "ema"           # ema | stopgrad (sg(s), collapses more easily)


class RPT(Objective):
    def __init__(self, cfg, opts: RPTOptions):
        super().__init__()
        self.cfg, self.opts = cfg, opts
        self.window = opts.window or cfg.obs_context
        if self.window < 2:
            from dynamo.errors import DynamoError

            raise DynamoError("rpt: needs sequences of at least 2 observation tokens")
        self._encoder_config = {"arch": cfg.arch, "arch_kwargs": dict(cfg.arch_kwargs)}
        self.encoder = build_encoder(cfg.arch, **cfg.arch_kwargs)
        d = self.encoder.embed_dim
        self.mask_token = nn.Parameter(torch.zeros(1, 1, d))
        nn.init.normal_(self.mask_token, std=0.02)
        self.transformer = CausalTransformer(TransformerConfig(
            in_dim=d, out_dim=d, block_size=self.window, n_layer=cfg.n_layer, n_head=cfg.n_head, n_embd=cfg.n_embd,
            causal=False))
        self.target_encoder = make_target(self.encoder) if opts.target == "ema" else None

    def mask(self, n: int, h: int, device) -> torch.Tensor:
        """(n, h) bool, True = masked; round(mask_ratio * h) positions, clamped to [1, h - 1]."""
        k = min(max(1, int(round(self.opts.mask_ratio * h))), h - 1)
        ranks = torch.rand(n, h, device=device).argsort(dim=1).argsort(dim=1)
        return ranks < k

    def forward(self, batch: dict) -> dict:
        o = batch["frames"]                                   # (B, h, V, 3, H, W)
        B, h, V = o.shape[:3]
        s = self.encode_frames(o).float()                     # (B, h, V, d)
        d = s.shape[-1]
        s = s.permute(0, 2, 1, 3).reshape(B * V, h, d)
        if self.target_encoder is not None:
            with torch.no_grad():
                s_star = self.encode_frames(o, self.target_encoder).float().permute(0, 2, 1, 3).reshape(B * V, h, d)
        else:
            s_star = s.detach()
        M = self.mask(B * V, h, o.device)                     # (B V, h)
        u = torch.where(M[..., None], self.mask_token.to(s.dtype).expand(B * V, h, d), s)
        s_hat = self.transformer(u)
        err = 1.0 - F.cosine_similarity(s_hat.float(), s_star, dim=-1)   # (B V, h)
        loss = (err * M).sum() / M.sum()
        return {"loss": loss, "embed_std": embedding_std(s)}

    def on_step(self, step: int, total_steps: int) -> None:
        if self.target_encoder is not None:
            ema_update(self.target_encoder, self.encoder, moco_beta(step, total_steps, self.cfg.ema_beta))


def build(cfg, n_views: int = 1, action_dim: int = 0) -> RPT:
    return RPT(cfg, method_options(cfg, RPTOptions))
