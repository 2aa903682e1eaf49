"""Diffusion Policy (Chi et al. 2023), transformer noise-prediction network: Table 12 of the DynaMo paper."""

from __future__ import annotations

from dataclasses import dataclass

from dynamo.errors import DynamoError
from dynamo.policies.base import PolicyConfig


@dataclass
class DiffusionConfig(PolicyConfig):
    # Table 12 (Push-T): observation horizon 2, prediction horizon 10, action horizon 8, lr 1e-4, batch 256, wd 0
    obs_horizon: int = 2
    pred_horizon: int = 10
    action_horizon: int = 8
    batch_size: int = 256
    lr: float = 1e-4
    weight_decay: float = 0.0
    # noise-prediction transformer (Diffusion Policy's Push-T defaults)
    n_layer: int = 8
    n_head: int = 4
    n_emb: int = 256
    p_drop_emb: float = 0.0
    p_drop_attn: float = 0.01
    causal_attn: bool = True
    # DDPM (diffusers): 100 steps, squaredcos_cap_v2, epsilon prediction
    num_train_timesteps: int = 100
    num_inference_steps: int = 100
    beta_schedule: str = "squaredcos_cap_v2"
    prediction_type: str = "epsilon"
    clip_sample: bool = True
    # EMA of the weights (Diffusion Policy's EMAModel: decay = 1 - (1 + step)^-power, capped)
    ema_power: float = 0.75
    ema_max_decay: float = 0.9999
    RUNTIME = PolicyConfig.RUNTIME + ("num_inference_steps",)
    RULES = {"n_layer": ">= 1", "n_head": ">= 1", "n_emb": ">= 1", "p_drop_emb": "[0, 1)", "p_drop_attn": "[0, 1)",
             "num_train_timesteps": ">= 1", "num_inference_steps": ">= 1",
             "beta_schedule": ("linear", "scaled_linear", "squaredcos_cap_v2", "sigmoid"),
             "prediction_type": ("epsilon", "sample"), "ema_power": "> 0", "ema_max_decay": "[0, 1]"}

    def validate(self) -> None:
        """The base rules, the transformer's width (n_emb a multiple of n_head), and no more inference steps than
        the trained diffusion steps."""
        super().validate()
        if self.n_emb % self.n_head:
            raise DynamoError(f"diffusion setting n_emb={self.n_emb} must be a multiple of n_head={self.n_head}")
        if self.num_inference_steps > self.num_train_timesteps:
            raise DynamoError(f"diffusion setting num_inference_steps={self.num_inference_steps} is out of range; it "
                              f"takes an integer in [1, num_train_timesteps={self.num_train_timesteps}]")


_PUSHT_CPU = dict(obs_horizon=2, pred_horizon=16, action_horizon=8, batch_size=128, lr=1e-3,
                  weight_decay=0.0, n_layer=2, n_emb=128, num_inference_steps=10)
PRESETS = {
    # Table 12 (the paper's Push-T row; --scale paper sets its 2,000 epochs)
    "pusht-paper": dict(obs_horizon=2, pred_horizon=10, action_horizon=8, batch_size=256, lr=1e-4, weight_decay=0.0),
    # CPU-sized variant for the Push-T state reference runs (1 thread, minutes): a 2-layer net, Diffusion Policy's
    # own Push-T horizons (predict 16, execute 8), 10 DDPM inference steps (of the 100 trained) to keep rollouts short
    "pusht-state": _PUSHT_CPU,
    "pusht": _PUSHT_CPU,   # the default for Push-T: the CPU row (Diffusion Policy is far from solving it at this size)
}
