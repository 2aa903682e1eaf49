"""The ``zarr`` importer: Diffusion Policy's ReplayBuffer zarr (the layout of our own EpisodeStore).

Layout (zarr v2 group; a ``.zarr.zip`` file works too)::

    data/<camera>       (N, H, W, 3) uint8   ``img`` (Push-T), ``camera_0``, ``camera_1`` ... (real-world)
    data/action         (N, da)
    data/state          (N, ds)             real-world data: robot_eef_pose, robot_joint, ... instead
    meta/episode_ends   (E,) int64          cumulative

Without ``--out`` the source is only validated: it opens as an ``EpisodeStore`` as it is, with no copy
(``validate``). With ``--out`` it is copied episode by episode into our layout, picking cameras
(``--cameras camera_0,camera_1``), actions (``--action-key``, default ``action``) and state
(``--state-key robot_eef_pose,robot_joint``, concatenated; default ``state`` when present), and
converting float images (Diffusion Policy's Push-T stores ``img`` as float32 in [0, 255]) to uint8.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from dynamo.errors import DynamoError
from dynamo.data.formats._common import Episode, as_rows, concat_rows, looks_like_images, read_frames, split_keys


def _open_group(src: Path):
    if not src.exists():
        raise DynamoError(f"{src}: no such zarr dataset")
    from dynamo.data.store import missing_chunk, open_group

    try:
        root = open_group(src)   # its metadata checked: bad JSON, a codec not installed here
        data, ends_arr = root["data"], root["meta"]["episode_ends"]
        if ends_arr.ndim == 1:
            missing_chunk(ends_arr, ends_arr.shape[0], f"{src}/meta/episode_ends")
        raw = np.asarray(ends_arr[:])
    except DynamoError:
        raise
    except Exception as e:
        raise DynamoError(f"{src}: not a replay-buffer zarr with data/ and meta/episode_ends ({type(e).__name__}: {e})") from None
    if raw.ndim != 1 or not np.issubdtype(raw.dtype, np.number) or not np.all(np.isfinite(raw) & (raw == np.round(raw))):
        raise DynamoError(f"{src}/meta/episode_ends: {raw.dtype} array of shape {raw.shape}, expected (E,) whole "
                          "step counts (the cumulative end of each episode)")
    return root, data, raw.astype(np.int64)


def image_arrays(data) -> list[str]:
    return sorted(k for k in data.array_keys() if looks_like_images(data[k].shape, data[k].dtype))


class ZarrSource:
    format = "zarr"

    def __init__(self, src, cameras=None, action_key=None, state_key=None, image_size=None):
        self.size = image_size
        self.root_path = Path(src)
        self.root, self.data, self.ends = _open_group(self.root_path)
        if len(self.ends) == 0:
            raise DynamoError(f"{src}/meta/episode_ends: no episodes")
        if np.any(np.diff(self.ends) <= 0) or self.ends[0] <= 0:
            raise DynamoError(f"{src}/meta/episode_ends: not strictly increasing")
        found = image_arrays(self.data)
        want = split_keys(cameras)
        if want is None:
            views = self.root.attrs.get("views")
            want = list(views) if views else (["img"] if "img" in found else found)
            if not want:
                raise DynamoError(f"{src}/data: no image array (N, H, W, 3); arrays: {list(self.data.array_keys())}")
        for c in want:
            if c not in self.data:
                raise DynamoError(f"{src}/data: camera {c!r} is not there (image arrays: {found})")
        self.cameras = want
        self.action_keys = self._keys(action_key, "action", "--action-key")
        self.state_keys = self._keys(state_key, "state", "--state-key")
        n = int(self.ends[-1])
        from dynamo.data.store import missing_chunk

        for k in [*self.cameras, *self.action_keys, *self.state_keys]:
            if self.data[k].ndim == 0 or self.data[k].shape[0] < n:
                raise DynamoError(f"{src}/data/{k}: {self.data[k].shape[0] if self.data[k].ndim else 0} rows, "
                                  f"meta/episode_ends needs {n}")
            missing_chunk(self.data[k], n, f"{src}/data/{k}")   # zarr would read it as zeros: black frames
        self.n_episodes = len(self.ends)
        self.attrs = {k: v for k, v in self.root.attrs.items() if k != "views"}

    def _keys(self, given, default, flag):
        keys = split_keys(given)
        if keys is None:
            return [default] if default in self.data else []
        for k in keys:
            if k not in self.data:
                raise DynamoError(f"{self.root_path}/data: no {k!r} array ({flag}; arrays: {list(self.data.array_keys())})")
        return keys

    def __iter__(self):
        starts = np.concatenate([[0], self.ends[:-1]])
        for e, (s, t) in enumerate(zip(starts, self.ends)):
            s, t = int(s), int(t)
            where = f"{self.root_path}/data/{{}} (episode {e}, steps {s}:{t})"
            try:
                views = [read_frames(self.data[c], s, t, self.size, where.format(c)) for c in self.cameras]
                action = concat_rows([as_rows(self.data[k][s:t], where.format(k)) for k in self.action_keys])
                state = concat_rows([as_rows(self.data[k][s:t], where.format(k)) for k in self.state_keys])
            except DynamoError:
                raise
            except Exception as ex:  # a missing codec (e.g. Diffusion Policy's jpeg2k) or a corrupt chunk
                raise DynamoError(f"{where.format('*')}: unreadable ({type(ex).__name__}: {ex})") from None
            yield Episode(name=f"{self.root_path} (episode {e})", views=views, action=action, state=state)


def validate(src) -> dict:
    """Check that ``src`` opens as an EpisodeStore as it is (no copy) and reads; return a summary."""
    from dynamo.data.store import EpisodeStore

    root, data, _ = _open_group(Path(src))
    views = root.attrs.get("views") or (["img"] if "img" in data else image_arrays(data))
    for k in views:
        if k in data and data[k].dtype != np.uint8:
            raise DynamoError(f"{src}/data/{k}: images are {data[k].dtype}, the store reads uint8; "
                              f"copy it with `dynamo import zarr {src} --out NEW` (converts to uint8)")
    store = EpisodeStore(src)
    try:
        for e in {0, store.n_episodes - 1}:
            s, t = int(store.episode_starts[e]), int(store.episode_ends[e])
            store.frames(s, min(t, s + 2)), store.frames(max(s, t - 1), t)
            for k in ("state", "action"):
                if k in store.data:
                    store.data[k][s:t]
    except Exception as ex:
        raise DynamoError(f"{src}: data does not read ({type(ex).__name__}: {ex})") from None
    return {
        "path": str(src), "episodes": store.n_episodes, "steps": store.n_steps, "views": store.views,
        "image_size": list(store.image_shape), "state": store.has_state, "action": store.has_action, "copied": False,
    }
