"""DynaMo (paper section 3.1, Eq. 1): jointly learn an encoder with latent inverse and forward dynamics.

Symbols, as in the paper:

    o_{t:t+h}          observation window of obs_context = h frames        (B, h, V, 3, H, W)
    s_t = f_theta(o_t) encoder embedding, dim d                             s                (B, h, V, d)
    z_t ~ q(. | s)     transition latent for t -> t+1, dim m << d           z                (B, h-1, m)   per view
                       (causal inverse dynamics: z_t is q's output at position t+1, so it has seen s_{<=t+1})
    s^_{t+1} = p(s_{<=t}, z_{<=t})   causal forward dynamics on concat(s_t, z_t)
    s*_{t+1}           target: sg(s_{t+1}) (SimSiam) or f_theta_bar(o_{t+1}) (EMA/momentum encoder)

    L_dyn = 1 - cos(s^_{t+1}, s*_{t+1})                averaged over positions t and views
    L_cov = mean_{i != j} Cov(S)_{ij}^2                S: the minibatch of encoder outputs, all views together
                                                       (the public implementation, cov_norm=offdiag_mean, the default)
          or (1/d) sum_{i != j} Cov(S)_{ij}^2          Eq. 1 as printed (VICReg), per view: cov_norm=paper,
                                                       cov_views=per_view -- 511x stronger at d = 512
    L     = L_dyn + lambda * L_cov,  lambda = 0.04

Frames arrive as segments: batch["frames"] is (S, L, V, 3, H, W), L >= h consecutive frames of one episode
(segment_len; L = h is one window per sample). Each frame is encoded once, then every window of h frames inside
a segment (L - h + 1 of them, less any that ``batch["valid"]`` (S, L - h + 1) marks as running past the
episode's end) goes through q and p. The loss is that of encoding each window separately: L_dyn is averaged over
windows, and S in L_cov holds every window's h embeddings (a frame shared by k windows counts k times).

The same q and p serve every camera view; L_dyn is computed per view and averaged (section 3.1).
The ablation switches of Table 5 live in the config (no_forward, no_inverse, no_bottleneck, cov_coef=0,
no_stopgrad, obs_context=2).
"""

from __future__ import annotations

import torch
import torch.nn as nn
import torch.nn.functional as F

from dynamo.encoders import build_encoder
from dynamo.ssl.base import Objective, direction_std, embedding_std
from dynamo.ssl.ema import ema_update, make_target, moco_beta
from dynamo.ssl.transformer import CausalTransformer, TransformerConfig


def covariance_loss(S: torch.Tensor, norm: str = "offdiag_mean") -> torch.Tensor:
    """VICReg covariance term on embeddings S (N, d).

    paper:        (1/d) * sum_{i != j} Cov(S)_ij^2      (Eq. 1 of the paper, VICReg's normalisation)
    offdiag_mean: mean of Cov(S)_ij^2 over the d(d-1) off-diagonal entries (the public implementation)
    """
    S = S.float()
    N, d = S.shape
    S = S - S.mean(dim=0)
    cov = (S.T @ S) / max(N - 1, 1)
    off = cov.pow(2).sum() - cov.diagonal().pow(2).sum()
    if norm == "paper":
        return off / d
    if norm == "offdiag_mean":
        return off / (d * (d - 1))
    raise ValueError(f"unknown cov_norm {norm!r}")


def covariance_reg(s: torch.Tensor, cfg) -> torch.Tensor:
    """L_cov over the minibatch of encoder outputs s (..., V, d): every view's frames in one S (cov_views=joint,
    the public implementation), or one S per view, averaged (cov_views=per_view, as the paper's text reads)."""
    V, d = s.shape[-2:]
    if cfg.cov_views == "joint":
        return covariance_loss(s.reshape(-1, d), cfg.cov_norm)
    if cfg.cov_views == "per_view":
        return torch.stack([covariance_loss(s[..., v, :].reshape(-1, d), cfg.cov_norm) for v in range(V)]).mean()
    raise ValueError(f"unknown cov_views {cfg.cov_views!r}")


def dynamics_loss(pred: torch.Tensor, target: torch.Tensor) -> torch.Tensor:
    """L_dyn = 1 - cos(s^, s*), averaged over every position."""
    return (1.0 - F.cosine_similarity(pred.float(), target.float(), dim=-1)).mean()


