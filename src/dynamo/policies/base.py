"""The interface every policy head implements: its config, its training phases, its action-chunk prediction.

Notation (per training window ending at step t of one episode; the windows are
:class:`dynamo.data.windows.PolicyWindows`):

    obs     o_{t-h+1..t}                    (B, h, D)      features: embeddings (+ proprioception), normalised
    action  a_{s..s+p-1} for each obs step s  (B, h, p, da)  the action chunk starting at every step of the window
    goal    g = feature of the episode's last frame   (B, D)   only for goal-conditioned policies

``h`` is the observation horizon (window), ``p`` the prediction horizon (chunk length). A policy predicts the chunk
a_{t..t+p-1} from the window ending at t; at deployment the first ``action_horizon`` actions of each chunk are
executed before the next query.

A policy is a ``PolicyConfig`` dataclass and a ``Policy`` module (LeRobot's configuration / modeling split). The
rest lives beside this file: the registry (:mod:`~dynamo.policies.factory`), the training loop
(:mod:`~dynamo.policies.train`) and save / load as safetensors + JSON (:mod:`~dynamo.policies.pretrained`).
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Callable

import torch
import torch.nn as nn

from dynamo.data.windows import PolicyWindows
from dynamo.errors import DynamoError
from dynamo.policies.normalize import Normalizer


@dataclass
class PolicyConfig:
    """The fields every policy has; each policy's ``configuration.py`` extends it with its own and its presets."""

    obs_dim: int = 0              # D: feature size (embedding V*E, + proprio_dims); filled from the data
    action_dim: int = 0           # da; filled from the data
    obs_horizon: int = 2          # h: observations seen per query (window size)
    pred_horizon: int = 8         # p: actions predicted per query, starting at the current step
    action_horizon: int = 8       # actions executed from each chunk before querying again (<= p)
    goal_conditioned: bool = False  # goal feature (episode's last frame) given as a prefix / extra input
    proprio_dims: int = 0         # > 0: the first k state dims (agent position for Push-T: 2) appended to the features
    input_noise: float = 0.0      # std of Gaussian noise on normalised observations during training
    batch_size: int = 256
    lr: float = 1e-4
    weight_decay: float = 0.0
    epochs: int = 100             # used when steps is None: steps = epochs * ceil(N / batch_size)
    steps: int | None = None
    warmup_steps: int = 100
    grad_clip: float = 1.0
    seed: int = 0

    def total_steps(self, n_windows: int) -> int:
        if self.steps is not None:
            return int(self.steps)
        return int(self.epochs) * max(1, math.ceil(n_windows / self.batch_size))

    # what each field allows beyond its type (dynamo.settings); subclasses add their own fields' rules
    RULES = {
        "obs_dim": ">= 0", "action_dim": ">= 0", "obs_horizon": ">= 1", "pred_horizon": ">= 1",
        "action_horizon": ">= 1", "proprio_dims": ">= 0", "input_noise": ">= 0", "batch_size": ">= 1", "lr": "> 0",
        "weight_decay": ">= 0", "epochs": ">= 1", "steps": ">= 1", "warmup_steps": ">= 0", "grad_clip": ">= 0",
        "seed": "[0, 4294967295]",
    }

    # run-time settings: read only when acting, so `dynamo eval --set` / `load_policy(overrides=)` may change them on a
    # trained policy (LeRobot's n_action_steps); every other field shapes the weights or the training
    RUNTIME = ("action_horizon",)

    def validate(self) -> None:
        """The rules that tie fields together (each field's own are in RULES)."""
        if self.action_horizon > self.pred_horizon:
            raise DynamoError(f"policy setting action_horizon={self.action_horizon} is out of range; it takes an "
                              f"integer in [1, pred_horizon={self.pred_horizon}]")


def config_from_dict(cls, d: dict, where: str = "policy setting"):
    """``cls`` (a PolicyConfig) from a dict of fields, each checked by the one settings validator (dynamo.settings)."""
    from dynamo.settings import make_checked

    return make_checked(cls, d, where)


