"""VQ-BeT (Lee et al. 2024): residual-VQ action tokens + a GPT prior. Table 11 of the DynaMo paper as presets."""

from __future__ import annotations

from dataclasses import dataclass

from dynamo.errors import DynamoError
from dynamo.policies.base import PolicyConfig


@dataclass
class VQBeTConfig(PolicyConfig):
    # window (obs_horizon) / prediction window (pred_horizon), Push-T row of Table 11
    obs_horizon: int = 5
    pred_horizon: int = 5
    action_horizon: int = 5           # the whole predicted chunk is executed
    # phase 1: residual VQ-VAE over action chunks
    vq_groups: int = 2                # residual quantizer layers ("groups"): primary + secondary code
    vq_codes: int = 16                # codebook size per layer
    vq_dim: int = 256                 # latent size
    vq_hidden: int = 128              # MLP encoder / decoder width
    vq_decay: float = 0.9             # EMA decay of the codebook
    vqvae_steps: int | None = None    # phase-1 steps (None: a quarter of the total steps, at least 200)
    vqvae_lr: float = 1e-3
    # phase 2: GPT prior over the observation window
    n_layer: int = 6
    n_head: int = 6
    n_embd: int = 120
    dropout: float = 0.1
    focal_gamma: float = 2.0
    primary_code_weight: float = 5.0
    secondary_code_weight: float = 0.5
    sequential_codes: bool = False    # later layers' code head is told the primary code (VQ-BeT's sequentially_select)
    offset_weight: float = 100.0      # L1 offset loss on normalised actions
    temperature: float = 1.0          # code sampling temperature at inference (0: argmax)
    # the first `start_steps` actions of an episode choose their codes at `start_temperature` instead (None: the
    # `temperature` throughout): a fork at the episode's start (the kitchen's first task) sampled from the code head's
    # own distribution, the rest of the episode near-argmax
    start_temperature: float | None = None
    start_steps: int = 0
    # Table 11, Push-T
    batch_size: int = 512
    lr: float = 5.5e-5
    weight_decay: float = 2e-4
    RUNTIME = PolicyConfig.RUNTIME + ("temperature", "start_temperature", "start_steps")
    RULES = {"vq_groups": ">= 1", "vq_codes": ">= 1", "vq_dim": ">= 1", "vq_hidden": ">= 1", "vq_decay": "[0, 1)",
             "vqvae_steps": ">= 1", "vqvae_lr": "> 0", "n_layer": ">= 1", "n_head": ">= 1", "n_embd": ">= 1",
             "dropout": "[0, 1)", "focal_gamma": ">= 0", "primary_code_weight": ">= 0",
             "secondary_code_weight": ">= 0", "offset_weight": ">= 0", "temperature": ">= 0",
             "start_temperature": ">= 0", "start_steps": ">= 0"}

    def validate(self) -> None:
        """The base rules, and the GPT's width: n_embd a multiple of n_head."""
        super().validate()
        if self.n_embd % self.n_head:
            raise DynamoError(f"vqbet setting n_embd={self.n_embd} must be a multiple of n_head={self.n_head}")


# Table 11 (window, prediction window, lr, weight decay, batch; epochs are set on the command line)
PRESETS = {
    "kitchen-paper": dict(batch_size=2048, obs_horizon=10, pred_horizon=1, action_horizon=1, lr=5.5e-5, weight_decay=2e-4),
    "blockpush-paper": dict(batch_size=64, obs_horizon=3, pred_horizon=1, action_horizon=1, lr=1e-4, weight_decay=0.0),
    "pusht-paper": dict(batch_size=512, obs_horizon=5, pred_horizon=5, action_horizon=5, lr=5.5e-5, weight_decay=2e-4),
    "libero": dict(batch_size=64, obs_horizon=10, pred_horizon=1, action_horizon=1, lr=5.5e-5, weight_decay=2e-4,
                   goal_conditioned=True),
    # CPU-sized variant for the Push-T state reference runs (1 thread, minutes): smaller GPT, higher lr. 140 demos,
    # 50 episodes: 2.5k prior steps -> 0.15 mean final coverage (0.42 max), 6k -> 0.54 (0.69 max); 16-action chunks
    # were worse (0.03 at 2k)
    "pusht-state": dict(batch_size=128, obs_horizon=5, pred_horizon=5, action_horizon=5, lr=5e-4, weight_decay=2e-4,
                        n_layer=3, n_head=4, n_embd=96, dropout=0.0, vqvae_steps=400, input_noise=0.05),
}
# The CPU defaults per env (docs/results/<env>-vqbet-cpu, 2-core CPU, one thread beside other jobs).
# Push-T: the CPU row at 24k prior steps. 100 expert demos (64 px store, seed 0), ground-truth state, 50 rollouts:
# 0.513 / 0.575 / 0.521 mean final coverage over eval seeds 0-2 (0.54 +- 0.03; 44 min of training); at 6k steps
# 0.354 (its training-window action error is 2x larger); argmax codes (temperature 0) 0.42 at 24k, 0.14 at 6k.
PRESETS["pusht"] = dict(PRESETS["pusht-state"], steps=24000)
# Block Pushing: the CPU GPT with Table 11's windows (3 observations, one action a step), 24k prior steps, argmax
# codes. 1,000 oracle demos, state, 50 rollouts: 0.96 / 0.82 / 1.08 blocks in target over eval seeds 0-2
# (0.95 +- 0.13; 29 min of training); sampled codes (temperature 1) 0.50 at 12k steps against argmax's 0.90; from
# 100 demos 0.10 (argmax) -- the data, not the head, limits it there. The paper's row is "blockpush-paper".
# Codes at temperature 0.1 (chosen on the kitchen's state row, below): 1.08 / 1.00 / 1.00 (1.03 +- 0.05).
PRESETS["blockpush"] = dict(PRESETS["pusht-state"], obs_horizon=3, pred_horizon=1, action_horizon=1, steps=24000,
                            temperature=0.1)
# Franka Kitchen: the CPU GPT with Table 11's windows (10 observations, one action a step), 28 epochs, codes at
# temperature 0.1. 100 demos with perturbed execution (collect --set action_noise=0.1), state, 50 rollouts: argmax
# codes stand still where the expert hands one move over to the next (the code head split between "hold" and "go",
# the arm commanded its gravity feed-forward alone) -- 1.46 tasks at eval seed 0; temperature 0.1 2.20 (0.05: 1.86,
# 0.2: 2.18, 0.3: 1.74, 1: 0.56), chosen there; 2.20 / 2.14 / 1.80 over eval seeds 0-2 (2.05 +- 0.22; argmax
# 1.54 +- 0.09; 13 min of training). The paper's row is "kitchen-paper".
# The budget is 28 passes over the training windows (epochs; `--steps N` still wins), not a step count: on the 100
# demos 6,000 steps (27.7 passes) is the peak (3k 1.58, 24k 1.25), on the paper's 566 demos 6,000 steps (5 passes)
# give 1.69 +- 0.10 and 34,000 (27.9 passes) 3.06 / 3.30 / 3.42 (3.26 +- 0.18; held-out action error 0.117 against
# the 100-demo head's 0.180). 28 epochs are 6,076 steps on the 100 demos, 34,160 on the 566; kitchen policies trained
# before 2026-12-25 ran at steps=6000 (their policy.json says so; `--steps 6000` retrains them exactly).
PRESETS["kitchen"] = dict(PRESETS["pusht-state"], obs_horizon=10, pred_horizon=1, action_horizon=1, epochs=28,
                          temperature=0.1)
