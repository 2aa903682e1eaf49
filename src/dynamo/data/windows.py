"""Windows of consecutive frames from one episode, episode-level train/val splits, deterministic batches.

A window of length W starting at global step i covers steps [i, i+W) of one episode; every start with
i + W <= episode end is valid, so the last window of each episode is included.
Batches are a pure function of (seed, step): epoch e = step // steps_per_epoch draws a permutation of all
samples from ``default_rng([seed, e])``. A resumed run therefore sees exactly the batches it would have seen.

Segments (frame reuse): with ``segment`` L > W a sample is L consecutive frames of one episode, and its
L - W + 1 windows are all trained on while each frame is encoded once. Each episode's windows are tiled by
segments starting every L - W + 1 steps, so an epoch is still every window exactly once; the last segment of an
episode may reach past its end (its frames there repeat the episode's last frame) and the windows that do are
marked invalid (``valid``). L = W is exactly one window per sample.

Device frames: when the store's frames fit in ``device_frames`` bytes on ``device`` (by default, on CUDA, 40% of
the free GPU memory), they are copied there once as a uint8 tensor and every batch is gathered there by torch
indexing, so the loader costs the GPU a few gather kernels and never a host copy of pixels. Elsewhere (the CPU by
default) batches are gathered by numpy from RAM or read lazily from the store. Both paths give identical batches.

Policy windows (:class:`PolicyWindows`) are the same idea for policy training on per-step features: a window of
h features and the action chunks that follow them, inside one episode, gathered from in-memory tensors.
"""

from __future__ import annotations

import numpy as np
import torch

from dynamo.errors import DynamoError
from dynamo.data.store import EpisodeStore


def split_episodes(n_episodes: int, val_fraction: float, seed: int) -> tuple[np.ndarray, np.ndarray]:
    """Episode ids (train, val); at least one of each when there are >= 2 episodes and val_fraction > 0."""
    rng = np.random.default_rng([seed, 7919])
    perm = rng.permutation(n_episodes)
    n_val = int(round(n_episodes * val_fraction))
    if val_fraction > 0 and n_episodes >= 2:
        n_val = min(max(n_val, 1), n_episodes - 1)
    return np.sort(perm[n_val:]), np.sort(perm[:n_val])


def window_starts(store: EpisodeStore, episodes: np.ndarray, window: int) -> np.ndarray:
    """Global start indices of every window of length ``window`` inside the given episodes."""
    starts, ends = store.episode_starts, store.episode_ends
    short = [int(e) for e in episodes if ends[e] - starts[e] < window]
    if short:
        lens = [int(ends[e] - starts[e]) for e in short[:3]]
        raise DynamoError(
            f"{store.path}: episodes {short[:3]} have {lens} frames, fewer than obs_context={window}; "
            "lower obs_context or drop short episodes"
        )
    return np.concatenate([np.arange(starts[e], ends[e] - window + 1) for e in episodes]).astype(np.int64)


def device_frames_budget(device: torch.device) -> float:
    """Bytes of frames WindowBatches may hold on ``device`` by default: 40% of the free memory on CUDA, 0 elsewhere
    (on the CPU the numpy path is used)."""
    if device.type != "cuda":
        return 0.0
    free, _total = torch.cuda.mem_get_info(device)
    return 0.4 * free


def frames_to_device(store: EpisodeStore, device: torch.device, chunk: int = 4096) -> torch.Tensor:
    """Every frame of the store as one (N, V, H, W, 3) uint8 tensor on ``device``, copied in chunks of frames (host
    memory stays at one chunk)."""
    H, W = store.image_shape
    out = torch.empty((store.n_steps, store.n_views, H, W, 3), dtype=torch.uint8, device=device)
    for a in range(0, store.n_steps, chunk):
        b = min(a + chunk, store.n_steps)
        out[a:b].copy_(torch.from_numpy(store.frames(a, b)))
    return out


