"""Diffusion Policy with a transformer noise-prediction network conditioned on the embedding history.

Training (DDPM, epsilon prediction): for a normalised chunk A_0 = a_{t..t+p-1}, k ~ U{0..K-1}, eps ~ N(0, I),
    A_k = sqrt(abar_k) A_0 + sqrt(1 - abar_k) eps ,    loss = || eps - eps_theta(A_k, k, o_{t-h+1..t}) ||^2
Sampling: A_K ~ N(0, I), then K denoising steps of diffusers' DDPMScheduler; the EMA weights are used.

eps_theta (as in Diffusion Policy's TransformerForDiffusion with observations as condition): the condition tokens
[k-embedding, goal?, o_{t-h+1}, ..., o_t] pass through an MLP; the p action tokens pass through a transformer
decoder (causal self-attention, cross-attention to the condition tokens); a linear head gives eps per action.
"""

from __future__ import annotations

import copy
import math

import torch
import torch.nn as nn
import torch.nn.functional as F

from dynamo.policies.base import Phase, Policy
from dynamo.policies.diffusion.configuration import DiffusionConfig


class SinusoidalPosEmb(nn.Module):
    def __init__(self, dim: int):
        super().__init__()
        self.dim = dim

    def forward(self, k: torch.Tensor) -> torch.Tensor:                 # (B,) -> (B, dim)
        half = self.dim // 2
        f = torch.exp(-math.log(10000) * torch.arange(half, device=k.device) / (half - 1))
        x = k.float()[:, None] * f[None]
        return torch.cat([x.sin(), x.cos()], -1)


class NoiseTransformer(nn.Module):
    def __init__(self, c: DiffusionConfig):
        super().__init__()
        E = c.n_emb
        n_cond = 1 + c.obs_horizon + int(c.goal_conditioned)
        self.input_emb = nn.Linear(c.action_dim, E)
        self.pos_emb = nn.Parameter(torch.zeros(1, c.pred_horizon, E))
        self.time_emb = SinusoidalPosEmb(E)
        self.cond_obs_emb = nn.Linear(c.obs_dim, E)
        self.cond_pos_emb = nn.Parameter(torch.zeros(1, n_cond, E))
        self.cond_encoder = nn.Sequential(nn.Linear(E, 4 * E), nn.Mish(), nn.Linear(4 * E, E))
        self.drop = nn.Dropout(c.p_drop_emb)
        layer = nn.TransformerDecoderLayer(E, c.n_head, 4 * E, c.p_drop_attn, activation="gelu", batch_first=True,
                                           norm_first=True)
        self.decoder = nn.TransformerDecoder(layer, c.n_layer)
        self.ln_f = nn.LayerNorm(E)
        self.head = nn.Linear(E, c.action_dim)
        self.causal = c.causal_attn
        nn.init.normal_(self.pos_emb, std=0.02)
        nn.init.normal_(self.cond_pos_emb, std=0.02)

    def forward(self, x, k, obs, goal=None):            # x (B, p, da), k (B,), obs (B, h, D) -> eps (B, p, da)
        cond = [self.time_emb(k)[:, None]]
        if goal is not None:
            cond.append(self.cond_obs_emb(goal)[:, None])
        cond.append(self.cond_obs_emb(obs))
        cond = torch.cat(cond, 1)
        memory = self.cond_encoder(self.drop(cond + self.cond_pos_emb[:, : cond.shape[1]]))
        T = x.shape[1]
        h = self.drop(self.input_emb(x) + self.pos_emb[:, :T])
        mask = torch.triu(torch.full((T, T), float("-inf"), device=x.device), 1) if self.causal else None
        h = self.decoder(h, memory, tgt_mask=mask, tgt_is_causal=self.causal)
        return self.head(self.ln_f(h))


class DiffusionPolicy(Policy):
    name = "diffusion"
    config_class = DiffusionConfig

    def __init__(self, config: DiffusionConfig):
        super().__init__(config)
        from diffusers import DDPMScheduler

        c = config
        self.net = NoiseTransformer(c)
        self.ema = copy.deepcopy(self.net).requires_grad_(False)
        self.register_buffer("ema_step", torch.zeros((), dtype=torch.long))
        self.scheduler = DDPMScheduler(num_train_timesteps=c.num_train_timesteps, beta_schedule=c.beta_schedule,
                                       clip_sample=c.clip_sample, prediction_type=c.prediction_type)

    def phases(self, total_steps):
        c = self.config
        return [Phase("train", total_steps, list(self.net.parameters()), self.compute_loss, c.lr, c.weight_decay,
                      before=self._reset_ema, after_step=self._update_ema)]

    def _reset_ema(self):
        self.ema.load_state_dict(self.net.state_dict())
        self.ema_step.zero_()

    @torch.no_grad()
    def _update_ema(self):
        c = self.config
        self.ema_step += 1
        decay = min(c.ema_max_decay, max(0.0, 1 - (1 + float(self.ema_step)) ** -c.ema_power))
        for pe, p in zip(self.ema.parameters(), self.net.parameters()):
            pe.lerp_(p, 1 - decay)
        for be, b in zip(self.ema.buffers(), self.net.buffers()):
            be.copy_(b)

    def compute_loss(self, batch):
        c = self.config
        a0 = batch["action"][:, -1]                                         # (B, p, da)
        noise = torch.randn_like(a0)
        k = torch.randint(0, c.num_train_timesteps, (len(a0),), device=a0.device)
        ak = self.scheduler.add_noise(a0, noise, k)
        goal = batch["goal"] if c.goal_conditioned else None
        eps = self.net(ak, k, batch["obs"], goal)
        target = noise if c.prediction_type == "epsilon" else a0
        return F.mse_loss(eps, target), {}

    def predict_chunk(self, obs, goal):
        c = self.config
        g = goal if c.goal_conditioned else None
        x = torch.randn(len(obs), c.pred_horizon, c.action_dim, device=obs.device)
        self.scheduler.set_timesteps(c.num_inference_steps)
        for k in self.scheduler.timesteps:
            eps = self.ema(x, k.expand(len(obs)).to(obs.device), obs, g)
            x = self.scheduler.step(eps, k, x).prev_sample
        return x
