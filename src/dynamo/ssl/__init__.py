"""Self-supervised objectives, one small module each, all trained by the one trainer (dynamo.train).

Each module listed in :data:`OBJECTIVES` defines ``build(cfg: PretrainConfig, n_views: int, action_dim: int)
-> Objective`` (see dynamo.ssl.base; an objective's ``configure_optimizer(cfg)`` method may replace the
default AdamW: BYOL and MoCo-v3 use LARS), and may define ``DEFAULTS`` (dict of PretrainConfig overrides that the
method's paper prescribes: batch size, lr, epochs...).
"""

from __future__ import annotations

import importlib

from dynamo.errors import DynamoError

OBJECTIVES: dict[str, str] = {
    "dynamo": "dynamo.ssl.dynamo",          # ours: inverse + forward dynamics (Eq. 1)
    "dynamo_gt": "dynamo.ssl.gt_actions",   # Table 6: DynaMo + MLP head predicting actions from z
    "inverse_gt": "dynamo.ssl.gt_actions",  # Table 6: inverse dynamics to ground-truth actions only
    "byol": "dynamo.ssl.byol",
    "byol_t": "dynamo.ssl.byol",
    "moco": "dynamo.ssl.moco",
    "tcn_sv": "dynamo.ssl.tcn",
    "tcn_mv": "dynamo.ssl.tcn",
    "mae": "dynamo.ssl.mae",
    "rpt": "dynamo.ssl.rpt",
}


def objective_module(method: str):
    if method not in OBJECTIVES:
        raise DynamoError(f"unknown method {method!r}; known: {', '.join(OBJECTIVES)}")
    try:
        return importlib.import_module(OBJECTIVES[method])
    except ModuleNotFoundError as e:
        if e.name == OBJECTIVES[method]:
            raise DynamoError(f"method {method!r} is not built yet ({OBJECTIVES[method]})") from None
        raise


def build_objective(cfg, n_views: int = 1, action_dim: int = 0):
    return objective_module(cfg.method).build(cfg, n_views=n_views, action_dim=action_dim)
