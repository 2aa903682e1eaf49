"""MoCo-v3 (Chen, Xie & He 2021) on the demonstrations, ResNet18 backbone.

    v1, v2 = t(x), t'(x)                         BYOL's asymmetric augmentations (dynamo.ssl.augment)
    q_i = h(g(f(v_i)))                           query: encoder f, projector g, predictor h
    k_i = g_m(f_m(v_i))                          key: momentum encoder (EMA of f, g), no gradient
    ctr(q, k) = CE( (q/|q|) (k/|k|)^T / T, labels = diag ) * 2T      InfoNCE over the batch, temperature T
    L = ctr(q1, k2) + ctr(q2, k1)
    m: 0.99 -> 1 along a half cosine (MoCo-v3's --moco-m-cos)

Heads as in MoCo-v3 for ResNets: projector Linear(4096, no bias)-BN-ReLU-Linear(256)-BN(no affine), predictor
Linear(4096)-BN-ReLU-Linear(256); T = 1.0 (the ResNet setting of the official code; 0.2 is its ViT setting).
Hyperparameters: Table 14 (LARS, base lr 0.6 for batch 256 scaled linearly as the official code does,
momentum 0.9, wd 1e-6, batch 1024, 200 epochs), 10 warmup epochs. Under DDP the keys of this process only
are the negatives (the official code gathers keys from every process; noted as a deviation).
"""

from __future__ import annotations

from dataclasses import dataclass

import torch
import torch.nn.functional as F

from dynamo.encoders import build_encoder
from dynamo.ssl.augment import Augment, byol_views
from dynamo.ssl.base import Objective, embedding_std
from dynamo.ssl.ema import ema_update, make_target, moco_beta
from dynamo.ssl.heads import method_options, projection_mlp
from dynamo.ssl.lars import lars_for

DEFAULTS = dict(optimizer="lars", lr=0.6, weight_decay=1e-6, batch_size=1024, epochs=200, warmup_epochs=10,
                grad_clip=0.0, ema_beta=0.99, schedule="cosine")


@dataclass
class MoCoOptions:
    mlp_dim: int = 4096
    dim: int = 256
    temperature: float = 1.0
    crop_min: float = 0.08
    lr_batch_scaling: bool = True
    momentum: float = 0.9           # LARS momentum (Table 14)


def contrastive_loss(q: torch.Tensor, k: torch.Tensor, temperature: float) -> torch.Tensor:
    """InfoNCE with the matching key as the positive and the batch's other keys as negatives, scaled by 2T."""
    q, k = F.normalize(q.float(), dim=1), F.normalize(k.float(), dim=1)
    logits = q @ k.T / temperature                                   # (N, N)
    labels = torch.arange(q.shape[0], device=q.device)
    return F.cross_entropy(logits, labels) * (2 * temperature)


class MoCoV3(Objective):
    window = 1

    def __init__(self, cfg, opts: MoCoOptions | None = None):
        super().__init__()
        self.cfg, self.opts = cfg, opts or MoCoOptions()
        o = self.opts
        self._encoder_config = {"arch": cfg.arch, "arch_kwargs": dict(cfg.arch_kwargs)}
        self.encoder = build_encoder(cfg.arch, **cfg.arch_kwargs)                      # f
        d = self.encoder.embed_dim
        self.projector = projection_mlp(d, o.mlp_dim, o.dim, layers=2, last_bn=True, bias=False)  # g
        self.predictor = projection_mlp(o.dim, o.mlp_dim, o.dim, layers=2, last_bn=False, bias=False)  # h
        self.target_encoder = make_target(self.encoder)                               # f_m
        self.target_projector = make_target(self.projector)                           # g_m
        a1, a2 = byol_views(crop_scale=(o.crop_min, 1.0))
        self.aug1, self.aug2 = Augment(a1), Augment(a2)

    def configure_optimizer(self, cfg):
        return lars_for(self, cfg, momentum=self.opts.momentum, lr_batch_scaling=self.opts.lr_batch_scaling)

    def forward(self, batch: dict) -> dict:
        x = batch["frames"][:, 0].flatten(0, 1)               # (B V, 3, H, W)
        n = x.shape[0]
        v = torch.cat([self.aug1(x), self.aug2(x)])           # (2N, 3, H, W)
        y = self.encoder(v)
        q = self.predictor(self.projector(y))
        with torch.no_grad():
            k = self.target_projector(self.target_encoder(v))
        T = self.opts.temperature
        loss = contrastive_loss(q[:n], k[n:], T) + contrastive_loss(q[n:], k[:n], T)
        with torch.no_grad():
            acc = (F.normalize(q[:n], dim=1) @ F.normalize(k[n:], dim=1).T).argmax(1).eq(
                torch.arange(n, device=q.device)).float().mean()
        return {"loss": loss, "embed_std": embedding_std(y), "key_acc": acc}

    def on_step(self, step: int, total_steps: int) -> None:
        m = moco_beta(step, total_steps, self.cfg.ema_beta)
        ema_update(self.target_encoder, self.encoder, m)
        ema_update(self.target_projector, self.projector, m)


def build(cfg, n_views: int = 1, action_dim: int = 0) -> MoCoV3:
    return MoCoV3(cfg, opts=method_options(cfg, MoCoOptions))
