"""Momentum (EMA) target networks and MoCo-v3's cosine schedule for the momentum beta."""

from __future__ import annotations

import copy
import math

import torch
import torch.nn as nn


def moco_beta(step: int, total_steps: int, beta0: float) -> float:
    """MoCo-v3 schedule: beta rises from beta0 to 1 along a half cosine over training."""
    if total_steps <= 0:
        return beta0
    return 1.0 - (1.0 - beta0) * 0.5 * (1.0 + math.cos(math.pi * min(step, total_steps) / total_steps))


def make_target(online: nn.Module) -> nn.Module:
    """A frozen copy of ``online`` that only moves by :func:`ema_update`."""
    target = copy.deepcopy(online)
    for p in target.parameters():
        p.requires_grad_(False)
    return target


@torch.no_grad()
def ema_update(target: nn.Module, online: nn.Module, beta: float) -> None:
    """theta_bar <- beta * theta_bar + (1 - beta) * theta (parameters); buffers are copied."""
    for pt, po in zip(target.parameters(), online.parameters()):
        pt.mul_(beta).add_(po.detach(), alpha=1.0 - beta)
    for bt, bo in zip(target.buffers(), online.buffers()):
        bt.copy_(bo)
