"""Windows of consecutive frames from one episode, episode-level train/val splits, deterministic batches.

A window of length W starting at global step i covers steps [i, i+W) of one episode; every start with
i + W <= episode end is valid, so the last window of each episode is included.
Batches are a pure function of (seed, step): epoch e = step // steps_per_epoch draws a permutation of all
windows from ``default_rng([seed, e])``. A resumed run therefore sees exactly the batches it would have seen.
"""

from __future__ import annotations

import numpy as np

from dynamo import DynamoError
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


class WindowBatches:
    """Deterministic batches of windows: ``batch(step) -> (B,) start indices``; ``load(starts) -> dict``.

    Frames are read lazily from the store, or held in RAM once when they fit in ``cache_bytes``
    (the training split of a small dataset: a speed-up only, results are identical).
    ``rank``/``world`` give each DDP process its own slice of the same global batch.
    """

    def __init__(self, store: EpisodeStore, episodes: np.ndarray, window: int, batch_size: int, seed: int,
                 rank: int = 0, world: int = 1, cache_bytes: float = 4e9, keys=("action", "state")):
        self.store, self.window, self.batch_size, self.seed = store, window, batch_size, seed
        self.rank, self.world = rank, world
        self.starts = window_starts(store, episodes, window)
        if len(self.starts) < batch_size:
            raise DynamoError(f"{store.path}: only {len(self.starts)} windows of {window} frames, batch size is {batch_size}")
        if batch_size % world:
            raise DynamoError(f"batch size {batch_size} is not divisible by {world} processes")
        self.steps_per_epoch = len(self.starts) // batch_size
        self.keys = [k for k in keys if k in store.data]
        self.arrays = {k: store.array(k) for k in self.keys}
        H, W = store.image_shape
        nbytes = store.n_steps * store.n_views * H * W * 3
        self.frames = store.frames(0, store.n_steps) if nbytes <= cache_bytes else None

    def batch(self, step: int) -> np.ndarray:
        epoch, i = divmod(step, self.steps_per_epoch)
        perm = np.random.default_rng([self.seed, epoch]).permutation(len(self.starts))
        idx = perm[i * self.batch_size:(i + 1) * self.batch_size]
        per = self.batch_size // self.world
        return self.starts[idx[self.rank * per:(self.rank + 1) * per]]

    def load(self, starts: np.ndarray) -> dict:
        """{"frames": (B, W, V, 3, H, W) uint8 torch tensor (NHWC strides), "action"/"state": (B, W, k) float32}."""
        import torch

        steps = starts[:, None] + np.arange(self.window)[None, :]          # (B, W)
        if self.frames is not None:
            fr = self.frames[steps]                                        # (B, W, V, H, W, 3)
        else:
            fr = self.store.frames_at(steps.reshape(-1)).reshape(*steps.shape, *self.store.frames(0, 1).shape[1:])
        out = {"frames": torch.from_numpy(np.ascontiguousarray(fr)).permute(0, 1, 2, 5, 3, 4)}
        for k in self.keys:
            out[k] = torch.from_numpy(self.arrays[k][steps])
        return out
