"""Time-contrastive networks (Sermanet et al. 2018): single-view (TCN-SV) and multi-view (TCN-MV).

Each sample is a window of ``window`` consecutive frames of one episode; the encoder output s goes through a
linear embedding head (TCN's final FC layer) and is L2-normalised: e = g(f(o)) / |g(f(o))|.

    TCN-SV: anchor o_t, positive o_{t'} with |t - t'| <= pos_radius, negative o_{t''} with |t - t''| >= neg_gap
            (same episode, same view: near frames together, far frames apart)
    TCN-MV: anchor o_t in view a, positive o_t in view b != a (the same instant seen by another camera),
            negative o_{t''} in view a with |t - t''| >= neg_gap
    triplet loss:  L = max(0, |e_a - e_p|^2 - |e_a - e_n|^2 + margin)         (the TCN paper's loss)
    npairs (option): softmax cross-entropy of e_a . e_p against the other samples' positives and its own
            negative (the multi-view TCN code's n-pairs form)

Deviations: augmentation is left out (TCN's paper relies on the viewpoint/time structure only); the
representation kept for policies is the encoder output f(o), not the 32-d embedding.
"""

from __future__ import annotations

from dataclasses import dataclass

import torch
import torch.nn as nn
import torch.nn.functional as F

from dynamo.errors import DynamoError
from dynamo.encoders import build_encoder
from dynamo.ssl.base import Objective, embedding_std
from dynamo.ssl.heads import method_options

DEFAULTS = dict(optimizer="adamw", lr=1e-4, weight_decay=0.0, batch_size=64, grad_clip=0.0)


@dataclass
class TCNOptions:
    window: int = 8           # frames per sample (anchor, positive and negative are drawn inside it)
    pos_radius: int = 1       # SV: positives within this many steps of the anchor
    neg_gap: int = 4          # negatives at least this many steps away
    embed_dim: int = 32       # TCN's embedding size
    margin: float = 0.2
    loss: str = "triplet"     # triplet | npairs


def _offsets(B: int, T: int, radius_lo: int, radius_hi: int | None, anchor: torch.Tensor, device) -> torch.Tensor:
    """For each anchor index, a random index j in [0, T) with radius_lo <= |j - a| (<= radius_hi)."""
    j = torch.arange(T, device=device)[None].expand(B, T)
    dist = (j - anchor[:, None]).abs()
    ok = dist >= radius_lo
    if radius_hi is not None:
        ok &= dist <= radius_hi
    w = ok.float() + 1e-12 * (~ok).float()
    return torch.multinomial(w, 1)[:, 0]


class TCN(Objective):
    def __init__(self, cfg, multi_view: bool, n_views: int, opts: TCNOptions):
        super().__init__()
        self.cfg, self.opts, self.multi_view = cfg, opts, multi_view
        if multi_view and n_views < 2:
            raise DynamoError("tcn_mv: the dataset has one camera view; the multi-view objective needs two or more")
        if opts.window < opts.neg_gap + 1 or opts.window < 2:
            raise DynamoError(f"tcn: window {opts.window} is too short for neg_gap {opts.neg_gap}")
        if opts.loss not in ("triplet", "npairs"):
            raise DynamoError(f"tcn: unknown loss {opts.loss!r} (triplet | npairs)")
        self.window = opts.window
        self._encoder_config = {"arch": cfg.arch, "arch_kwargs": dict(cfg.arch_kwargs)}
        self.encoder = build_encoder(cfg.arch, **cfg.arch_kwargs)
        self.embed = nn.Linear(self.encoder.embed_dim, opts.embed_dim)

    def sample(self, o: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
        """(B, T, V, 3, H, W) -> anchor, positive, negative images, (B, 3, H, W) each."""
        B, T, V = o.shape[:3]
        dev = o.device
        n = self.opts.neg_gap
        # anchors that have a far-enough frame on at least one side
        valid = (torch.arange(T, device=dev) <= T - 1 - n) | (torch.arange(T, device=dev) >= n)
        t_a = torch.multinomial(valid.float()[None].expand(B, T), 1)[:, 0]
        t_n = _offsets(B, T, n, None, t_a, dev)
        b = torch.arange(B, device=dev)
        if self.multi_view:
            va = torch.randint(V, (B,), device=dev)
            vp = (va + torch.randint(1, V, (B,), device=dev)) % V          # another view
            return o[b, t_a, va], o[b, t_a, vp], o[b, t_n, va]
        v = torch.randint(V, (B,), device=dev)
        t_p = _offsets(B, T, 1, self.opts.pos_radius, t_a, dev)
        return o[b, t_a, v], o[b, t_p, v], o[b, t_n, v]

    def forward(self, batch: dict) -> dict:
        a, p, n = self.sample(batch["frames"])
        B = a.shape[0]
        s = self.encoder(torch.cat([a, p, n]))                     # (3B, d)
        e = F.normalize(self.embed(s).float(), dim=-1)
        ea, ep, en = e[:B], e[B:2 * B], e[2 * B:]
        d_ap = (ea - ep).pow(2).sum(-1)
        d_an = (ea - en).pow(2).sum(-1)
        if self.opts.loss == "triplet":
            loss = F.relu(d_ap - d_an + self.opts.margin).mean()
        else:  # n-pairs: the positive against every other sample's positive and the own hard negative
            logits = torch.cat([ea @ ep.T, (ea * en).sum(-1, keepdim=True)], dim=1)
            loss = F.cross_entropy(logits, torch.arange(B, device=e.device))
        return {"loss": loss, "embed_std": embedding_std(s), "d_pos": d_ap.mean().detach(),
                "d_neg": d_an.mean().detach()}


def build(cfg, n_views: int = 1, action_dim: int = 0) -> TCN:
    return TCN(cfg, multi_view=cfg.method == "tcn_mv", n_views=n_views, opts=method_options(cfg, TCNOptions))