class WindowBatches:
    """Deterministic batches: ``batch(step) -> (S,) sample ids``; ``load(ids) -> dict`` of frames and arrays.

    A sample is a segment of ``segment`` (default: ``window``) consecutive frames holding
    ``segment - window + 1`` windows; a step takes ``batch_size`` windows' worth of segments
    (``segments_per_step``, at least one per DDP process).
    Frames are read lazily from the store, or held in RAM once when they fit in ``cache_bytes``
    (the training split of a small dataset: a speed-up only, results are identical), or held on ``device`` as a
    torch tensor when they fit in ``device_frames`` bytes (None: :func:`device_frames_budget`); then ``load``
    returns tensors on that device.
    ``rank``/``world`` give each DDP process its own slice of the same global batch.
    """

    def __init__(self, store: EpisodeStore, episodes: np.ndarray, window: int, batch_size: int, seed: int,
                 rank: int = 0, world: int = 1, cache_bytes: float = 4e9, keys=("action", "state"),
                 segment: int | None = None, device: str | torch.device | None = None,
                 device_frames: float | None = None):
        self.store, self.window, self.seed = store, window, seed
        self.segment = int(segment or window)
        if self.segment < window:
            raise DynamoError(f"segment_len {self.segment} is shorter than the window ({window} frames)")
        self.rank, self.world = rank, world
        starts = window_starts(store, episodes, window)                   # every window, for counting
        self.n_windows = len(starts)
        per = self.segment - window + 1                                    # windows per segment
        seg, last = [], []
        for e in episodes:
            a, b = int(store.episode_starts[e]), int(store.episode_ends[e])
            for st in range(a, b - window + 1, per):
                seg.append(st)
                last.append(b - 1)
        self.starts = np.asarray(seg, dtype=np.int64)                      # segment starts
        self.last = np.asarray(last, dtype=np.int64)                       # their episode's last frame
        n = max(1, int(round(batch_size / per))) if per > 1 else int(batch_size)
        self.batch_size = -(-n // world) * world if per > 1 else n         # segments per step
        if len(self.starts) < self.batch_size:
            raise DynamoError(f"{store.path}: only {len(self.starts)} samples of {self.segment} frames, "
                              f"a step needs {self.batch_size}")
        if self.batch_size % world:
            raise DynamoError(f"batch size {self.batch_size} is not divisible by {world} processes")
        self.steps_per_epoch = len(self.starts) // self.batch_size
        self.keys = [k for k in keys if k in store.data]
        self.arrays = {k: store.array(k) for k in self.keys}                 # (N, k) float32
        H, W = store.image_shape
        nbytes = store.n_steps * store.n_views * H * W * 3
        self.device = torch.device(device) if device is not None else None
        budget = 0.0 if self.device is None else (
            device_frames_budget(self.device) if device_frames is None else float(device_frames))
        self.on_device = nbytes <= budget                                    # torch gather on self.device
        if self.on_device:
            self.frames = frames_to_device(store, self.device)               # (N, V, H, W, 3) uint8 tensor
            self.arrays = {k: torch.from_numpy(v).to(self.device) for k, v in self.arrays.items()}
        else:
            self.frames = store.frames(0, store.n_steps) if nbytes <= cache_bytes else None  # (N, V, H, W, 3) numpy
        self._perm = (None, None)                                            # (epoch, its permutation)

    @property
    def segments_per_step(self) -> int:
        return self.batch_size

    def batch(self, step: int) -> np.ndarray:
        epoch, i = divmod(step, self.steps_per_epoch)
        if self._perm[0] != epoch:
            self._perm = (epoch, np.random.default_rng([self.seed, epoch]).permutation(len(self.starts)))
        perm = self._perm[1]
        idx = perm[i * self.batch_size:(i + 1) * self.batch_size]
        per = self.batch_size // self.world
        return idx[self.rank * per:(self.rank + 1) * per]

    def load(self, ids: np.ndarray) -> dict:
        """{"frames": (S, L, V, 3, H, W) uint8 torch tensor (NHWC strides), "action"/"state": (S, L, k) float32,
        and, when some window runs past its episode, "valid": (S, L - W + 1) bool and "window_index": (N,) int64,
        the flat indices of the valid windows}; on ``self.device`` when the
        frames are held there, else on the CPU."""
        starts, last = self.starts[ids], self.last[ids]
        steps = np.minimum(starts[:, None] + np.arange(self.segment)[None, :], last[:, None])   # (S, L)
        if self.on_device:                                                  # gathered on the device
            idx = self._to_device(torch.from_numpy(steps))
            out = {"frames": self.frames[idx].permute(0, 1, 2, 5, 3, 4)}
            out.update({k: self.arrays[k][idx] for k in self.keys})
        else:
            if self.frames is not None:
                fr = self.frames[steps]                                     # (S, L, V, H, W, 3)
            else:
                fr = self.store.frames_at(steps.reshape(-1)).reshape(*steps.shape, *self.store.frames(0, 1).shape[1:])
            out = {"frames": torch.from_numpy(np.ascontiguousarray(fr)).permute(0, 1, 2, 5, 3, 4)}
            out.update({k: torch.from_numpy(self.arrays[k][steps]) for k in self.keys})
        if self.segment > self.window:
            # window j of a segment covers frames start+j .. start+j+W-1; valid when that end is in the episode
            valid = starts[:, None] + np.arange(self.segment - self.window + 1)[None, :] + self.window - 1 <= last[:, None]
            # and their flat indices, so the objective gathers them without a device-to-host sync (a boolean mask
            # needs one on CUDA)
            for k, v in (("valid", valid), ("window_index", np.flatnonzero(valid.reshape(-1)))):
                out[k] = self._to_device(torch.from_numpy(v)) if self.on_device else torch.from_numpy(v)
        return out

    def _to_device(self, t: torch.Tensor) -> torch.Tensor:
        """A small host tensor (indices, mask) to self.device; on CUDA through pinned memory, without a host sync."""
        if self.device.type == "cuda":
            return t.pin_memory().to(self.device, non_blocking=True)
        return t.to(self.device)


class PolicyWindows:
    """A policy's training windows over per-step features (N, D) and actions (N, da), one per step.

    The window ending at step t: ``obs`` the features of steps t-h+1..t (h = ``obs_horizon``), ``action`` for each
    of those steps the chunk of the next p = ``pred_horizon`` actions, ``goal`` the feature of the episode's last
    step. Windows never cross an episode boundary: indices before the episode's first step repeat its first step,
    and indices past its last step repeat its last action (Diffusion Policy's padding). Everything is held in memory
    as torch tensors, so ``batch(idx)`` is three gathers. With ``episode_tasks`` ((E,) task index per episode) each
    window also carries ``task``, its episode's task.
    """

    def __init__(self, feats: np.ndarray, actions: np.ndarray, episode_ends: np.ndarray, obs_horizon: int,
                 pred_horizon: int, episode_tasks: np.ndarray | None = None):
        feats = np.asarray(feats, dtype=np.float32)
        actions = np.asarray(actions, dtype=np.float32)
        ends = np.asarray(episode_ends, dtype=np.int64)
        n = int(ends[-1]) if len(ends) else 0
        if n == 0 or len(feats) < n or len(actions) < n:
            raise DynamoError(f"policy data: need features and actions for {n} steps, got {len(feats)} and {len(actions)}")
        for what, arr in (("actions", actions[:n]), ("features", feats[:n])):
            bad = ~np.isfinite(arr).all(axis=1)
            if bad.any():
                raise DynamoError(f"policy data: the {what} of {int(bad.sum())} step(s) hold NaN or inf (the first at step "
                                  f"{int(np.argmax(bad))}); a policy trained on them would predict NaN")
        self.feats = torch.from_numpy(feats[:n].copy())          # (N, D)
        self.actions = torch.from_numpy(actions[:n].copy())      # (N, da)
        self.episode_ends = ends
        starts = np.concatenate([[0], ends[:-1]])
        ep = np.repeat(np.arange(len(ends)), ends - starts)      # (N,) episode of each step
        lo, hi = starts[ep], ends[ep] - 1                         # first / last step of that episode
        t = np.arange(n)
        h, p = obs_horizon, pred_horizon
        s = np.clip(t[:, None] + np.arange(-h + 1, 1)[None], lo[:, None], None)             # (N, h) obs steps
        a = np.minimum(s[:, :, None] + np.arange(p)[None, None], hi[:, None, None])          # (N, h, p) action steps
        self.obs_idx = torch.from_numpy(s)
        self.act_idx = torch.from_numpy(a)
        self.goal_idx = torch.from_numpy(hi)
        self.step_idx = torch.from_numpy(t)
        self.tasks = None                                        # (N,) int64 task of each step's episode
        if episode_tasks is not None:
            et = np.asarray(episode_tasks, dtype=np.int64)
            if et.shape != (len(ends),):
                raise DynamoError(f"policy data: {et.shape} episode tasks for {len(ends)} episodes")
            self.tasks = torch.from_numpy(et[ep])

    def __len__(self) -> int:
        return len(self.obs_idx)

    def batch(self, idx: torch.Tensor) -> dict[str, torch.Tensor]:
        out = {
            "obs": self.feats[self.obs_idx[idx]],          # (B, h, D)
            "action": self.actions[self.act_idx[idx]],     # (B, h, p, da)
            "goal": self.feats[self.goal_idx[idx]],        # (B, D)
        }
        if self.tasks is not None:
            out["task"] = self.tasks[idx]                  # (B,) int64
        return out
