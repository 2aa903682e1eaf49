"""MLP with action chunking (Zhao et al. 2023 style chunks): Table 13 of the DynaMo paper."""

from __future__ import annotations

from dataclasses import dataclass

from dynamo.policies.base import PolicyConfig


@dataclass
class MLPConfig(PolicyConfig):
    # Table 13 (Push-T): hidden 256, depth 8, observation context 5, prediction context 5, lr 1e-4, batch 256
    obs_horizon: int = 5
    pred_horizon: int = 5
    action_horizon: int = 5
    hidden_dim: int = 256
    depth: int = 8            # hidden layers
    dropout: float = 0.0
    lr: float = 1e-4
    batch_size: int = 256


PRESETS = {
    "pusht": dict(obs_horizon=5, pred_horizon=5, action_horizon=5, hidden_dim=256, depth=8, lr=1e-4, batch_size=256,
                  weight_decay=0.0),
    # the lead's calibration on Push-T *state* (140 demos): two stacked states, predict 8, execute 4, small input noise
    "pusht-state": dict(obs_horizon=2, pred_horizon=8, action_horizon=4, hidden_dim=256, depth=8, lr=1e-3,
                        batch_size=256, input_noise=0.05),
}
