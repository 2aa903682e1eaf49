"""BAKU on frozen embeddings: view / proprioception / task / action tokens, a causal trunk, an MLP chunk head.

Notation (normalised inputs, see :mod:`dynamo.policies.base`): obs (B, h, D) with D = V*E (+ k proprioception),
task (B,) int64, C = n_embd, p = pred_horizon, da = action_dim. Tokens of step i, in order::

    [task]  view_1 .. view_V  [proprio]  action          n_tok = V + 1 (+1 task) (+1 proprio) per step

The trunk (the nanoGPT blocks of :mod:`dynamo.ssl.transformer`, causal) reads the h * n_tok tokens with learned
positions; step i's action token therefore sees the task and the observations of steps <= i. Its output goes
through the head to the chunk a_{s_i .. s_i+p-1}; training regresses every step's chunk (MSE), inference returns the
last step's. The task embedding is a learned vector per task index, or a projection of the instruction's sentence
embedding (``task_encoder``, kept as the buffer ``task_text``); with ``task_film`` it also scales and shifts the
view and proprioception tokens (FiLM, initialised to the identity).
"""

from __future__ import annotations

import numpy as np
import torch
import torch.nn as nn
import torch.nn.functional as F

from dynamo.errors import DynamoError
from dynamo.policies.base import Policy
from dynamo.policies.baku.configuration import BakuConfig
from dynamo.policies.mlp.modeling import mlp
from dynamo.ssl.transformer import Block, TransformerConfig


class BakuPolicy(Policy):
    name = "baku"
    config_class = BakuConfig

    def __init__(self, config: BakuConfig):
        super().__init__(config)
        c = config
        C = c.n_embd
        self.view_dim = (c.obs_dim - c.proprio_dims) // c.n_views                    # E
        self.view_proj = nn.ModuleList([nn.Linear(self.view_dim, C) for _ in range(c.n_views)])
        self.proprio_proj = nn.Linear(c.proprio_dims, C) if c.proprio_dims else None
        self.action_token = nn.Parameter(torch.randn(C) * 0.02)
        if c.task_conditioned:
            if c.n_tasks < 1:
                raise DynamoError("baku setting n_tasks=0: a task-conditioned policy is trained on a store with tasks "
                                  "(meta/episode_tasks); --set task_conditioned=false trains it without")
            if c.task_encoder:
                if c.task_text_dim < 1:
                    raise DynamoError("baku setting task_text_dim=0 with task_encoder: it is filled by training "
                                      "(the sentence embedding size)")
                self.register_buffer("task_text", torch.zeros(c.n_tasks, c.task_text_dim))   # (n_tasks, d_text)
                self.task_proj = nn.Sequential(nn.Linear(c.task_text_dim, C), nn.GELU(), nn.Linear(C, C))
            else:
                self.task_emb = nn.Embedding(c.n_tasks, C)
            if c.task_film:
                self.film = nn.Linear(C, 2 * C)                                        # -> (gamma, beta)
                nn.init.zeros_(self.film.weight)
                nn.init.zeros_(self.film.bias)
        self.n_tok = c.n_views + 1 + int(bool(c.proprio_dims)) + int(c.task_conditioned)
        T = c.obs_horizon * self.n_tok
        self.pos_emb = nn.Parameter(torch.randn(1, T, C) * 0.02)
        tcfg = TransformerConfig(in_dim=C, out_dim=C, block_size=T, n_layer=c.n_layer, n_head=c.n_head, n_embd=C,
                                 dropout=c.dropout, causal=True)
        self.drop = nn.Dropout(c.dropout)
        self.blocks = nn.ModuleList([Block(tcfg) for _ in range(c.n_layer)])
        self.ln_f = nn.LayerNorm(C)
        self.head = mlp(C, c.head_hidden, c.head_depth, c.pred_horizon * c.action_dim, c.dropout)

    # -- the task
    def set_task_text(self, text: np.ndarray | torch.Tensor) -> None:
        """The instruction embeddings (n_tasks, d_text) of ``task_encoder`` (train_policy fills them once)."""
        t = torch.as_tensor(np.asarray(text, np.float32))
        if tuple(t.shape) != tuple(self.task_text.shape):
            raise DynamoError(f"baku: {tuple(t.shape)} instruction embeddings for a table of "
                              f"{tuple(self.task_text.shape)}")
        self.task_text.copy_(t)

    def task_embedding(self, task: torch.Tensor) -> torch.Tensor:          # (B,) int64 -> (B, C)
        if self.config.task_encoder:
            return self.task_proj(self.task_text[task])
        return self.task_emb(task)

    # -- the trunk
    def _forward(self, obs: torch.Tensor, task: torch.Tensor | None) -> torch.Tensor:
        """obs (B, h, D) normalised, task (B,) -> action chunks of every step (B, h, p, da), normalised."""
        c = self.config
        B, h, _ = obs.shape
        V, E = c.n_views, self.view_dim
        views = obs[..., : V * E].reshape(B, h, V, E)
        toks = [proj(views[:, :, v]) for v, proj in enumerate(self.view_proj)]        # V x (B, h, C)
        if self.proprio_proj is not None:
            toks.append(self.proprio_proj(obs[..., V * E:]))
        if c.task_conditioned:
            t = self.task_embedding(task)                                             # (B, C)
            if c.task_film:
                gamma, beta = self.film(t)[:, None].chunk(2, dim=-1)                  # (B, 1, C) each
                toks = [x * (1 + gamma) + beta for x in toks]
            toks.insert(0, t[:, None].expand(B, h, -1))
        toks.append(self.action_token.expand(B, h, -1))
        x = torch.stack(toks, dim=2).reshape(B, h * self.n_tok, -1)                   # (B, h n_tok, C)
        x = self.drop(x + self.pos_emb[:, : h * self.n_tok])
        for blk in self.blocks:
            x = blk(x)
        a = self.ln_f(x).view(B, h, self.n_tok, -1)[:, :, -1]                          # (B, h, C) action tokens
        return self.head(a).view(B, h, c.pred_horizon, c.action_dim)

    def compute_loss(self, batch):
        task = batch.get("task")
        if self.config.task_conditioned and task is None:
            raise DynamoError("baku: the training windows carry no task (a store with meta/episode_tasks is needed)")
        loss = F.mse_loss(self._forward(batch["obs"], task), batch["action"])       # every step's chunk (B, h, p, da)
        return loss, {}

    def predict_chunk(self, obs, goal, task=None):
        if self.config.task_conditioned:
            task = torch.as_tensor(task, dtype=torch.long, device=obs.device).reshape(-1).expand(len(obs))
            bad = (task < 0) | (task >= self.config.n_tasks)
            if not _tracing() and bool(bad.any()):
                raise DynamoError(f"baku: unknown task index {int(task[bad][0])}; the policy knows tasks "
                                  f"0-{self.config.n_tasks - 1}")
        return self._forward(obs, task)[:, -1]                                         # (B, p, da)


def _tracing() -> bool:
    """Inside torch.jit.trace or torch.export (dynamo export): no data-dependent check there."""
    compiler = getattr(torch, "compiler", None)
    return bool(torch.jit.is_tracing() or (compiler is not None and (
        getattr(compiler, "is_compiling", lambda: False)() or getattr(compiler, "is_exporting", lambda: False)())))
