"""MLP with action chunking: flatten the last h features, regress the next p actions (MSE, normalised actions)."""

from __future__ import annotations

import torch
import torch.nn as nn
import torch.nn.functional as F

from dynamo.policies.base import Policy
from dynamo.policies.mlp.configuration import MLPConfig


def mlp(d_in: int, hidden: int, depth: int, d_out: int, dropout: float = 0.0) -> nn.Sequential:
    layers, d = [], d_in
    for _ in range(depth):
        layers += [nn.Linear(d, hidden), nn.GELU()] + ([nn.Dropout(dropout)] if dropout else [])
        d = hidden
    return nn.Sequential(*layers, nn.Linear(d, d_out))


class MLPPolicy(Policy):
    name = "mlp"
    config_class = MLPConfig

    def __init__(self, config: MLPConfig):
        super().__init__(config)
        c = config
        d_in = c.obs_horizon * c.obs_dim + (c.obs_dim if c.goal_conditioned else 0)
        self.net = mlp(d_in, c.hidden_dim, c.depth, c.pred_horizon * c.action_dim, c.dropout)

    def _forward(self, obs, goal):                    # obs (B, h, D) -> (B, p, da)
        x = obs.flatten(1)
        if self.config.goal_conditioned:
            x = torch.cat([goal, x], dim=1)
        return self.net(x).view(len(obs), self.config.pred_horizon, self.config.action_dim)

    def compute_loss(self, batch):
        target = batch["action"][:, -1]               # (B, p, da): chunk from the window's last step
        loss = F.mse_loss(self._forward(batch["obs"], batch["goal"]), target)
        return loss, {}

    def predict_chunk(self, obs, goal):
        return self._forward(obs, goal)
