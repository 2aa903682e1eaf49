"""A deployable policy: frozen encoder + policy head + observation history + action queue.

``load_policy(POLICY_DIR)`` returns a :class:`DeployedPolicy`; each ``act(obs)`` call takes one observation and
returns one action (da,) float32. ``obs`` is an env observation ``{"pixels": (V, H, W, 3) uint8, "state": (ds,)}``,
or, in a robot loop, the camera images themselves: a (V, H, W, 3) / (H, W, 3) uint8 array, or a dict
``{camera name: (H, W, 3) image}`` put in the training store's camera order (``cameras`` in policy.json), with the
proprioception as ``act(images, state=...)`` when the policy uses it:

1. the observation becomes a feature (``dynamo.data.features.feature_row``, as the embedding cache builds it): the
   frozen encoder on each view, concatenated (or the state itself for a policy trained with ``--encoder state``),
   plus the first ``proprio_dims`` state dims when the policy uses them;
2. it is appended to the history of the last ``obs_horizon`` features (the first one is repeated at episode start);
3. when the action queue is empty the head predicts a chunk of ``pred_horizon`` actions from the history and its
   first ``action_horizon`` actions are queued; the call returns the front of the queue.

Steps 2-3 are :class:`ActionQueue`, which the runner of an exported file (:mod:`dynamo.policies.export`) shares.

Pixels of another size than the policy was trained on are resized to ``image_size`` exactly as the importers resize
(``dynamo.data.images.resize_frame``: PIL bilinear, antialiased), so deployment images match training.
"""

from __future__ import annotations

from collections import deque
from pathlib import Path
from typing import Callable

import numpy as np
import torch

from dynamo.data.features import STATE, embed_frames, feature_row
from dynamo.errors import DynamoError
from dynamo.policies.pretrained import load_model


def camera_views(obs, n_views: int, image_size=None, cameras: list[str] | None = None) -> np.ndarray:
    """Camera images -> (V, H, W, 3) uint8, resized to ``image_size`` (h, w) as the importers resize.

    ``obs``: ``{"pixels": ...}``, a (V, H, W, 3) / (H, W, 3) array or a list of views, or ``{camera: image}``
    (ordered by ``cameras``). Non-uint8 / grey / RGBA images are converted like the importers convert them.
    """
    from dynamo.data.images import resize_frame, to_uint8_rgb

    if isinstance(obs, dict):
        if "pixels" in obs:
            px = obs["pixels"]
        else:
            names = [k for k in obs if k != "state"]
            order = cameras or (names if len(names) == 1 else None)
            if order is None:
                raise DynamoError(f"policy: got cameras {names} but policy.json names no camera order; "
                                  f"pass a (V, H, W, 3) array or {{'pixels': ...}} in training view order")
            missing = [c for c in order if c not in obs]
            if missing:
                raise DynamoError(f"policy: camera(s) {missing} missing from the observation (got {names}; trained on {order})")
            px = [obs[c] for c in order]
    else:
        px = obs
    if isinstance(px, (list, tuple)):
        px = [np.asarray(v) for v in px]
    else:
        px = np.asarray(px)
        px = [px] if px.ndim == 3 else list(px)
    if len(px) != n_views:
        raise DynamoError(f"policy: got {len(px)} camera view(s), trained on {n_views}")
    out = []
    for v in px:
        if v.dtype != np.uint8 or v.ndim != 3 or v.shape[-1] != 3:
            v = to_uint8_rgb(v[None], "policy: camera image")[0]
        out.append(resize_frame(np.ascontiguousarray(v), tuple(image_size) if image_size else None))
    return np.stack(out)


class ActionQueue:
    """The observation history and the action queue of one episode (module doc, steps 2-3).

    ``obs_horizon`` and ``action_horizon`` are plain attributes a caller may change (eval-offline re-plans every step
    with ``action_horizon = 1``); ``reset()`` starts a new episode."""

    obs_horizon: int = 1
    action_horizon: int = 1

    def reset(self) -> None:
        self._hist: deque = deque(maxlen=self.obs_horizon)
        self._queue: deque = deque()

    def next_action(self, obs, predict: Callable[[list], np.ndarray]) -> np.ndarray:
        """Append ``obs`` to the history; when the queue is empty, queue the first ``action_horizon`` actions of
        ``predict(history)`` (a (p, da) chunk from the list of the last ``obs_horizon`` observations). Returns the
        front of the queue as (da,) float32."""
        if not self._hist:
            self._hist.extend([obs] * self.obs_horizon)
        else:
            self._hist.append(obs)
        if not self._queue:
            self._queue.extend(predict(list(self._hist))[: self.action_horizon])
        return np.asarray(self._queue.popleft(), dtype=np.float32)


class DeployedPolicy(ActionQueue):
    """A trained policy folder ready for a control loop: ``act(obs)`` -> one action (see the module doc)."""

    def __init__(self, model, meta: dict, encoder=None, device: str = "cpu"):
        self.model = model.to(device).eval()
        self.meta = meta
        self.encoder = encoder.to(memory_format=torch.channels_last) if encoder is not None else None
        self.device = device
        c = model.config
        self.obs_horizon, self.action_horizon = c.obs_horizon, c.action_horizon
        self.proprio_dims = int(meta.get("proprio_dims", c.proprio_dims) or 0)
        hw = meta.get("image_size") or None
        self.image_hw = tuple(hw) if hw else None                     # (H, W) the encoder was trained on
        self.image_size = int(hw[0]) if hw else None                  # the env's square frame size (px)
        self.n_views = int(meta.get("n_views") or 1)
        self.cameras = list(meta.get("cameras") or []) or None   # names of the views, in order (imported stores)
        self.env = meta.get("env")
        self.goal = None
        self.reset()

    @property
    def name(self) -> str:
        return self.model.name

    def views(self, obs) -> np.ndarray:
        """Camera images in any accepted form (see module doc) -> (V, H, W, 3) uint8 at the training size."""
        return camera_views(obs, self.n_views, self.image_hw, self.cameras)

    def featurize(self, obs, state=None) -> np.ndarray:
        """One observation (see module doc) -> its (D,) feature."""
        if state is None and isinstance(obs, dict):
            state = obs.get("state")
        if self.encoder is None:
            if state is None:
                raise DynamoError("policy trained on --encoder state: the observation needs a 'state' entry")
            emb = None
        else:
            emb = torch.from_numpy(embed_frames(self.encoder, self.views(obs)[None], self.device)[0])
        if self.proprio_dims and state is None:
            raise DynamoError(f"policy uses the first {self.proprio_dims} state dims: pass act(images, state=...)")
        used = state is not None and (emb is None or self.proprio_dims)
        s = torch.from_numpy(np.ascontiguousarray(state, np.float32).reshape(-1)) if used else None
        return feature_row(emb, s, self.proprio_dims).numpy().copy()          # a copy: never the caller's state

    def set_goal(self, goal_obs: dict | None) -> None:
        """Goal-conditioned policies: the observation of the goal (e.g. a demo's last frame)."""
        self.goal = None if goal_obs is None else torch.as_tensor(self.featurize(goal_obs))[None]

    @torch.no_grad()
    def act(self, obs, state=None) -> np.ndarray:
        return self.next_action(torch.as_tensor(self.featurize(obs, state)), self._predict)

    def _predict(self, hist: list[torch.Tensor]) -> np.ndarray:
        x = torch.stack(hist)[None].to(self.device)                            # (1, h, D)
        goal = self.goal.to(self.device) if self.goal is not None else None
        return self.model.act_chunk(x, goal)[0].cpu().numpy()                 # (p, da)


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
