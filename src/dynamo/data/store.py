"""EpisodeStore: demonstrations on disk, in Diffusion Policy's ReplayBuffer layout (zarr format 2).

Layout of a store folder (a zarr v2 group)::

    data/img          (N, H, W, 3) uint8     view 0 (the only view of a single-camera store)
    data/img_<name>   (N, H, W, 3) uint8     further views, e.g. data/img_1 or data/img_wrist
    data/state        (N, ds) float32        optional ground-truth state
    data/action       (N, da) float32        optional actions
    meta/episode_ends (E,) int64             cumulative: episode e is steps [ends[e-1], ends[e])

Several views: the root attribute ``views`` lists the image keys in order (``["img", "img_1"]``). A store
without that attribute (such as Diffusion Policy's own Push-T zarr) is read as one view, ``data/img``, or as
the views found among ``data/*`` arrays of shape (N, H, W, 3) uint8, in sorted order.

Writing is atomic: an EpisodeWriter fills ``<out>.partial`` and renames it to ``<out>`` on ``commit()``.
``episode_ends`` is rewritten after every episode, so a killed writer can be reopened with
``EpisodeWriter(out, resume=True)`` and continues after the last whole episode.
Reading is lazy: frames come from zarr chunks on demand, so memory does not grow with the dataset.
"""

from __future__ import annotations

import json
import os
import shutil
from pathlib import Path

import numpy as np

from dynamo import DynamoError

IMAGE_CHUNK = 32  # frames per zarr chunk for image arrays


def _zarr():
    import zarr

    return zarr


def _compressor():
    from numcodecs import Blosc

    return Blosc(cname="lz4", clevel=3, shuffle=Blosc.NOSHUFFLE)


class EpisodeStore:
    """Read-only, lazy view of a store folder."""

    def __init__(self, path: str | os.PathLike):
        self.path = Path(path)
        if not self.path.exists():
            raise DynamoError(f"{self.path}: no such dataset (expected a zarr folder with data/ and meta/episode_ends)")
        zarr = _zarr()
        try:
            self.root = zarr.open_group(str(self.path), mode="r")
            self.data = self.root["data"]
            ends = np.asarray(self.root["meta"]["episode_ends"][:], dtype=np.int64)
        except DynamoError:
            raise
        except Exception as e:  # zarr raises several types for missing/corrupt groups
            raise DynamoError(f"{self.path}: not a readable episode store ({type(e).__name__}: {e})") from None
        self.episode_ends = ends
        self.views = self._find_views()
        if not self.views:
            raise DynamoError(f"{self.path}: no image array in data/ (expected data/img of shape (N, H, W, 3) uint8)")
        n = self.n_steps
        for k in self.views:
            arr = self.data[k]
            if arr.ndim != 4 or arr.shape[-1] != 3 or arr.shape[0] < n:
                raise DynamoError(f"{self.path}: data/{k} has shape {arr.shape}, expected ({n}, H, W, 3)")
        if len(ends) and (np.any(np.diff(ends) <= 0) or ends[0] <= 0):
            raise DynamoError(f"{self.path}: meta/episode_ends is not strictly increasing")
        for k in ("state", "action"):
            if k in self.data and self.data[k].shape[0] < n:
                raise DynamoError(f"{self.path}: data/{k} has {self.data[k].shape[0]} rows, episode_ends needs {n}")

    def _find_views(self) -> list[str]:
        views = self.root.attrs.get("views")
        if views:
            missing = [v for v in views if v not in self.data]
            if missing:
                raise DynamoError(f"{self.path}: views {missing} listed in attrs but missing from data/")
            return list(views)
        if "img" in self.data:
            return ["img"]
        return sorted(
            k for k in self.data.array_keys() if self.data[k].ndim == 4 and self.data[k].shape[-1] == 3 and self.data[k].dtype == np.uint8
        )

    # ---- sizes ---------------------------------------------------------------------------------
    @property
    def n_episodes(self) -> int:
        return len(self.episode_ends)

    @property
    def n_steps(self) -> int:
        return int(self.episode_ends[-1]) if len(self.episode_ends) else 0

    @property
    def episode_starts(self) -> np.ndarray:
        return np.concatenate([[0], self.episode_ends[:-1]]).astype(np.int64)

    @property
    def episode_lengths(self) -> np.ndarray:
        return np.diff(np.concatenate([[0], self.episode_ends])).astype(np.int64)

    @property
    def n_views(self) -> int:
        return len(self.views)

    @property
    def image_shape(self) -> tuple[int, int]:
        return tuple(self.data[self.views[0]].shape[1:3])

    @property
    def has_state(self) -> bool:
        return "state" in self.data

    @property
    def has_action(self) -> bool:
        return "action" in self.data

    @property
    def attrs(self) -> dict:
        return dict(self.root.attrs)

    # ---- reading ------------------------------------------------------------------------------
    def frames(self, start: int, stop: int) -> np.ndarray:
        """Frames of global steps [start, stop) as (T, V, H, W, 3) uint8."""
        return np.stack([np.asarray(self.data[k][start:stop]) for k in self.views], axis=1)

    def frames_at(self, idx: np.ndarray) -> np.ndarray:
        """Frames at arbitrary global step indices, (len(idx), V, H, W, 3) uint8."""
        idx = np.asarray(idx, dtype=np.int64)
        return np.stack([self.data[k].get_orthogonal_selection((idx,)) for k in self.views], axis=1)

    def array(self, key: str) -> np.ndarray:
        """The whole of data/<key> (state or action: small) as float32, trimmed to n_steps."""
        if key not in self.data:
            raise DynamoError(f"{self.path}: no data/{key} in this dataset")
        return np.asarray(self.data[key][: self.n_steps], dtype=np.float32)

    def episode(self, e: int) -> dict:
        s, t = int(self.episode_starts[e]), int(self.episode_ends[e])
        out = {"frames": self.frames(s, t)}
        for k in ("state", "action"):
            if k in self.data:
                out[k] = np.asarray(self.data[k][s:t], dtype=np.float32)
        return out

    def __repr__(self) -> str:
        return (
            f"EpisodeStore({str(self.path)!r}, episodes={self.n_episodes}, steps={self.n_steps}, "
            f"views={self.views}, image={self.image_shape}, state={self.has_state}, action={self.has_action})"
        )


