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
    RULES = {"hidden_dim": ">= 1", "depth": ">= 0", "dropout": "[0, 1)"}


PRESETS = {
    # Table 13 (the paper's Push-T row; --scale paper sets its 2,000 epochs)
    "pusht-paper": dict(obs_horizon=5, pred_horizon=5, action_horizon=5, hidden_dim=256, depth=8, lr=1e-4, batch_size=256,
                  weight_decay=0.0),
    # Push-T *state* (the lead's calibration): two stacked states, predict 8, execute 4, small input noise. On 140
    # scripted-expert demos, 50 episodes, mean final coverage grows with steps: 4k -> 0.31, 8k -> 0.56, 16k -> 0.62
    # (batch 256, lr 1e-3, 1 CPU thread: 16k steps ~ 4 min).
    "pusht-state": dict(obs_horizon=2, pred_horizon=8, action_horizon=4, hidden_dim=256, depth=8, lr=1e-3,
                        batch_size=256, input_noise=0.05),
    # the default for Push-T (issue 11's CPU budget): that row for 32k steps. On 100 expert demos at 64 px, ground-truth
    # state: 16k steps -> 0.43 mean final coverage, 32k -> 0.48 (20 episodes, eval seed 0) and 0.53 / 36% success
    # (50 episodes, eval seed 1); 32k steps take 6-11 min on one thread
    "pusht": dict(obs_horizon=2, pred_horizon=8, action_horizon=4, hidden_dim=256, depth=8, lr=1e-3,
                  batch_size=256, input_noise=0.05, steps=32000),
    # toy_fixed / toy_fixed_arm (dynamo.envs.toy_fixed), 100 expert demos at 64 px (2,313 steps: 100 epochs = 1,000
    # steps, 14-19 s on 1 CPU thread). Success over seeded rollouts, state / random-init ResNet18 pixels:
    # toy_fixed 0.94 (50 episodes) / 0.90 (20) and 0.82 (50, eval seed 1); toy_fixed_arm 0.90 (50) / 0.38 (50).
    # One state instead of two (toy_fixed): state 0.96 (50), pixels 0.76 (50, eval seed 1).
    "toy_fixed": dict(obs_horizon=2, pred_horizon=8, action_horizon=2, hidden_dim=256, depth=8, lr=1e-3,
                      batch_size=256, epochs=100, input_noise=0.05),
}
PRESETS["toy_fixed_arm"] = PRESETS["toy_fixed"]
