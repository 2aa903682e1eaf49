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
    # Push-T state: 1-NN (averaging 5 neighbours hurt: they disagree about which side to push from), and 16-action
    # chunks: on the scripted expert's demos 16 beat 8, 24 and 32 (0.56 vs 0.41 / 0.50 / 0.53 on 20 episodes)
    "pusht-state": dict(k=1, pred_horizon=16, action_horizon=16),
}
