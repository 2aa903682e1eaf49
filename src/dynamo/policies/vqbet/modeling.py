"""VQ-BeT: a residual VQ-VAE tokenises action chunks, a GPT over the observation window predicts the tokens.

Phase 1 (VQ-VAE, then frozen):   z = enc(A) ,  (c_1, c_2) = ResidualVQ(z) ,  A_hat = dec(e_1[c_1] + e_2[c_2])
    loss = |A - A_hat|_1 + commitment,  A = a_{s..s+p-1} (normalised) for every step s of the window.
Phase 2 (prior): GPT over [goal?, o_{t-h+1}, ..., o_t] (causal); at each observation position s
    code head   -> logits over the C codes of each of the G residual layers           (G, C)
    offset head -> an action-chunk offset per layer and code                        (G, C, p*da)
    loss = 5 * focal(c_1) + 0.5 * focal(c_2) + w_off * |A - (dec(sum_g e_g[c_g]) + sum_g off_g[c_g])|_1
with the true codes c_g of A (focal loss gamma 2). At inference the codes of the last position are sampled from the
code head's softmax (per layer; argmax at temperature 0), and the chunk is dec(sum_g e_g[c_g]) + sum_g off_g[c_g].
With ``sequential_codes`` the later layers' logits are p(c_g | y, c_1): their head also reads one_hot(c_1) (the true
c_1 in training, the chosen one at inference), so that at a fork between two primary codes the secondary code is the
chosen branch's, not a compromise of both.
"""

from __future__ import annotations

import torch
import torch.nn as nn
import torch.nn.functional as F

from dynamo.policies.base import Phase, Policy
from dynamo.policies.mlp.modeling import mlp
from dynamo.policies.vqbet.configuration import VQBeTConfig


def focal_loss(logits: torch.Tensor, target: torch.Tensor, gamma: float) -> torch.Tensor:
    """mean of -(1 - p_t)^gamma log p_t ; logits (B, C), target (B,)."""
    logp = F.log_softmax(logits, dim=-1).gather(1, target[:, None]).squeeze(1)
    return (-(1 - logp.exp()).pow(gamma) * logp).mean()


def offsets_at(offsets: torch.Tensor, codes: torch.Tensor) -> torch.Tensor:
    """sum_g off_g[c_g]: offsets (B, G, C, p, da) at codes (B, G) -> (B, p, da)."""
    n = torch.arange(len(codes), device=codes.device)[:, None]
    g = torch.arange(codes.shape[1], device=codes.device)[None]
    return offsets[n, g, codes].sum(1)


class ActionVQVAE(nn.Module):
    def __init__(self, c: VQBeTConfig):
        super().__init__()
        from vector_quantize_pytorch import ResidualVQ

        d = c.pred_horizon * c.action_dim
        self.encoder = mlp(d, c.vq_hidden, 2, c.vq_dim)
        self.decoder = mlp(c.vq_dim, c.vq_hidden, 2, d)
        self.rvq = ResidualVQ(dim=c.vq_dim, num_quantizers=c.vq_groups, codebook_size=c.vq_codes, decay=c.vq_decay,
                              kmeans_init=True, kmeans_iters=10)
        self.chunk = (c.pred_horizon, c.action_dim)

    def loss(self, a: torch.Tensor) -> tuple[torch.Tensor, dict]:      # a (B, p, da)
        z = self.encoder(a.flatten(1))[:, None]                           # (B, 1, dim)
        q, _, commit = self.rvq(z)
        rec = self.decoder(q[:, 0]).view_as(a)
        l1 = F.l1_loss(rec, a)
        return l1 + commit.sum(), {"recon_l1": float(l1.detach())}

    @torch.no_grad()
    def codes(self, a: torch.Tensor) -> torch.Tensor:                  # (B, p, da) -> (B, G) int64
        _, idx, _ = self.rvq(self.encoder(a.flatten(1))[:, None])
        return idx[:, 0]

    def decode(self, idx: torch.Tensor) -> torch.Tensor:                  # (B, G) -> (B, p, da)
        z = self.rvq.get_output_from_indices(idx[:, None])[:, 0]         # sum_g e_g[c_g]   (B, dim)
        return self.decoder(z).view(len(idx), *self.chunk)


class GPT(nn.Module):
    """A small causal transformer (pre-norm) over a token sequence (B, T, n_embd)."""

    def __init__(self, n_layer: int, n_head: int, n_embd: int, max_len: int, dropout: float):
        super().__init__()
        self.pos = nn.Parameter(torch.zeros(1, max_len, n_embd))
        layer = nn.TransformerEncoderLayer(n_embd, n_head, 4 * n_embd, dropout, activation="gelu", batch_first=True,
                                           norm_first=True)
        self.blocks = nn.TransformerEncoder(layer, n_layer, enable_nested_tensor=False)
        self.ln = nn.LayerNorm(n_embd)
        self.drop = nn.Dropout(dropout)
        nn.init.normal_(self.pos, std=0.02)

    def forward(self, x):
        T = x.shape[1]
        mask = torch.triu(torch.full((T, T), float("-inf"), device=x.device), 1)
        return self.ln(self.blocks(self.drop(x + self.pos[:, :T]), mask=mask, is_causal=True))


