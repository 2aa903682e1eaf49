"""BYOL (Grill et al. 2020) and BYOL-T (BYOL + temporal positives, Young et al. 2022) on the demonstrations.

    v, v'  = t(x), t'(x')                  two augmented views (dynamo.ssl.augment.byol_views)
    online:  y = f_theta(v),  z = g_theta(y),  q = q_theta(z)          encoder, projector, predictor
    target:  z'_bar = g_xi(f_xi(v'))                                   EMA of (f, g), no gradient
    L = || q/|q| - z'_bar/|z'_bar| ||^2 = 2 - 2 cos(q, z'_bar),   symmetrised over (v, v') and (v', v)
    xi <- tau xi + (1 - tau) theta,   tau: 0.996 -> 1 along a half cosine (BYOL's schedule)

BYOL:   window 1, x' = x (the same frame).
BYOL-T: window 2, x = o_t and x' = o_{t+1} for a fraction ``temporal_prob`` of the pairs (adjacent frames as
        extra positives), x' = o_t for the others; both views augmented in every case.

Projector and predictor: Linear(4096)-BN-ReLU-Linear(256), as in BYOL. Several camera views are folded into
the batch (each view's frames are images of their own). Hyperparameters: Table 14 (LARS, base lr 0.2 for
batch 256 scaled linearly, batch 512, wd 1.5e-6, 200 epochs); 10 warmup epochs as in BYOL.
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

DEFAULTS = dict(optimizer="lars", lr=0.2, weight_decay=1.5e-6, batch_size=512, epochs=200, warmup_epochs=10,
                grad_clip=0.0, ema_beta=0.996, schedule="cosine")


@dataclass
class BYOLOptions:
    proj_hidden: int = 4096
    proj_dim: int = 256
    temporal_prob: float = 0.5      # BYOL-T only: share of pairs that are (o_t, o_{t+1})
    crop_min: float = 0.08          # RandomResizedCrop scale lower bound
    flip: bool = True               # horizontal flips (BYOL's augmentation)
    lr_batch_scaling: bool = True   # lr = cfg.lr * batch / 256
    momentum: float = 0.9           # LARS momentum (Table 14)


def regression_loss(q: torch.Tensor, z: torch.Tensor) -> torch.Tensor:
    """BYOL's normalised MSE, 2 - 2 cos, averaged over the batch."""
    return (2.0 - 2.0 * F.cosine_similarity(q.float(), z.float(), dim=-1)).mean()


class BYOL(Objective):
    def __init__(self, cfg, temporal: bool = False, opts: BYOLOptions | None = None):
        super().__init__()
        self.cfg, self.opts = cfg, opts or BYOLOptions()
        o = self.opts
        self.temporal = temporal
        self.window = 2 if temporal else 1
        self._encoder_config = {"arch": cfg.arch, "arch_kwargs": dict(cfg.arch_kwargs)}
        self.encoder = build_encoder(cfg.arch, **cfg.arch_kwargs)                      # f_theta
        d = self.encoder.embed_dim
        self.projector = projection_mlp(d, o.proj_hidden, o.proj_dim)                            # g_theta
        self.predictor = projection_mlp(o.proj_dim, o.proj_hidden, o.proj_dim)                   # q_theta
        self.target_encoder = make_target(self.encoder)                               # f_xi
        self.target_projector = make_target(self.projector)                           # g_xi
        a1, a2 = byol_views(crop_scale=(o.crop_min, 1.0), flip_p=0.5 if o.flip else 0.0)
        self.aug1, self.aug2 = Augment(a1), Augment(a2)

    def pairs(self, o: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        """(B, T, V, 3, H, W) -> the two un-augmented images of each positive pair, (B V, 3, H, W) each."""
        x = o[:, 0]
        if self.temporal:
            take_next = torch.rand(o.shape[0], device=o.device) < self.opts.temporal_prob
            x2 = torch.where(take_next.view(-1, 1, 1, 1, 1), o[:, 1], o[:, 0])
        else:
            x2 = x
        return x.flatten(0, 1), x2.flatten(0, 1)

    def configure_optimizer(self, cfg):
        return lars_for(self, cfg, momentum=self.opts.momentum, lr_batch_scaling=self.opts.lr_batch_scaling)

    def forward(self, batch: dict) -> dict:
        x1, x2 = self.pairs(batch["frames"])
        n = x1.shape[0]
        v = torch.cat([self.aug1(x1), self.aug2(x2)])        # (2N, 3, H, W): both views in one pass
        y = self.encoder(v)                                   # (2N, d)
        q = self.predictor(self.projector(y))                 # (2N, proj_dim)
        with torch.no_grad():
            z_bar = self.target_projector(self.target_encoder(v))
        q1, q2 = q[:n], q[n:]
        z1, z2 = z_bar[:n], z_bar[n:]
        loss = regression_loss(q1, z2) + regression_loss(q2, z1)
        return {"loss": loss, "embed_std": embedding_std(y), "proj_std": embedding_std(q)}

    def on_step(self, step: int, total_steps: int) -> None:
        tau = moco_beta(step, total_steps, self.cfg.ema_beta)
        ema_update(self.target_encoder, self.encoder, tau)
        ema_update(self.target_projector, self.projector, tau)


def build(cfg, n_views: int = 1, action_dim: int = 0) -> BYOL:
    return BYOL(cfg, temporal=cfg.method == "byol_t", opts=method_options(cfg, BYOLOptions))
