"""Vision Transformer encoder in timm's key layout (the layout of the MAE, VC-1 and MVP releases).

    o (B, 3, H, W) in [0, 255] -> normalise (ImageNet) -> [resize to input_size] -> patches (B, N, D) + pos
    -> [cls; patches] -> blocks -> LayerNorm -> cls token (B, D)

State-dict keys (as in timm / MAE, so published checkpoints load after dropping their decoder):
``cls_token`` (1,1,D), ``pos_embed`` (1,1+N,D), ``patch_embed.proj.{weight,bias}``,
``blocks.{i}.norm1``, ``blocks.{i}.attn.qkv``, ``blocks.{i}.attn.proj``, ``blocks.{i}.norm2``,
``blocks.{i}.mlp.fc1``, ``blocks.{i}.mlp.fc2``, ``norm``.

``pos_embed`` starts as MAE's fixed 2-D sin-cos table (not trained); an input whose patch grid differs from the
table's is served by bicubic interpolation of the table (as timm does for other image sizes).

Arch names for :func:`dynamo.encoders.build_encoder`: ``vit_b16`` (ViT-B/16, the paper's MAE/VC-1/MVP
backbone), ``vit_s16`` (ViT-S/16), ``vit_tiny`` (192 wide, 4 blocks, 8-px patches: the CPU-scale MAE).
Any field of :class:`ViTEncoder` can be overridden through ``arch_kwargs`` (e.g. ``img_size=96``).
"""

from __future__ import annotations

import math

import numpy as np
import torch
import torch.nn as nn
import torch.nn.functional as F

from dynamo.encoders.layers import Normalize


