"""Masked autoencoder (He et al. 2022) on the demonstrations: ViT encoder, light decoder, pixel reconstruction.

    x (B, 3, H, W), normalised -> patches P (B, N, p*p*3)
    keep a random 25% of the patch tokens (mask ratio 0.75, per-image shuffling), encode only those
    decoder: project to decoder width, insert a learned mask token at each removed position, add the fixed
             sin-cos positions, transformer blocks, linear head -> P^ (B, N, p*p*3)
    target: P normalised per patch (norm_pix_loss, the setting of MAE's ViT-B results)
    L = mean over masked patches of mean_j (P^_j - P_j)^2

Paper scale: arch vit_b16 with MAE's decoder (512 wide, 8 blocks, 16 heads); ``arch_kwargs={"input_size": 224}``
resizes frames to ViT-B's 224 px first (else a 96-px frame is a 6x6 grid of 16-px patches and the position table
is interpolated). CPU scale: arch vit_tiny (8-px patches; set ``img_size`` to the frames' size), and the
decoder shrinks with the encoder (see MAEOptions). Hyperparameters: Table 14 (AdamW, batch 64, lr 2.5e-5,
wd 0.05, 400 epochs), betas (0.9, 0.95) and 40 warmup epochs as in MAE; no weight decay on biases, norms,
tokens (MAE's parameter groups).
"""

from __future__ import annotations

from dataclasses import dataclass

import torch
import torch.nn as nn

from dynamo.errors import DynamoError
from dynamo.encoders import build_encoder
from dynamo.encoders.vit import Block, ViTEncoder, sincos_pos_embed_2d
from dynamo.ssl.base import Objective, embedding_std
from dynamo.ssl.heads import method_options

DEFAULTS = dict(arch="vit_b16", optimizer="adamw", lr=2.5e-5, weight_decay=0.05, betas=(0.9, 0.95), batch_size=64,
                epochs=400, warmup_epochs=40, grad_clip=0.0, schedule="cosine")


@dataclass
class MAEOptions:
    mask_ratio: float = 0.75
    decoder_dim: int | None = None      # None: 512 for encoders >= 768 wide, else the encoder's width / 2 (>= 64)
    decoder_depth: int | None = None    # None: 8 for encoders >= 768 wide, else 2
    decoder_heads: int | None = None    # None: 16 for encoders >= 768 wide, else decoder_dim // 32
    norm_pix_loss: bool = True


def patchify(x: torch.Tensor, p: int) -> torch.Tensor:
    """(B, 3, H, W) -> (B, N, p*p*3), patches in row-major order, pixels (p, p, 3) within a patch."""
    B, C, H, W = x.shape
    h, w = H // p, W // p
    x = x[:, :, :h * p, :w * p].reshape(B, C, h, p, w, p)
    return torch.einsum("bchpwq->bhwpqc", x).reshape(B, h * w, p * p * C)


def random_masking(n_batch: int, n_tokens: int, keep: int, device) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
    """Per-sample shuffling: ids_keep (B, keep), ids_restore (B, N), mask (B, N) with 1 = removed."""
    noise = torch.rand(n_batch, n_tokens, device=device)
    ids_shuffle = noise.argsort(dim=1)
    ids_restore = ids_shuffle.argsort(dim=1)
    mask = torch.ones(n_batch, n_tokens, device=device)
    mask[:, :keep] = 0
    return ids_shuffle[:, :keep], ids_restore, mask.gather(1, ids_restore)


