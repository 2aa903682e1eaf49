"""kNN with locally weighted regression (VINN, Pari et al. 2021)."""

from __future__ import annotations

from dataclasses import dataclass

from dynamo.policies.base import PolicyConfig


@dataclass
class KNNConfig(PolicyConfig):
    obs_horizon: int = 1        # VINN matches single frames
    pred_horizon: int = 8       # each training frame carries the action chunk that followed it
    action_horizon: int = 8
    k: int = 5
    temperature: float = 1.0    # weights = softmax(-distance / temperature), distance in z-scored feature space


PRESETS = {
    "pusht": dict(k=5, pred_horizon=8, action_horizon=8),
    # the lead's calibration on Push-T state: 1-NN executing 8-action chunks (averaging 5 neighbours hurt)
    "pusht-state": dict(k=1, pred_horizon=8, action_horizon=8),
}
