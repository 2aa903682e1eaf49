"""BAKU (Haldar et al. 2024): a multi-task transformer policy, here on frozen embeddings.

Per observation step: one token per camera view (its slice of the feature), one for the proprioception (when
``proprio_dims`` > 0), one for the task, and a learned action token; a causal transformer trunk reads the tokens of
the last ``obs_horizon`` steps, and an MLP head maps each step's action-token output to a chunk of ``pred_horizon``
actions. At run time the overlapping chunks are averaged (temporal ensembling, ACT's exponential weights).
"""

from __future__ import annotations

from dataclasses import dataclass

from dynamo.errors import DynamoError
from dynamo.policies.base import PolicyConfig


@dataclass
class BakuConfig(PolicyConfig):
    obs_horizon: int = 2            # history window (steps of tokens the trunk reads)
    pred_horizon: int = 10          # BAKU's action chunk
    action_horizon: int = 1         # with temporal_ensemble the policy is queried every step anyway
    n_views: int = 1                # V: the feature's first V*E dims are V view embeddings; filled from the data
    n_embd: int = 128               # token width
    n_layer: int = 4
    n_head: int = 4
    dropout: float = 0.1
    head_hidden: int = 256          # the MLP action head
    head_depth: int = 2
    task_conditioned: bool = True   # the task token (false: the same policy without it, an ablation)
    task_film: bool = False         # also FiLM the view / proprioception tokens by the task embedding
    n_tasks: int = 0                # filled from the store's task table
    task_encoder: str | None = None  # a local sentence-transformers model folder; None: a learned embedding per task
    task_text_dim: int = 0          # the sentence embedding size; filled when task_encoder is used
    temporal_ensemble: bool = True  # average the overlapping chunks at run time (off: execute action_horizon)
    ensemble_k: float = 0.01        # weights exp(-k i), i = 0 for the oldest prediction (ACT, BAKU)
    lr: float = 1e-4
    weight_decay: float = 1e-4
    batch_size: int = 256
    RUNTIME = PolicyConfig.RUNTIME + ("temporal_ensemble", "ensemble_k")
    RULES = {"n_views": ">= 1", "n_embd": ">= 1", "n_layer": ">= 1", "n_head": ">= 1", "dropout": "[0, 1)",
             "head_hidden": ">= 1", "head_depth": ">= 0", "n_tasks": ">= 0", "task_text_dim": ">= 0",
             "ensemble_k": ">= 0"}

    def validate(self) -> None:
        super().validate()
        bad = None
        if self.n_embd % self.n_head:
            bad = f"n_embd={self.n_embd} is not divisible by n_head={self.n_head}"
        elif self.goal_conditioned:
            bad = "goal_conditioned=true is not supported by baku (it is conditioned on the task: task_conditioned)"
        elif self.task_film and not self.task_conditioned:
            bad = "task_film=true needs task_conditioned=true"
        elif self.obs_dim and (self.obs_dim - self.proprio_dims) % self.n_views:
            bad = (f"n_views={self.n_views} does not divide the {self.obs_dim - self.proprio_dims} embedding dims "
                   f"(obs_dim {self.obs_dim} - proprio_dims {self.proprio_dims})")
        if bad:
            raise DynamoError(f"baku setting {bad}")


PRESETS = {
    # LIBERO Goal: BAKU's chunk of 10 with temporal ensembling and a history of 2 (from pixels add the 16
    # proprioception dims: --proprio 16). Not calibrated yet: no rollout numbers were measured with it.
    "libero": dict(obs_horizon=2, pred_horizon=10, action_horizon=1, lr=1e-4, batch_size=256, epochs=100),
}
PRESETS["libero_goal"] = PRESETS["libero"]