def sincos_pos_embed_2d(dim: int, grid: int, cls_token: bool = True) -> torch.Tensor:
    """MAE's fixed 2-D sin-cos position table: (1 + grid^2, dim) with a zero row for the cls token."""
    assert dim % 4 == 0, "embed_dim must be divisible by 4 for the 2-D sin-cos table"
    omega = 1.0 / 10000 ** (np.arange(dim // 4, dtype=np.float64) / (dim / 4.0))         # (D/4,)
    gy, gx = np.meshgrid(np.arange(grid, dtype=np.float64), np.arange(grid, dtype=np.float64), indexing="ij")

    def emb(pos):                                                                         # (G*G,) -> (G*G, D/2)
        out = np.einsum("m,d->md", pos.reshape(-1), omega)
        return np.concatenate([np.sin(out), np.cos(out)], axis=1)

    # MAE's convention: the first half of the channels encodes the w (x) coordinate, the second half h (y)
    table = np.concatenate([emb(gx), emb(gy)], axis=1)
    if cls_token:
        table = np.concatenate([np.zeros((1, dim)), table], axis=0)
    return torch.from_numpy(table).float()


class Attention(nn.Module):
    def __init__(self, dim: int, num_heads: int, qkv_bias: bool = True):
        super().__init__()
        self.num_heads = num_heads
        self.qkv = nn.Linear(dim, 3 * dim, bias=qkv_bias)
        self.proj = nn.Linear(dim, dim)

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        B, N, C = x.shape
        # (B, N, 3C) -> 3 x (B, heads, N, C/heads)
        q, k, v = self.qkv(x).view(B, N, 3, self.num_heads, C // self.num_heads).permute(2, 0, 3, 1, 4)
        y = F.scaled_dot_product_attention(q, k, v)
        return self.proj(y.transpose(1, 2).reshape(B, N, C))


class Mlp(nn.Module):
    def __init__(self, dim: int, hidden: int):
        super().__init__()
        self.fc1 = nn.Linear(dim, hidden)
        self.fc2 = nn.Linear(hidden, dim)

    def forward(self, x):
        return self.fc2(F.gelu(self.fc1(x)))


class Block(nn.Module):
    """Pre-LN transformer block (timm's ``Block``): x + attn(norm1(x)); x + mlp(norm2(x))."""

    def __init__(self, dim: int, num_heads: int, mlp_ratio: float = 4.0, qkv_bias: bool = True, eps: float = 1e-6):
        super().__init__()
        self.norm1 = nn.LayerNorm(dim, eps=eps)
        self.attn = Attention(dim, num_heads, qkv_bias)
        self.norm2 = nn.LayerNorm(dim, eps=eps)
        self.mlp = Mlp(dim, int(dim * mlp_ratio))

    def forward(self, x):
        x = x + self.attn(self.norm1(x))
        return x + self.mlp(self.norm2(x))


class PatchEmbed(nn.Module):
    def __init__(self, patch_size: int, embed_dim: int):
        super().__init__()
        self.patch_size = patch_size
        self.proj = nn.Conv2d(3, embed_dim, kernel_size=patch_size, stride=patch_size)

    def forward(self, x):                       # (B, 3, H, W) -> (B, N, D)
        return self.proj(x).flatten(2).transpose(1, 2)


class ViTEncoder(nn.Module):
    """ViT: (B, 3, H, W) in [0, 255] -> (B, embed_dim), the final-LayerNorm cls token (VC-1, MVP, MAE linear probe)."""

    def __init__(self, img_size: int = 224, patch_size: int = 16, embed_dim: int = 768, depth: int = 12,
                 num_heads: int = 12, mlp_ratio: float = 4.0, qkv_bias: bool = True, norm_eps: float = 1e-6,
                 input_size: int | None = None, pool: str = "cls"):
        super().__init__()
        self.embed_dim, self.patch_size, self.img_size = embed_dim, patch_size, img_size
        self.input_size = input_size            # resize inputs to this square size first (VC-1/MVP: 224); None: as is
        self.pool = pool                        # cls | mean (mean of patch tokens after the final norm)
        self.normalize = Normalize()
        self.patch_embed = PatchEmbed(patch_size, embed_dim)
        self.cls_token = nn.Parameter(torch.zeros(1, 1, embed_dim))
        grid = img_size // patch_size
        self.pos_embed = nn.Parameter(sincos_pos_embed_2d(embed_dim, grid)[None], requires_grad=False)
        self.blocks = nn.Sequential(*[Block(embed_dim, num_heads, mlp_ratio, qkv_bias, norm_eps) for _ in range(depth)])
        self.norm = nn.LayerNorm(embed_dim, eps=norm_eps)
        self._init_weights()

    def _init_weights(self):  # MAE's initialisation
        w = self.patch_embed.proj.weight
        nn.init.xavier_uniform_(w.view(w.shape[0], -1))
        nn.init.normal_(self.cls_token, std=0.02)
        for m in self.modules():
            if isinstance(m, nn.Linear):
                nn.init.xavier_uniform_(m.weight)
                if m.bias is not None:
                    nn.init.zeros_(m.bias)
            elif isinstance(m, nn.LayerNorm):
                nn.init.ones_(m.weight)
                nn.init.zeros_(m.bias)

    # ---- pieces MAE reuses --------------------------------------------------------------------------------
    def prepare(self, x: torch.Tensor) -> torch.Tensor:
        """[0, 255] images -> normalised float images at the size the encoder sees (B, 3, H', W')."""
        x = self.normalize(x)
        if self.input_size is not None and tuple(x.shape[-2:]) != (self.input_size, self.input_size):
            x = F.interpolate(x, size=(self.input_size, self.input_size), mode="bilinear", align_corners=False,
                              antialias=True)
        return x

    def patch_pos_embed(self, gh: int, gw: int) -> torch.Tensor:
        """Position table of the patch tokens for a gh x gw grid: (1, gh*gw, D)."""
        pos = self.pos_embed[:, 1:]
        n = pos.shape[1]
        g = int(math.isqrt(n))
        if (gh, gw) == (g, g):
            return pos
        pos = pos.reshape(1, g, g, -1).permute(0, 3, 1, 2)
        pos = F.interpolate(pos.float(), size=(gh, gw), mode="bicubic", align_corners=False)
        return pos.permute(0, 2, 3, 1).reshape(1, gh * gw, -1).to(self.pos_embed.dtype)

    def embed_patches(self, x: torch.Tensor) -> torch.Tensor:
        """Prepared images (B, 3, H, W) -> patch tokens with positions (B, N, D)."""
        gh, gw = x.shape[-2] // self.patch_size, x.shape[-1] // self.patch_size
        return self.patch_embed(x) + self.patch_pos_embed(gh, gw)

    def run_blocks(self, patches: torch.Tensor) -> torch.Tensor:
        """(B, N, D) patch tokens -> (B, 1 + N, D): cls prepended, blocks, final norm."""
        cls = (self.cls_token + self.pos_embed[:, :1]).expand(patches.shape[0], -1, -1)
        return self.norm(self.blocks(torch.cat([cls, patches], dim=1)))

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        tokens = self.run_blocks(self.embed_patches(self.prepare(x)))
        return tokens[:, 0] if self.pool == "cls" else tokens[:, 1:].mean(dim=1)


VIT_ARCHS = {
    "vit_b16": dict(patch_size=16, embed_dim=768, depth=12, num_heads=12),
    "vit_s16": dict(patch_size=16, embed_dim=384, depth=12, num_heads=6),
    "vit_tiny": dict(img_size=64, patch_size=8, embed_dim=192, depth=4, num_heads=3),
}


def build_vit(arch: str, **kwargs) -> ViTEncoder:
    if arch not in VIT_ARCHS:
        from dynamo.errors import DynamoError

        raise DynamoError(f"unknown ViT architecture {arch!r}; known: {', '.join(VIT_ARCHS)}")
    return ViTEncoder(**{**VIT_ARCHS[arch], **kwargs})
