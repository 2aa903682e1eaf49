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
    proprio_share: float | None = None  # with proprio_dims k > 0: the share of the squared distance that the k
                                # proprioception dims carry (0.5: as much as the whole embedding); None: each z-scored
                                # dim counts once, so k = 2 dims weigh little beside a 512-dim embedding

    # steps >= 0: kNN does not train, so 0 steps is fine
    RUNTIME = PolicyConfig.RUNTIME + ("k", "temperature")
    RULES = {"k": ">= 1", "temperature": "> 0", "proprio_share": "(0, 1)", "steps": ">= 0"}


PRESETS = {
    "pusht-paper": dict(k=5, pred_horizon=8, action_horizon=8),
    # Push-T state: 1-NN (averaging 5 neighbours hurt: they disagree about which side to push from), executing
    # 12-action chunks. On 140 scripted-expert demos, 50 episodes: chunk 8 -> 0.41, 12 -> 0.65, 16 -> 0.56 mean final
    # coverage (20 episodes: 20 -> 0.63, 24 -> 0.50, 32 -> 0.53); two stacked states instead of one did not help.
    "pusht-state": dict(k=1, pred_horizon=12, action_horizon=12),
    # the default for Push-T (issue 11's CPU budget): the same row. On 100 expert demos at 64 px, ground-truth state:
    # 0.47 mean final coverage (20 episodes, eval seed 0), 0.58 / 46% success (50 episodes, eval seed 1); chunks
    # of 8: 0.60, of 16: 0.58 (50 episodes, eval seed 1)
    "pusht": dict(k=1, pred_horizon=12, action_horizon=12),
    # toy_fixed, 100 expert demos: state k=5 chunk 4 -> 0.94 success (50 episodes; chunk 8 -> 0.84; k=1 chunk 4: 0.94);
    # random-init ResNet18 pixels k=5 chunk 4 -> 0.60 (20 episodes; k=1 -> 0.50). toy_fixed_arm: state 0.72 (50), pixels
    # 0.25 (20). The MLP preset does better on both.
    "toy_fixed": dict(k=5, pred_horizon=4, action_horizon=4),
}
PRESETS["toy_fixed_arm"] = PRESETS["toy_fixed"]
