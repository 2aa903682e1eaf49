"""kNN with locally weighted regression (VINN).

The "training" stores every training frame's feature x_i (z-scored per dimension with the dataset's statistics, so
no embedding dimension dominates the distance) and the action chunk A_i = a_{i..i+p-1} that followed it (normalised
to [-1, 1]). For a query feature q:

    d_i = || q - x_i ||_2                           Euclidean distance in the z-scored feature space
    N   = the k smallest d_i
    w_i = softmax_{i in N}(-d_i / temperature)
    A   = sum_{i in N} w_i A_i                      the executed chunk (k = 1: the nearest frame's chunk)

With obs_horizon h > 1 the features of the last h frames are concatenated before matching.

Proprioception (``proprio_dims`` k > 0, the last k dims of each frame's feature) can be given a set share s of the
distance (``proprio_share``): its dims are scaled by sqrt(s / (1 - s) * (D - k) / k), so that, with every z-scored
dim of unit variance, the k dims carry s of the expected squared distance and the D - k embedding dims 1 - s.
"""

from __future__ import annotations

import torch

from dynamo.data.windows import PolicyWindows
from dynamo.policies.base import Policy
from dynamo.policies.knn.configuration import KNNConfig


class KNNPolicy(Policy):
    name = "knn"
    config_class = KNNConfig

    def __init__(self, config: KNNConfig):
        super().__init__(config)
        c = config
        self.register_buffer("keys", torch.zeros(0, c.obs_horizon * c.obs_dim))           # (N, h*D)
        self.register_buffer("values", torch.zeros(0, c.pred_horizon, c.action_dim))       # (N, p, da)
        scale = torch.ones(c.obs_dim)                                                       # (D,) per-dim weight
        k, s = c.proprio_dims, c.proprio_share
        if k and s is not None and c.obs_dim > k:
            if not 0.0 < s < 1.0:
                from dynamo.errors import DynamoError

                raise DynamoError(f"knn config: proprio_share must be in (0, 1), got {s}")
            scale[-k:] = ((s / (1 - s)) * (c.obs_dim - k) / k) ** 0.5
        self.register_buffer("scale", scale.repeat(c.obs_horizon), persistent=False)      # (h*D,)

    def prepare(self, windows: PolicyWindows) -> None:
        super().prepare(windows)
        idx = torch.arange(len(windows))
        b = self.normalize_batch(windows.batch(idx), train=False)
        x = b["obs"].flatten(1) * self.scale
        if self.config.goal_conditioned:
            x = torch.cat([b["goal"], x], 1)
        self.keys = x.contiguous()
        self.values = b["action"][:, -1].contiguous()

    def phases(self, total_steps):
        return []  # nothing to optimise

    def load_weights(self, sd: dict) -> None:
        self.keys = torch.zeros_like(sd["keys"])
        self.values = torch.zeros_like(sd["values"])
        self.load_state_dict(sd)

    def predict_chunk(self, obs, goal):
        q = obs.flatten(1) * self.scale                     # (B, h*D)
        if self.config.goal_conditioned:
            q = torch.cat([goal, q], 1)
        d = torch.cdist(q, self.keys)                       # (B, N)
        k = min(self.config.k, len(self.keys))
        dk, ik = d.topk(k, dim=1, largest=False)            # (B, k)
        w = torch.softmax(-dk / self.config.temperature, dim=1)
        return (w[:, :, None, None] * self.values[ik]).sum(1)  # (B, p, da)
