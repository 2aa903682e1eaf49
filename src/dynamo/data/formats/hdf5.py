"""The ``hdf5`` importer: robomimic / LIBERO, Minari and D4RL-style files, read with h5py.

SRC is one .hdf5 / .h5 file, or a folder of them (all imported, sorted by name: a LIBERO suite is one
file per task), or a Minari dataset folder (``data/main_data.hdf5``). The layout is recognised per file:

robomimic / LIBERO -- one group per demonstration::

    data/demo_<n>/actions                (T, da)
    data/demo_<n>/states                 (T, ds)  simulator state (the default state)
    data/demo_<n>/obs/<camera>_image     (T, H, W, 3) uint8   robomimic: agentview_image, robot0_eye_in_hand_image
    data/demo_<n>/obs/<camera>_rgb       (T, H, W, 3) uint8   LIBERO: agentview_rgb, eye_in_hand_rgb
    data/demo_<n>/obs/<low-dim key>      (T, k)   robot0_eef_pos, joint_states, ...

Minari -- one group per episode; observations hold one more step than actions (the final observation,
which has no action: it is dropped so that every kept frame has its action)::

    episode_<n>/observations             (T+1, ...) array, or a group of arrays (dict observation space)
    episode_<n>/actions                  (T, da)
    episode_<n>/terminations, truncations, rewards

D4RL -- flat arrays, episodes cut after every step where ``terminals`` or ``timeouts`` is true::

    observations (N, ...) or observations/<key>, actions (N, da), terminals (N,), timeouts (N,)

Cameras are the image-like arrays (4-D, HWC or CHW, uint8); ``--cameras a,b`` names them with or
without the ``_image`` / ``_rgb`` suffix. ``--action-key`` defaults to ``actions``; ``--state-key``
(comma list, concatenated) defaults to ``states`` when present, else all non-image observations
concatenated in sorted key order. Images are stored as they are in the file (LIBERO's are upside down).
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from dynamo.errors import DynamoError
from dynamo.data.formats._common import Episode, as_rows, concat_rows, looks_like_images, natural_key, read_frames, split_keys

CAMERA_SUFFIXES = ("", "_image", "_rgb", "_images")


def _h5py():
    import h5py

    return h5py


def _is_array(x) -> bool:
    return isinstance(x, _h5py().Dataset)


def _is_image(ds) -> bool:
    return _is_array(ds) and looks_like_images(ds.shape, ds.dtype) and ds.dtype == np.uint8


class _Steps:
    """One episode's arrays: ``group`` (demo / episode group or the file root) and ``obs`` (its
    observations group, or None), cut to steps [start, stop) of length T."""

    def __init__(self, file, name, group, obs, T, start=0, n_rows=None, final_obs=False, key="actions"):
        self.file, self.name, self.group, self.obs = file, name, group, obs
        self.T, self.start = T, start
        self.n_rows = n_rows        # D4RL: every flat array has n_rows; None: arrays belong to this episode
        self.final_obs = final_obs  # Minari: observations may hold T + 1 rows
        self.key = key

    def find(self, key: str, suffixes=("",)):
        for where in (self.obs, self.group):
            if where is None or not hasattr(where, "keys"):
                continue
            for s in suffixes:
                if key + s in where and _is_array(where[key + s]):
                    return where[key + s]
        return None

    def read(self, ds, size=None) -> np.ndarray:
        """Steps [start, start + T) of ``ds``; its length must match the episode's (a mismatch is an error).
        With ``size`` it is read as frames: (T, h, w, 3) uint8, resized chunk by chunk."""
        n = len(ds)
        want = self.n_rows if self.n_rows is not None else self.T
        if n != want and not (self.final_obs and n == want + 1):
            raise DynamoError(f"{self.where(ds)}: {n} rows, but {self.key!r} has {want}")
        if size is not None or _is_image(ds):
            return read_frames(ds, self.start, self.start + self.T, size, self.where(ds))
        return ds[self.start:self.start + self.T]

    def where(self, ds) -> str:
        return f"{self.file}:{ds.name}"

    def obs_arrays(self) -> dict:
        """name -> dataset of every observation array (a bare observations array is 'observations')."""
        if self.obs is None:
            return {}
        if _is_array(self.obs):
            return {"observations": self.obs}
        return {k: self.obs[k] for k in sorted(self.obs.keys()) if _is_array(self.obs[k])}


class HDF5Source:
    format = "hdf5"

    def __init__(self, src, cameras=None, action_key=None, state_key=None, image_size=None):
        self.size = image_size
        src = Path(src)
        if src.is_dir():
            minari = src / "data" / "main_data.hdf5"
            files = [minari] if minari.exists() else sorted(
                (p for p in src.rglob("*") if p.suffix.lower() in (".hdf5", ".h5")), key=lambda p: natural_key(str(p)))
            if not files:
                raise DynamoError(f"{src}: no .hdf5 / .h5 files in this folder")
        elif src.exists():
            files = [src]
        else:
            raise DynamoError(f"{src}: no such file")
        self.files = files
        self.want_cameras = split_keys(cameras)
        self.action_keys = split_keys(action_key) or ["actions"]
        self.state_keys = split_keys(state_key)
        self.n_episodes = 0
        self.layouts = []
        self.cameras = None
        for f in files:
            layout, n, cams = self._scan(f)
            self.layouts.append(layout)
            self.n_episodes += n
            if self.cameras is None:
                self.cameras = cams
            elif cams != self.cameras:
                raise DynamoError(f"{f}: cameras {cams} differ from {self.cameras} in {files[0]}")
        self.attrs = {"hdf5_layout": sorted(set(self.layouts))}

    # ---- layout detection -------------------------------------------------------------------------
    def _open(self, path):
        try:
            return _h5py().File(path, "r")
        except Exception as e:
            raise DynamoError(f"{path}: not a readable HDF5 file ({type(e).__name__}: {e})") from None

    def _layout(self, h, path) -> str:
        if "data" in h and hasattr(h["data"], "keys") and any(k.startswith("demo") for k in h["data"].keys()):
            return "robomimic"
        if any(k.startswith("episode_") for k in h.keys()):
            return "minari"
        if "observations" in h and "actions" in h:
            return "d4rl"
        raise DynamoError(f"{path}: unknown HDF5 layout (expected data/demo_<n> (robomimic/LIBERO), "
                          f"episode_<n> (Minari) or top-level observations + actions (D4RL); found {sorted(h.keys())})")

    def _episodes(self, h, path, layout):
        """Yield a _Steps per episode of one open file."""
        if layout == "robomimic":
            demos = sorted((k for k in h["data"].keys() if k.startswith("demo")), key=natural_key)
            for k in demos:
                g = h["data"][k]
                T = self._length(g, path)
                yield _Steps(path, f"{path}:/data/{k}", g, g["obs"] if "obs" in g else None, T, key=self.action_keys[0])
        elif layout == "minari":
            for k in sorted((k for k in h.keys() if k.startswith("episode_")), key=natural_key):
                g = h[k]
                T = self._length(g, path)
                yield _Steps(path, f"{path}:/{k}", g, g["observations"] if "observations" in g else None, T,
                             final_obs=True, key=self.action_keys[0])
        else:
            n = len(h["actions"])
            done = np.zeros(n, dtype=bool)
            for k in ("terminals", "timeouts"):
                if k in h:
                    d = np.asarray(h[k][:], dtype=bool).reshape(-1)
                    if len(d) != n:
                        raise DynamoError(f"{path}:/{k} has {len(d)} rows, /actions has {n}")
                    done |= d
            ends = list(np.flatnonzero(done) + 1)
            if not ends or ends[-1] != n:
                ends.append(n)
            s = 0
            for e, t in enumerate(ends):
                yield _Steps(path, f"{path} (steps {s}:{t}, episode {e})", h, h["observations"], t - s, start=s,
                             n_rows=n, key=self.action_keys[0])
                s = t

    def _length(self, g, path) -> int:
        for k in self.action_keys:
            if k in g and _is_array(g[k]):
                return len(g[k])
        if "obs" in g:
            for k in g["obs"].keys():
                return len(g["obs"][k])
        raise DynamoError(f"{path}:{g.name}: no {self.action_keys[0]!r} array (--action-key)")

    def _scan(self, path):
        with self._open(path) as h:
            layout = self._layout(h, path)
            n, first = 0, None
            for st in self._episodes(h, path, layout):
                n += 1
                first = first or st
            if first is None:
                raise DynamoError(f"{path}: no episodes")
            cams = self._cameras(first)
            self._check_keys(first)
            return layout, n, cams

    def _cameras(self, st: _Steps) -> list[str]:
        found = {k: ds for k, ds in st.obs_arrays().items() if _is_image(ds)}
        if self.want_cameras is None:
            if not found:
                raise DynamoError(f"{st.name}: no image observations (4-D uint8 arrays); DynaMo learns from frames. "
                                  f"Observations: {list(st.obs_arrays())}")
            return list(found)
        out = []
        for c in self.want_cameras:
            ds = st.find(c, CAMERA_SUFFIXES)
            if ds is None:
                raise DynamoError(f"{st.name}: camera {c!r} is not there (cameras: {list(found)})")
            out.append(ds.name.split("/")[-1])
        return out

    def _check_keys(self, st: _Steps):
        for k in self.action_keys:
            if st.find(k) is None:
                raise DynamoError(f"{st.name}: no {k!r} array (--action-key)")
        for k in self.state_keys or []:
            if st.find(k) is None:
                raise DynamoError(f"{st.name}: no {k!r} array (--state-key; observations: {list(st.obs_arrays())})")

    # ---- reading -------------------------------------------------------------------------------
    def _state(self, st: _Steps, cams: set[str]):
        if self.state_keys is not None:
            dss = [st.find(k) for k in self.state_keys]
        elif st.find("states") is not None:
            dss = [st.find("states")]
        else:
            dss = [ds for k, ds in st.obs_arrays().items() if k not in cams and not _is_image(ds)]
        return concat_rows([as_rows(st.read(ds), st.where(ds)) for ds in dss])

    def __iter__(self):
        for path, layout in zip(self.files, self.layouts):
            with self._open(path) as h:
                for st in self._episodes(h, path, layout):
                    views = []
                    for c in self.cameras:
                        ds = st.find(c)
                        if ds is None:
                            raise DynamoError(f"{st.name}: camera {c!r} is not there")
                        views.append(st.read(ds, self.size))
                    for k in self.action_keys:   # checked up front for the first episode only
                        if st.find(k) is None:
                            raise DynamoError(f"{st.name}: no {k!r} array (--action-key): every demo needs its actions")
                    for k in self.state_keys or []:
                        if st.find(k) is None:
                            raise DynamoError(f"{st.name}: no {k!r} array (--state-key)")
                    action = concat_rows([as_rows(st.read(st.find(k)), st.where(st.find(k))) for k in self.action_keys])
                    state = self._state(st, set(self.cameras))
                    yield Episode(name=st.name, views=views, action=action, state=state)
