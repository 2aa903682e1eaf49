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
With temporal ensembling (a config's ``temporal_ensemble``, BAKU) step 3 queries the head at every step and returns
the weighted mean of what the overlapping chunks propose for this step (:meth:`ActionQueue.ensembled`). A
task-conditioned policy (BAKU) is told its task with ``set_task(index | name | instruction)`` or ``act(obs, task=...)``.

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
        if px.ndim not in (2, 3, 4):
            raise DynamoError(f"policy: images: expected (H, W), (H, W, 3) or (V, H, W, 3), got shape {px.shape}")
        px = [px] if px.ndim in (2, 3) else list(px)          # (H, W): one grey image
    bad = next((v.shape for v in px if v.ndim not in (2, 3)), None)
    if bad is not None:
        raise DynamoError(f"policy: images: a camera view must be (H, W) or (H, W, 3), got shape {bad}")
    if len(px) != n_views:
        raise DynamoError(f"policy: got {len(px)} camera view(s), trained on {n_views}")
    out = []
    for v in px:
        if v.dtype != np.uint8 or v.ndim != 3 or v.shape[-1] != 3:
            v = to_uint8_rgb(v[None], "policy: camera image")[0]
        out.append(resize_frame(np.ascontiguousarray(v), tuple(image_size) if image_size else None))
    return np.stack(out)


def _is_int(v, low: int = 0) -> bool:
    return isinstance(v, int) and not isinstance(v, bool) and v >= low


def _str_list(v) -> bool:
    return isinstance(v, list) and all(isinstance(x, str) for x in v)


# what a runner reads from policy.json (or an exported file's FILE.json): key -> (check, what it must be)
META_FIELDS = {
    "proprio_dims": (lambda v: _is_int(v), "an integer >= 0"),
    "n_views": (lambda v: _is_int(v, 1), "an integer >= 1"),
    "image_size": (lambda v: isinstance(v, list) and len(v) == 2 and all(_is_int(x, 1) for x in v), "[H, W]"),
    "cameras": (_str_list, "a list of camera names"),
    "task_names": (_str_list, "a list of names"),
    "task_instructions": (_str_list, "a list of instructions"),
    "obs_horizon": (lambda v: _is_int(v, 1), "an integer >= 1"),
    "action_horizon": (lambda v: _is_int(v, 1), "an integer >= 1"),
    "obs_dim": (lambda v: _is_int(v), "an integer >= 0"),
    "inputs": (lambda v: _str_list(v) and bool(v) and set(v) <= {"images", "state", "task"},
               "a list of images / state / task"),
}


def check_meta(meta, where, required=()) -> dict:
    """The metadata of a policy (policy.json) or an exported file (FILE.json), checked once for every runner: a
    JSON object whose fields a runner reads have the right types (absent or null optional ones are fine, those in
    ``required`` must be there); anything else is a DynamoError naming the file and the field."""
    if not isinstance(meta, dict):
        raise DynamoError(f"{where}: corrupt policy metadata, a JSON {type(meta).__name__} instead of an object")
    for key in required:
        if meta.get(key) is None:
            raise DynamoError(f"{where}: corrupt policy metadata, no {key}")
    for key, (ok, what) in META_FIELDS.items():
        v = meta.get(key)
        if v is not None and not ok(v):
            raise DynamoError(f"{where}: corrupt policy metadata, {key} must be {what}, got {v!r}"[:300])
    return meta


def check_state(state, dims: int | None = None, at_least: int = 0, where: str = "policy") -> np.ndarray:
    """The ``state`` argument of ``act``, checked once for every runner: numbers, one vector, finite, of ``dims``
    entries (a policy on the state itself) or at least ``at_least`` (the proprioception it uses); returns (ds,)
    float32. Anything else is a DynamoError naming the argument."""
    try:
        s = np.asarray(state, dtype=np.float32)
    except (TypeError, ValueError):
        raise DynamoError(f"{where}: state must be a vector of numbers, got {type(state).__name__}") from None
    if s.ndim > 1 and s.shape[0] != 1:
        raise DynamoError(f"{where}: state must be one vector (ds,), got shape {s.shape}")
    s = s.reshape(-1)
    if dims is not None and s.size != dims:
        raise DynamoError(f"{where}: state has {s.size} dims, the policy was trained on {dims}")
    if s.size < at_least:
        raise DynamoError(f"{where}: state has {s.size} dims, the policy uses the first {at_least}")
    bad = np.flatnonzero(~np.isfinite(s))
    if bad.size:
        raise DynamoError(f"{where}: state holds NaN or inf (dim {int(bad[0])}); no action is made from it")
    return s


class ActionQueue:
    """The observation history and the action queue of one episode (module doc, steps 2-3).

    ``obs_horizon`` and ``action_horizon`` are plain attributes a caller may change (eval-offline re-plans every step
    with ``action_horizon = 1``); ``reset()`` starts a new episode."""

    obs_horizon: int = 1
    action_horizon: int = 1
    ensemble_k: float | None = None    # temporal ensembling (see ensembled): None executes action_horizon per chunk

    def reset(self) -> None:
        self._hist: deque = deque(maxlen=self.obs_horizon)
        self._queue: deque = deque()
        self._chunks: deque = deque()  # temporal ensembling: the chunks predicted at the last p steps, oldest first
        self.steps = 0                 # actions returned in this episode

    def next_action(self, obs, predict: Callable[[list], np.ndarray]) -> np.ndarray:
        """Append ``obs`` to the history; when the queue is empty, queue the first ``action_horizon`` actions of
        ``predict(history)`` (a (p, da) chunk from the list of the last ``obs_horizon`` observations). Returns the
        front of the queue as (da,) float32."""
        if not self._hist:
            self._hist.extend([obs] * self.obs_horizon)
        else:
            self._hist.append(obs)
        if self.ensemble_k is not None:
            action = self.ensembled(predict(list(self._hist)))
        else:
            if not self._queue:
                self._queue.extend(predict(list(self._hist))[: self.action_horizon])
            action = np.asarray(self._queue.popleft(), dtype=np.float32)
        self.steps += 1
        return action

    def ensembled(self, chunk: np.ndarray) -> np.ndarray:
        """Temporal ensembling (ACT, Zhao et al. 2023; BAKU): the chunk (p, da) predicted now joins those of the
        last p - 1 steps; the chunk predicted j steps ago proposes its action j for this step, and the n proposals,
        oldest first (i = 0 .. n-1), are averaged with weights w_i = exp(-ensemble_k i) / sum_i exp(-ensemble_k i).
        Returns (da,) float32."""
        chunk = np.asarray(chunk, np.float64)
        self._chunks.append(chunk)
        while len(self._chunks) > len(chunk):
            self._chunks.popleft()
        n = len(self._chunks)
        proposals = np.stack([c[n - 1 - i] for i, c in enumerate(self._chunks)])   # (n, da), oldest first
        w = np.exp(-float(self.ensemble_k) * np.arange(n))
        return ((w / w.sum())[:, None] * proposals).sum(0).astype(np.float32)


class DeployedPolicy(ActionQueue):
    """A trained policy folder ready for a control loop: ``act(obs)`` -> one action (see the module doc)."""

    def __init__(self, model, meta: dict, encoder=None, device: str = "cpu"):
        self.model = model.to(device).eval()
        self.meta = meta
        self.encoder = encoder.to(memory_format=torch.channels_last) if encoder is not None else None
        self.device = device
        c = model.config
        self.obs_horizon, self.action_horizon = c.obs_horizon, c.action_horizon
        self.ensemble_k = float(c.ensemble_k) if getattr(c, "temporal_ensemble", False) else None
        self.task_names = [str(t) for t in meta.get("task_names") or []]   # task-conditioned policies (baku)
        self.task_instructions = [str(t) for t in meta.get("task_instructions") or self.task_names]
        self.task = None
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
        if used:
            full = int(self.model.config.obs_dim) - self.proprio_dims if emb is None else None
            state = check_state(state, dims=full if full and full > 0 else None, at_least=self.proprio_dims)
        s = torch.from_numpy(np.ascontiguousarray(state, np.float32).reshape(-1)) if used else None
        return feature_row(emb, s, self.proprio_dims).numpy().copy()          # a copy: never the caller's state

    def set_goal(self, goal_obs: dict | None) -> None:
        """Goal-conditioned policies: the observation of the goal (e.g. a demo's last frame)."""
        self.goal = None if goal_obs is None else torch.as_tensor(self.featurize(goal_obs))[None]

    def set_task(self, task) -> None:
        """Task-conditioned policies: the task to do, as its index, name or instruction (policy.json's task_names /
        task_instructions; :func:`dynamo.policies.tasks.resolve_task`); an unknown one is a DynamoError."""
        from dynamo.policies.tasks import resolve_task

        self.task = None if task is None else resolve_task(task, self.task_names, self.task_instructions)

    @torch.no_grad()
    def act(self, obs, state=None, task=None) -> np.ndarray:
        if task is not None:
            self.set_task(task)
        return self.next_action(torch.as_tensor(self.featurize(obs, state)), self._predict)

    def _predict(self, hist: list[torch.Tensor]) -> np.ndarray:
        x = torch.stack(hist)[None].to(self.device)                            # (1, h, D)
        self.model.episode_step = self.steps                                   # the actions taken before this one
        goal = self.goal.to(self.device) if self.goal is not None else None
        if self.model.task_conditioned:
            if self.task is None:
                raise DynamoError(f"policy {self.name} is task-conditioned: give it a task first, set_task(index, name "
                                  f"or instruction) or act(obs, task=...); tasks: {self.task_names}")
            task = torch.tensor([self.task], device=self.device)
            return self.model.act_chunk(x, goal, task)[0].cpu().numpy()      # (p, da)
        return self.model.act_chunk(x, goal)[0].cpu().numpy()                 # (p, da)


def load_policy(path, device: str = "cpu", overrides: dict | None = None) -> DeployedPolicy:
    """The policy folder ``path`` ready to act; ``overrides``: run-time settings to change (see
    :func:`dynamo.policies.pretrained.load_model`), e.g. ``{"temperature": 0}`` for VQ-BeT's argmax codes."""
    path = Path(path)
    model, meta = load_model(path, overrides)
    check_meta(meta, path / "policy.json")
    spec = meta.get("encoder", STATE)
    encoder = None
    if spec != STATE:
        from dynamo.encoders import load_encoder

        encoder = load_encoder(spec, device=device)
        want = meta.get("weights_hash")
        if want and encoder.weights_hash != want:
            raise DynamoError(f"{path}: trained on encoder {spec} with weights {want}, but it now has {encoder.weights_hash}")
    return DeployedPolicy(model, meta, encoder, device)