def open_store(path) -> EpisodeStore:
    return EpisodeStore(path)


class EpisodeWriter:
    """Append episodes into ``<out>.partial``; ``commit()`` renames it to ``<out>`` (atomic).

    ``resume=True`` reopens an existing ``<out>.partial`` and continues after its last whole episode.
    ``attrs`` are stored on the root group (env name, seed, image size...): a resumed writer checks that
    they match, so a resumed collection cannot silently mix two datasets.
    """

    def __init__(self, out, view_names: list[str] | None = None, attrs: dict | None = None, resume: bool = False,
                 overwrite: bool = False):
        self.out = Path(out)
        self.tmp = self.out.with_name(self.out.name + ".partial")
        self.attrs = dict(attrs or {})
        if self.out.exists() and not overwrite:
            raise DynamoError(f"{self.out}: already exists (choose another --out, or remove it first)")
        zarr = _zarr()
        self._arrays: dict = {}
        if resume and self.tmp.exists():
            self.root = zarr.open_group(str(self.tmp), mode="r+")
            old = {k: v for k, v in self.root.attrs.items() if k != "views"}
            want = json.loads(json.dumps(self.attrs))
            if old != want:
                raise DynamoError(f"{self.tmp}: holds a partial dataset made with other settings ({old} != {want}); remove it or change --out")
            views = self.root.attrs.get("views")          # absent until the first episode is written
            self.view_names = list(views) if views else (None if view_names is None else list(view_names))
            self.ends = [int(x) for x in self.root["meta"]["episode_ends"][:]]
            n = self.ends[-1] if self.ends else 0
            for k in self.root["data"].array_keys():
                arr = self.root["data"][k]
                arr.resize(n, *arr.shape[1:])  # drop any steps of an episode that was cut off
                self._arrays[k] = arr
        else:
            if self.tmp.exists():
                shutil.rmtree(self.tmp)
            self.root = zarr.open_group(str(self.tmp), mode="w")
            self.root.create_group("data")
            self.root.create_group("meta")
            self.view_names = None if view_names is None else list(view_names)
            self.ends = []
            self.root["meta"].array("episode_ends", np.zeros(0, dtype=np.int64), chunks=(4096,), dtype=np.int64)
            self.root.attrs.update(self.attrs)

    @property
    def n_episodes(self) -> int:
        return len(self.ends)

    def _view_keys(self, n_views: int) -> list[str]:
        if self.view_names is None:
            self.view_names = ["img"] + [f"img_{i}" for i in range(1, n_views)]
        if len(self.view_names) != n_views:
            raise DynamoError(f"{self.out}: episode has {n_views} views, the dataset has {len(self.view_names)}")
        return self.view_names

    def _append(self, key: str, x: np.ndarray, chunk_rows: int, compress: bool):
        if key not in self._arrays:
            self._arrays[key] = self.root["data"].zeros(
                key, shape=(0, *x.shape[1:]), chunks=(chunk_rows, *x.shape[1:]), dtype=x.dtype,
                compressor=_compressor() if compress else None,
            )
        arr = self._arrays[key]
        if arr.shape[1:] != x.shape[1:] or arr.dtype != x.dtype:
            raise DynamoError(f"{self.out}: data/{key} rows are {arr.shape[1:]} {arr.dtype}, got {x.shape[1:]} {x.dtype}")
        arr.append(x)

    def add_episode(self, frames: np.ndarray, state: np.ndarray | None = None, action: np.ndarray | None = None,
                    **extra: np.ndarray):
        """frames (T, V, H, W, 3) uint8 (or (T, H, W, 3) for one view); state (T, ds); action (T, da)."""
        frames = np.asarray(frames)
        if frames.ndim == 4:
            frames = frames[:, None]
        if frames.ndim != 5 or frames.shape[-1] != 3 or frames.dtype != np.uint8:
            raise DynamoError(f"{self.out}: frames must be (T, V, H, W, 3) uint8, got {frames.shape} {frames.dtype}")
        T = frames.shape[0]
        if T == 0:
            raise DynamoError(f"{self.out}: empty episode")
        cols = {"state": state, "action": action, **extra}
        for k, v in cols.items():
            if v is not None and len(v) != T:
                raise DynamoError(f"{self.out}: {k} has {len(v)} steps but the episode has {T} frames")
        keys = self._view_keys(frames.shape[1])
        if self.n_episodes == 0:
            self.root.attrs["views"] = keys
        for v, k in enumerate(keys):
            self._append(k, np.ascontiguousarray(frames[:, v]), IMAGE_CHUNK, compress=True)
        for k, v in cols.items():
            if v is not None:
                v = np.asarray(v, dtype=np.float32)
                self._append(k, v.reshape(T, -1) if v.ndim == 1 else v, 4096, compress=False)
        self.ends.append((self.ends[-1] if self.ends else 0) + T)
        # episode_ends last: it is what marks the episode as whole
        self.root["meta"]["episode_ends"].append(np.array([self.ends[-1]], dtype=np.int64))

    def commit(self) -> EpisodeStore:
        if not self.ends:
            raise DynamoError(f"{self.out}: no episodes written")
        if self.out.exists():
            shutil.rmtree(self.out)
        os.replace(self.tmp, self.out)
        return EpisodeStore(self.out)

    def abort(self):
        if self.tmp.exists():
            shutil.rmtree(self.tmp)


def write_store(out, episodes, attrs: dict | None = None, view_names=None, overwrite=False) -> EpisodeStore:
    """Write an iterable of episode dicts (frames, state?, action?) as one store, atomically."""
    w = EpisodeWriter(out, view_names=view_names, attrs=attrs, overwrite=overwrite)
    try:
        for ep in episodes:
            w.add_episode(**ep)
    except BaseException:
        w.abort()
        raise
    return w.commit()
