"""A deployable policy: frozen encoder + policy head + observation history + action queue.

``load_policy(POLICY_DIR)`` returns a :class:`DeployedPolicy`; each ``act(obs)`` call takes one env observation
``{"pixels": (V, H, W, 3) uint8, "state": (ds,) float32}`` and returns one action (da,) float32:

1. the observation becomes a feature: the frozen encoder on each view, concatenated (or the state itself for a
   policy trained with ``--encoder state``), plus the first ``proprio_dims`` state dims when the policy uses them;
2. it is appended to the history of the last ``obs_horizon`` features (the first one is repeated at episode start);
3. when the action queue is empty the head predicts a chunk of ``pred_horizon`` actions from the history and its
   first ``action_horizon`` actions are queued; the call returns the front of the queue.

Pixels of another size than the policy was trained on are resized (bilinear, antialiased) to ``image_size``.
"""

from __future__ import annotations

from collections import deque
from pathlib import Path

import numpy as np
import torch

from dynamo import DynamoError
from dynamo.policies.base import load_model
from dynamo.policies.cache import STATE, encode_frames


class DeployedPolicy:
    def __init__(self, model, meta: dict, encoder=None, device: str = "cpu"):
        self.model = model.to(device).eval()
        self.meta = meta
        self.encoder = encoder
        self.device = device
        c = model.config
        self.obs_horizon, self.action_horizon = c.obs_horizon, c.action_horizon
        self.proprio_dims = int(meta.get("proprio_dims", c.proprio_dims) or 0)
        self.image_size = tuple(meta.get("image_size") or ()) or None
        self.env = meta.get("env")
        self.goal = None
        self.reset()

    @property
    def name(self) -> str:
        return self.model.name

    def reset(self) -> None:
        self._hist: deque = deque(maxlen=self.obs_horizon)
        self._queue: deque = deque()

    def featurize(self, obs: dict) -> np.ndarray:
        """One observation -> its (D,) feature."""
        if self.encoder is None:
            if "state" not in obs:
                raise DynamoError("policy trained on --encoder state: the observation needs a 'state' entry")
            f = np.asarray(obs["state"], np.float32).reshape(-1)
        else:
            px = np.asarray(obs["pixels"])
            if px.ndim == 3:
                px = px[None]
            if self.image_size and tuple(px.shape[1:3]) != self.image_size:
                t = torch.as_tensor(px).permute(0, 3, 1, 2).float()
                t = torch.nn.functional.interpolate(t, size=self.image_size, mode="bilinear", antialias=True,
                                                    align_corners=False)
                px = t.round().clamp(0, 255).to(torch.uint8).permute(0, 2, 3, 1).numpy()
            f = encode_frames(self.encoder, px[None], self.device)[0]
        if self.proprio_dims:
            f = np.concatenate([f, np.asarray(obs["state"], np.float32).reshape(-1)[: self.proprio_dims]])
        return f.astype(np.float32)

    def set_goal(self, goal_obs: dict | None) -> None:
        """Goal-conditioned policies: the observation of the goal (e.g. a demo's last frame)."""
        self.goal = None if goal_obs is None else torch.as_tensor(self.featurize(goal_obs))[None]

    @torch.no_grad()
    def act(self, obs: dict) -> np.ndarray:
        f = torch.as_tensor(self.featurize(obs))
        if not self._hist:
            self._hist.extend([f] * self.obs_horizon)
        else:
            self._hist.append(f)
        if not self._queue:
            hist = torch.stack(list(self._hist))[None].to(self.device)          # (1, h, D)
            goal = self.goal.to(self.device) if self.goal is not None else None
            chunk = self.model.act_chunk(hist, goal)[0].cpu().numpy()          # (p, da)
            self._queue.extend(chunk[: self.action_horizon])
        return np.asarray(self._queue.popleft(), dtype=np.float32)


def load_policy(path, device: str = "cpu") -> DeployedPolicy:
    path = Path(path)
    model, meta = load_model(path)
    spec = meta.get("encoder", STATE)
    encoder = None
    if spec != STATE:
        from dynamo.encoders import load_encoder

        encoder = load_encoder(spec, device=device)
        want = meta.get("weights_hash")
        if want and encoder.weights_hash != want:
            raise DynamoError(f"{path}: trained on encoder {spec} with weights {want}, but it now has {encoder.weights_hash}")
    return DeployedPolicy(model, meta, encoder, device)
