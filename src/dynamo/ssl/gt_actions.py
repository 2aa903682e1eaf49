"""Variants of DynaMo with ground-truth actions (paper Table 6). Both need a dataset with actions.

inverse_gt — inverse dynamics to ground-truth actions only (Brandfonbrener et al. 2024), with covariance
regularisation and no forward dynamics:

    s = f_theta(o_{1:h})                                             (B, h, V, d)
    a^_t = q(s_{<=t+1})        causal transformer, output at position t+1 (it has seen o_t and o_{t+1})
    L = mean_t || a^_t - a~_t ||^2 + lambda L_cov(s)                  a~: actions standardised per dimension

dynamo_gt — the full DynaMo objective (Eq. 1) plus an MLP head predicting a_t from the transition latent z_t:

    L = L_dyn + lambda L_cov + action_coef * mean_t || MLP(z_t) - a~_t ||^2

Actions are standardised with a running per-dimension mean and std (BatchNorm without affine parameters), so
the action term has the same scale in every environment. Every view predicts the same action.
"""

from __future__ import annotations

from dataclasses import dataclass

import torch
import torch.nn as nn

from dynamo.errors import DynamoError
from dynamo.encoders import build_encoder
from dynamo.ssl.base import Objective, embedding_std
from dynamo.ssl.dynamo import DynaMo, covariance_reg
from dynamo.ssl.heads import method_options
from dynamo.ssl.transformer import CausalTransformer, TransformerConfig


@dataclass
class GTActionOptions:
    action_coef: float = 1.0     # dynamo_gt: weight of the action term
    head_hidden: int = 256       # dynamo_gt: MLP head width


class ActionNorm(nn.Module):
    """(..., da) -> standardised, with running statistics (batch statistics while training)."""

    def __init__(self, da: int):
        super().__init__()
        self.bn = nn.BatchNorm1d(da, affine=False)

    def forward(self, a: torch.Tensor) -> torch.Tensor:
        shape = a.shape
        return self.bn(a.reshape(-1, shape[-1]).float()).reshape(shape)


def _need_actions(method: str, action_dim: int):
    if action_dim <= 0:
        raise DynamoError(f"{method}: the dataset has no actions (data/action); this variant trains on them")


class InverseGT(Objective):
    def __init__(self, cfg, n_views: int, action_dim: int):
        super().__init__()
        _need_actions("inverse_gt", action_dim)
        if cfg.obs_context < 2:
            raise DynamoError("inverse_gt: obs_context must be >= 2 (an action links two frames)")
        self.cfg = cfg
        self.window = cfg.obs_context
        self._encoder_config = {"arch": cfg.arch, "arch_kwargs": dict(cfg.arch_kwargs)}
        self.encoder = build_encoder(cfg.arch, **cfg.arch_kwargs)
        d = self.encoder.embed_dim
        self.inverse_dynamics = CausalTransformer(TransformerConfig(
            in_dim=d, out_dim=action_dim, block_size=cfg.obs_context, n_layer=cfg.n_layer, n_head=cfg.n_head,
            n_embd=cfg.n_embd))
        self.action_norm = ActionNorm(action_dim)

    def forward(self, batch: dict) -> dict:
        o = batch["frames"]                                   # (B, h, V, 3, H, W)
        B, h, V = o.shape[:3]
        s = self.encode_frames(o).float()                     # (B, h, V, d)
        d = s.shape[-1]
        a = self.action_norm(batch["action"][:, :-1])         # (B, h-1, da): a_t moves o_t to o_{t+1}
        s_views = s.permute(0, 2, 1, 3).reshape(B * V, h, d)
        a_hat = self.inverse_dynamics(s_views)[:, 1:]         # (B V, h-1, da)
        l_act = (a_hat.float() - a.repeat_interleave(V, dim=0)).pow(2).mean()
        l_cov = covariance_reg(s, self.cfg)
        loss = l_act + self.cfg.cov_coef * l_cov
        return {"loss": loss, "action": l_act.detach(), "cov": l_cov.detach(), "embed_std": embedding_std(s)}


class DynaMoGT(DynaMo):
    segments = False         # its action head reads the actions of one window per sample
    def __init__(self, cfg, n_views: int, action_dim: int, opts: GTActionOptions):
        super().__init__(cfg, n_views=n_views)
        _need_actions("dynamo_gt", action_dim)
        self.opts = opts
        self.action_head = nn.Sequential(nn.Linear(self.z_dim, opts.head_hidden), nn.GELU(),
                                         nn.Linear(opts.head_hidden, action_dim))
        self.action_norm = ActionNorm(action_dim)
        self._z = None

    def transition_latent(self, s: torch.Tensor) -> torch.Tensor:
        z = super().transition_latent(s)
        self._z = z                                           # kept for the action head in forward()
        return z

    def forward(self, batch: dict) -> dict:
        out = super().forward(batch)
        z, self._z = self._z, None                            # (B V, h-1, m)
        V = z.shape[0] // batch["frames"].shape[0]
        a = self.action_norm(batch["action"][:, :-1]).repeat_interleave(V, dim=0)
        l_act = (self.action_head(z).float() - a).pow(2).mean()
        out["loss"] = out["loss"] + self.opts.action_coef * l_act
        out["action"] = l_act.detach()
        return out


def build(cfg, n_views: int = 1, action_dim: int = 0):
    if cfg.method == "inverse_gt":
        return InverseGT(cfg, n_views, action_dim)
    return DynaMoGT(cfg, n_views, action_dim, method_options(cfg, GTActionOptions))
