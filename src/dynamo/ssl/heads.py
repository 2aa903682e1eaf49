"""Pieces shared by the baseline objectives: projector/predictor MLPs and per-method options.

Method-specific hyperparameters (projector width, temperature, mask ratio, ...) live in a small dataclass in
each method's module; ``cfg.method_kwargs`` (a dict, when PretrainConfig has that field) overrides its fields.
"""

from __future__ import annotations

import torch.nn as nn


def method_options(cfg, options_cls, **defaults):
    """options_cls(**defaults) updated with cfg.method_kwargs, which the one settings validator checks (names and
    types: dynamo.settings)."""
    from dynamo.settings import check_dataclass

    given = check_dataclass(options_cls, dict(getattr(cfg, "method_kwargs", None) or {}), f"{cfg.method} method_kwargs setting")
    return options_cls(**{**defaults, **given})


def projection_mlp(in_dim: int, hidden: int, out_dim: int, layers: int = 2, last_bn: bool = False, bias: bool = True) -> nn.Sequential:
    """Linear-BN-ReLU x (layers-1), then Linear [+ BN without affine] (BYOL's and MoCo-v3's heads)."""
    mods, d = [], in_dim
    for _ in range(layers - 1):
        mods += [nn.Linear(d, hidden, bias=bias), nn.BatchNorm1d(hidden), nn.ReLU(inplace=True)]
        d = hidden
    mods.append(nn.Linear(d, out_dim, bias=bias))
    if last_bn:
        mods.append(nn.BatchNorm1d(out_dim, affine=False))
    return nn.Sequential(*mods)