class DynaMo(Objective):
    segments = True          # the trainer may hand it segments of segment_len frames (each frame encoded once)

    def __init__(self, cfg, n_views: int = 1):
        super().__init__()
        self.cfg = cfg
        self.window = cfg.obs_context
        self.n_views = n_views
        self._encoder_config = {"arch": cfg.arch, "arch_kwargs": dict(cfg.arch_kwargs)}
        self.encoder = build_encoder(cfg.arch, **cfg.arch_kwargs)                       # f_theta
        d = self.encoder.embed_dim
        m = d if cfg.no_bottleneck else cfg.z_dim
        self.z_dim = m
        tcfg = dict(block_size=cfg.obs_context, n_layer=cfg.n_layer, n_head=cfg.n_head, n_embd=cfg.n_embd)
        self.inverse_dynamics = CausalTransformer(TransformerConfig(in_dim=d, out_dim=m, **tcfg))          # q
        fd_in = m if cfg.no_forward else (d if cfg.no_inverse else d + m)
        self.forward_dynamics = CausalTransformer(
            TransformerConfig(in_dim=fd_in, out_dim=d, dropout=cfg.fd_dropout, **tcfg)
        )                                                                                   # p
        self.target_encoder = make_target(self.encoder) if cfg.target == "ema" else None   # f_theta_bar

    def transition_latent(self, s: torch.Tensor) -> torch.Tensor:
        """q: (N, h, d) -> z (N, h-1, m); z_t is the output at position t+1 (it has seen s_t and s_{t+1})."""
        return self.inverse_dynamics(s)[:, 1:]

    def windows(self, x: torch.Tensor, valid: torch.Tensor | None, index: torch.Tensor | None = None) -> torch.Tensor:
        """(S, L, V, d) per-frame embeddings of segments -> (N, h, V, d), every valid window of h frames
        (``index``: their flat indices, gathered without a host sync; else the boolean ``valid``; else all)."""
        w = x.unfold(1, self.window, 1)                       # (S, L-h+1, V, d, h)
        w = w.permute(0, 1, 4, 2, 3).flatten(0, 1)            # (S (L-h+1), h, V, d)
        if index is not None:
            return w.index_select(0, index)
        return w if valid is None else w[valid.reshape(-1)]

    def forward(self, batch: dict) -> dict:
        o = batch["frames"]                                   # (S, L, V, 3, H, W) uint8, L >= h
        valid = batch.get("valid")                            # (S, L-h+1) bool, or None: all windows valid
        index = batch.get("window_index")                     # (B,) flat indices of the valid windows, or None
        s = self.windows(self.encode_frames(o).float(), valid, index)  # each frame encoded once -> (B, h, V, d)
        B, h, V, d = s.shape
        s_views = s.permute(0, 2, 1, 3).reshape(B * V, h, d)  # views folded into the batch: (B V, h, d)

        # s*: the targets
        if self.cfg.no_stopgrad:
            s_star = s_views
        elif self.target_encoder is not None:
            with torch.no_grad():
                s_bar = self.windows(self.encode_frames(o, self.target_encoder).float(), valid, index)
            s_star = s_bar.permute(0, 2, 1, 3).reshape(B * V, h, d)
        else:
            s_star = s_views.detach()                         # SimSiam: sg(s)

        z = self.transition_latent(s_views)                   # (B V, h-1, m)
        if self.cfg.no_forward:
            s_hat = self.forward_dynamics(z)                  # autoencode s_t from z_t only
            target = s_star[:, :-1]
        else:
            fd_in = s_views[:, :-1] if self.cfg.no_inverse else torch.cat([s_views[:, :-1], z], dim=-1)
            s_hat = self.forward_dynamics(fd_in)              # s^_{t+1}, (B V, h-1, d)
            target = s_star[:, 1:]
        if self.cfg.dyn_center:  # optional (not in Eq. 1): no credit for a component shared by all frames of a view
            mu = target.detach().view(B, V, h - 1, d).mean(dim=(0, 2), keepdim=True).expand(B, V, 1, d)
            mu = mu.reshape(B * V, 1, d)
            s_hat, target = s_hat - mu, target - mu
        l_dyn = dynamics_loss(s_hat, target)

        l_cov = covariance_reg(s, self.cfg)
        loss = l_dyn + self.cfg.cov_coef * l_cov
        return {"loss": loss, "dyn": l_dyn.detach(), "cov": l_cov.detach(), "embed_std": embedding_std(s), "embed_dir_std": direction_std(s),
                "z_std": embedding_std(z)}

    def on_step(self, step: int, total_steps: int) -> None:
        if self.target_encoder is not None:
            ema_update(self.target_encoder, self.encoder, moco_beta(step, total_steps, self.cfg.ema_beta))


def build(cfg, n_views: int = 1, action_dim: int = 0) -> DynaMo:
    return DynaMo(cfg, n_views=n_views)