# ---- model -----------------------------------------------------------------------------------------------------
@dataclass
class Phase:
    """One stage of training: its own optimiser over ``params`` for ``steps`` steps of ``loss_fn(batch)``."""

    name: str
    steps: int
    params: list
    loss_fn: Callable[[dict], tuple[torch.Tensor, dict]]
    lr: float
    weight_decay: float = 0.0
    before: Callable[[], None] | None = None   # called once when the phase starts
    after_step: Callable[[], None] | None = None


class Policy(nn.Module):
    """Base: normalisers, the normalised-window hooks subclasses fill, and action-chunk prediction."""

    name = "base"
    config_class = PolicyConfig
    # the actions taken so far in the current episode, set by the control loop (dynamo.policies.deploy) before each
    # prediction; a policy whose inference changes over an episode reads it (VQ-BeT's start_temperature)
    episode_step: int = 0

    def __init__(self, config: PolicyConfig):
        super().__init__()
        config.validate()
        if config.obs_dim <= 0 or config.action_dim <= 0:
            raise DynamoError(f"{self.name}: obs_dim and action_dim must be set from the data (got {config.obs_dim}, {config.action_dim})")
        self.config = config
        self.obs_norm = Normalizer(config.obs_dim)
        self.action_norm = Normalizer(config.action_dim)

    # -- statistics and data
    def prepare(self, windows: PolicyWindows) -> None:
        """Called once before training: normalisation statistics from the training data (kNN also stores it)."""
        self.obs_norm.load_state_dict(Normalizer.zscore(windows.feats.numpy()).state_dict())
        self.action_norm.load_state_dict(Normalizer.minmax(windows.actions.numpy()).state_dict())

    def normalize_batch(self, batch: dict, train: bool) -> dict:
        obs = self.obs_norm(batch["obs"])
        goal = self.obs_norm(batch["goal"])
        if train and self.config.input_noise > 0:
            obs = obs + self.config.input_noise * torch.randn_like(obs)
            goal = goal + self.config.input_noise * torch.randn_like(goal)
        out = {"obs": obs, "goal": goal, "action": self.action_norm(batch["action"])}
        if "task" in batch:
            out["task"] = batch["task"]                                    # (B,) int64, task-conditioned policies
        return out

    # -- training
    def compute_loss(self, batch: dict) -> tuple[torch.Tensor, dict]:
        """batch normalised (see module doc) -> (scalar loss, {name: float} logs)."""
        raise NotImplementedError

    def phases(self, total_steps: int) -> list[Phase]:
        c = self.config
        return [Phase("train", total_steps, [p for p in self.parameters() if p.requires_grad], self.compute_loss, c.lr, c.weight_decay)]

    # -- inference
    def predict_chunk(self, obs: torch.Tensor, goal: torch.Tensor | None) -> torch.Tensor:
        """Normalised obs (B, h, D) [+ goal (B, D)] -> normalised action chunk (B, p, da)."""
        raise NotImplementedError

    @property
    def task_conditioned(self) -> bool:
        """Whether the policy reads a task index (``task`` in batches and at act time); see policies/baku."""
        return bool(getattr(self.config, "task_conditioned", False))

    @torch.no_grad()
    def act_chunk(self, obs: torch.Tensor, goal: torch.Tensor | None = None,
                  task: torch.Tensor | None = None) -> torch.Tensor:
        """Raw features (B, h, D) [+ raw goal (B, D)] [+ task index (B,) int64] -> raw action chunk (B, p, da)."""
        was = self.training
        self.eval()
        g = self.obs_norm(goal) if goal is not None else None
        if self.config.goal_conditioned and g is None:
            raise DynamoError(f"{self.name}: this policy is goal-conditioned; give it a goal observation (set_goal)")
        if self.task_conditioned:
            if task is None:
                raise DynamoError(f"{self.name}: this policy is task-conditioned; give it a task (set_task)")
            pred = self.predict_chunk(self.obs_norm(obs), g, task=task)
        else:
            pred = self.predict_chunk(self.obs_norm(obs), g)
        out = self.action_norm.unnormalize(pred)
        self.train(was)
        return out