class MAE(Objective):
    window = 1

    def __init__(self, cfg, opts: MAEOptions):
        super().__init__()
        self.cfg, self.opts = cfg, opts
        self._encoder_config = {"arch": cfg.arch, "arch_kwargs": dict(cfg.arch_kwargs)}
        self.encoder = build_encoder(cfg.arch, **cfg.arch_kwargs)
        if not isinstance(self.encoder, ViTEncoder):
            raise DynamoError(f"mae: needs a ViT encoder (arch vit_b16 | vit_s16 | vit_tiny), got {cfg.arch!r}")
        D = self.encoder.embed_dim
        big = D >= 768
        dd = opts.decoder_dim or (512 if big else max(64, D // 2))
        depth = opts.decoder_depth or (8 if big else 2)
        heads = opts.decoder_heads or (16 if big else max(1, dd // 32))
        p = self.encoder.patch_size
        self.decoder_embed = nn.Linear(D, dd)
        self.mask_token = nn.Parameter(torch.zeros(1, 1, dd))
        self.decoder_blocks = nn.Sequential(*[Block(dd, heads, 4.0) for _ in range(depth)])
        self.decoder_norm = nn.LayerNorm(dd, eps=1e-6)
        self.decoder_pred = nn.Linear(dd, p * p * 3)
        nn.init.normal_(self.mask_token, std=0.02)
        for m in [self.decoder_embed, self.decoder_pred, *self.decoder_blocks.modules()]:
            if isinstance(m, nn.Linear):
                nn.init.xavier_uniform_(m.weight)
                nn.init.zeros_(m.bias)
        self._dec_pos: dict = {}

    def decoder_pos(self, gh: int, gw: int, dim: int, device) -> torch.Tensor:
        key = (gh, gw, dim, str(device))
        if key not in self._dec_pos:
            g = max(gh, gw)
            table = sincos_pos_embed_2d(dim, g)[1:].reshape(g, g, dim)[:gh, :gw].reshape(1, gh * gw, dim)
            self._dec_pos[key] = table.to(device)
        return self._dec_pos[key]

    def configure_optimizer(self, cfg):
        """AdamW; no weight decay on biases, norm weights and tokens (ndim <= 1 or the cls/mask tokens)."""
        decay, no_decay = [], []
        for name, prm in self.named_parameters():
            if not prm.requires_grad:
                continue
            (no_decay if prm.ndim <= 1 or name.endswith(("cls_token", "mask_token")) else decay).append(prm)
        return torch.optim.AdamW([{"params": decay, "weight_decay": cfg.weight_decay},
                                  {"params": no_decay, "weight_decay": 0.0}], lr=cfg.lr, betas=tuple(cfg.betas))

    def forward(self, batch: dict) -> dict:
        enc = self.encoder
        x = enc.prepare(batch["frames"][:, 0].flatten(0, 1))          # (B V, 3, H, W), normalised
        p = enc.patch_size
        gh, gw = x.shape[-2] // p, x.shape[-1] // p
        tokens = enc.embed_patches(x)                                 # (N_b, L, D)
        Nb, L, D = tokens.shape
        keep = max(1, int(L * (1 - self.opts.mask_ratio)))
        ids_keep, ids_restore, mask = random_masking(Nb, L, keep, x.device)
        visible = tokens.gather(1, ids_keep[..., None].expand(-1, -1, D))
        latent = enc.run_blocks(visible)                              # (N_b, 1 + keep, D)

        y = self.decoder_embed(latent)                                # (N_b, 1 + keep, dd)
        dd = y.shape[-1]
        fill = self.mask_token.to(y.dtype).expand(Nb, L - keep, -1)
        seq = torch.cat([y[:, 1:], fill], dim=1).gather(1, ids_restore[..., None].expand(-1, -1, dd))
        seq = seq + self.decoder_pos(gh, gw, dd, x.device)
        seq = torch.cat([y[:, :1], seq], dim=1)
        pred = self.decoder_pred(self.decoder_norm(self.decoder_blocks(seq)))[:, 1:]   # (N_b, L, p*p*3)

        target = patchify(x, p).float()
        if self.opts.norm_pix_loss:
            mean, var = target.mean(-1, keepdim=True), target.var(-1, keepdim=True)
            target = (target - mean) / (var + 1e-6).sqrt()
        per_patch = (pred.float() - target).pow(2).mean(-1)
        loss = (per_patch * mask).sum() / mask.sum()
        return {"loss": loss, "embed_std": embedding_std(latent[:, 0])}


def build(cfg, n_views: int = 1, action_dim: int = 0) -> MAE:
    return MAE(cfg, method_options(cfg, MAEOptions))