class VQBeTPolicy(Policy):
    name = "vqbet"
    config_class = VQBeTConfig

    def __init__(self, config: VQBeTConfig):
        super().__init__(config)
        c = config
        self.vqvae = ActionVQVAE(c)
        self.obs_proj = nn.Linear(c.obs_dim, c.n_embd)
        self.gpt = GPT(c.n_layer, c.n_head, c.n_embd, c.obs_horizon + int(c.goal_conditioned), c.dropout)
        G, C, P = c.vq_groups, c.vq_codes, c.pred_horizon * c.action_dim
        self.sequential = bool(c.sequential_codes) and G > 1
        self.code_head = mlp(c.n_embd, 256, 1, C if self.sequential else G * C)
        if self.sequential:                                               # p(c_2..c_G | y, c_1)
            self.next_code_head = mlp(c.n_embd + C, 256, 1, (G - 1) * C)
        self.offset_head = mlp(c.n_embd, 256, 1, G * C * P)

    # -- phases
    def phases(self, total_steps):
        c = self.config
        n1 = c.vqvae_steps if c.vqvae_steps is not None else max(200, total_steps // 4)
        prior = [p for n, p in self.named_parameters() if not n.startswith("vqvae.")]

        def freeze():
            self.vqvae.eval()
            for p in self.vqvae.parameters():
                p.requires_grad_(False)

        return [
            Phase("vqvae", n1, list(self.vqvae.parameters()), self._vqvae_loss, c.vqvae_lr, 0.0),
            Phase("prior", total_steps, prior, self.compute_loss, c.lr, c.weight_decay, before=freeze),
        ]

    def _vqvae_loss(self, batch):
        return self.vqvae.loss(batch["action"].flatten(0, 1))              # every chunk of the window

    def _trunk(self, obs, goal):                                          # -> GPT outputs (B, h, E)
        c = self.config
        x = self.obs_proj(obs)                                            # (B, h, E)
        if c.goal_conditioned:
            x = torch.cat([self.obs_proj(goal)[:, None], x], 1)
        return self.gpt(x)[:, -obs.shape[1]:]                             # outputs at the observation positions

    def _logits(self, y, primary=None):                                   # y (..., E), primary (...) -> (..., G, C)
        c = self.config
        if not self.sequential:
            return self.code_head(y).unflatten(-1, (c.vq_groups, c.vq_codes))
        l1 = self.code_head(y)                                            # (..., C)
        told = torch.cat([y, F.one_hot(primary, c.vq_codes).to(y.dtype)], -1)
        rest = self.next_code_head(told).unflatten(-1, (c.vq_groups - 1, c.vq_codes))
        return torch.cat([l1.unsqueeze(-2), rest], -2)

    def _offsets(self, y):                                                # (..., E) -> (..., G, C, p, da)
        c = self.config
        return self.offset_head(y).unflatten(-1, (c.vq_groups, c.vq_codes, c.pred_horizon, c.action_dim))

    def compute_loss(self, batch):
        c = self.config
        self.vqvae.eval()
        a = batch["action"]                                               # (B, h, p, da)
        codes = self.vqvae.codes(a.flatten(0, 1))                         # (B*h, G) true codes
        y = self._trunk(batch["obs"], batch["goal"]).flatten(0, 1)        # (B*h, E)
        logits, offsets = self._logits(y, codes[:, 0]), self._offsets(y)  # (B*h, G, C), (B*h, G, C, p, da)
        l1 = focal_loss(logits[:, 0], codes[:, 0], c.focal_gamma)
        l2 = focal_loss(logits[:, 1], codes[:, 1], c.focal_gamma) if c.vq_groups > 1 else logits.new_zeros(())
        with torch.no_grad():
            centers = self.vqvae.decode(codes)
        off_loss = F.l1_loss(centers + offsets_at(offsets, codes), a.flatten(0, 1))
        loss = c.primary_code_weight * l1 + c.secondary_code_weight * l2 + c.offset_weight * off_loss
        return loss, {"focal_primary": float(l1.detach()), "focal_secondary": float(l2.detach()),
                      "offset_l1": float(off_loss.detach())}

    def predict_chunk(self, obs, goal):
        y = self._trunk(obs, goal)[:, -1]                                 # (B, E) the last position
        codes = self.choose_codes(y, self.code_temperature())             # (B, G)
        return self.vqvae.decode(codes) + offsets_at(self._offsets(y), codes)

    def code_temperature(self) -> float:
        """``start_temperature`` for the episode's first ``start_steps`` actions (``episode_step``, set by the
        control loop), else ``temperature``."""
        c = self.config
        if c.start_temperature is not None and self.episode_step < c.start_steps:
            return float(c.start_temperature)
        return float(c.temperature)

    def choose_codes(self, y, temperature: float, generator=None):       # (B, E) -> codes (B, G)
        """Sample each layer's code at ``temperature`` (argmax at 0); with ``sequential_codes``, c_1 first and the
        later layers told it."""
        if not self.sequential:
            return _choose(self._logits(y), temperature, generator)
        c1 = _choose(self.code_head(y)[:, None], temperature, generator)  # (B, 1)
        return torch.cat([c1, _choose(self._logits(y, c1[:, 0])[:, 1:], temperature, generator)], 1)


def _choose(logits, temperature: float, generator=None):                 # (B, G, C) -> codes (B, G)
    if temperature > 0:
        probs = torch.softmax(logits / temperature, -1)
        return torch.multinomial(probs.flatten(0, 1), 1, generator=generator).view(*logits.shape[:2])
    return logits.argmax(-1)
