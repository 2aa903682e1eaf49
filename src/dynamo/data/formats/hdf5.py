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

Tasks (robomimic / LIBERO layout): a file whose ``data`` group carries LIBERO's ``problem_info`` (JSON with
``language_instruction``) or a ``language_instruction`` attribute gives each of its demos that task, named by the file
stem without ``_demo`` (LIBERO's file names); else a demo group's own ``language_instruction`` attribute is its task.
Files that name none give no task.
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


def member(parent, key: str, file):
    """``parent[key]``, or None when there is no such link. Every member the importer uses is resolved here: a soft
    link that dangles or loops, and an external link to a file that does not open, are refused naming the member
    (h5py raises KeyError / RuntimeError, or ``key in parent`` says True for a link that leads nowhere)."""
    where = f"{file}:{parent.name.rstrip('/')}/{key}"
    h5 = _h5py()
    try:
        link = parent.get(key, getlink=True)
    except Exception as e:  # a link on the way to a/b/c that does not resolve
        raise DynamoError(f"{where}: does not resolve ({_why(e)})") from None
    if link is None:
        return None
    try:
        return parent[key]
    except Exception as e:
        if isinstance(link, h5.SoftLink):
            what = (f"a soft link to {link.path} that leads back to itself (a link cycle)" if "too many links" in str(e)
                    else f"a soft link to {link.path}, which does not resolve ({_why(e)})")
        elif isinstance(link, h5.ExternalLink):
            there = any(q.is_file() for q in (Path(file).parent / link.filename, Path(link.filename)))
            what = (f"an external link to {link.filename}:{link.path}, which does not open "
                    + (f"({_why(e)})" if there else f"(no file {link.filename} beside {Path(file).name})"))
        else:
            what = f"unreadable ({_why(e)})"
        raise DynamoError(f"{where}: {what}") from None


def _why(e: Exception) -> str:
    return f"{type(e).__name__}: {str(e).strip(chr(34) + chr(39))}"


def _group(parent, key: str, file, what: str):
    """``parent[key]`` that must be a group (a demo / an episode): a dataset there is refused, naming it."""
    g = member(parent, key, file)
    if g is not None and not isinstance(g, _h5py().Group):
        raise DynamoError(f"{file}:{g.name}: a dataset (shape {g.shape}, {g.dtype}), not {what}")
    return g


def _text(v) -> str | None:
    """An HDF5 string attribute (str, bytes, a 1-element array of either) -> str; None / empty -> None."""
    if v is None:
        return None
    if isinstance(v, np.ndarray):
        v = v.reshape(-1)[0] if v.size else None
    if isinstance(v, (bytes, np.bytes_)):
        v = bytes(v).decode("utf-8", "replace")
    v = str(v).strip() if v is not None else ""
    return v or None


def file_instruction(h, path) -> str | None:
    """LIBERO's task of a file: ``data.attrs["problem_info"]`` (JSON with ``language_instruction``), or a plain
    ``language_instruction`` attribute of ``data``; None when the file names no task."""
    attrs = member(h, "data", path).attrs
    info = _text(attrs.get("problem_info"))
    if info:
        import json

        try:
            d = json.loads(info)
        except json.JSONDecodeError:
            raise DynamoError(f"{path}:/data attribute problem_info is not JSON ({info[:60]!r})") from None
        words = d.get("language_instruction") if isinstance(d, dict) else None
        text = " ".join(map(str, words)) if isinstance(words, (list, tuple)) else _text(words)
        if text:
            return text
    return _text(attrs.get("language_instruction"))


def task_name(path) -> str:
    """A LIBERO file's task name: its stem without the ``_demo`` suffix (put_the_bowl_on_the_plate_demo.hdf5)."""
    stem = Path(path).stem
    return stem[: -len("_demo")] if stem.endswith("_demo") else stem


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
                ds = member(where, key + s, self.file)
                if ds is not None and _is_array(ds):
                    return ds
        return None

    def read(self, ds, size=None) -> np.ndarray:
        """Steps [start, start + T) of ``ds``; its length must match the episode's (a mismatch is an error).
        With ``size`` it is read as frames: (T, h, w, 3) uint8, resized chunk by chunk."""
        n = len(ds)
        want = self.n_rows if self.n_rows is not None else self.T
        if n != want and not (self.final_obs and n == want + 1):
            raise DynamoError(f"{self.where(ds)}: {n} rows, but {self.key!r} has {want}")
        try:
            if size is not None or _is_image(ds):
                return read_frames(ds, self.start, self.start + self.T, size, self.where(ds))
            return ds[self.start:self.start + self.T]
        except DynamoError:
            raise
        except Exception as e:  # a corrupt chunk, a compression filter not installed here
            raise DynamoError(f"{self.where(ds)}: unreadable ({_why(e)})") from None

    def where(self, ds) -> str:
        return f"{self.file}:{ds.name}"

    def obs_arrays(self) -> dict:
        """name -> dataset of every observation array (a bare observations array is 'observations')."""
        if self.obs is None:
            return {}
        if _is_array(self.obs):
            return {"observations": self.obs}
        arrays = {k: member(self.obs, k, self.file) for k in sorted(self.obs.keys())}
        return {k: ds for k, ds in arrays.items() if _is_array(ds)}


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
        data = member(h, "data", path)
        if data is not None and hasattr(data, "keys") and any(k.startswith("demo") for k in data.keys()):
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
            data = member(h, "data", path)
            demos = sorted((k for k in data.keys() if k.startswith("demo")), key=natural_key)
            for k in demos:
                g = _group(data, k, path, "a demo group (data/demo_<n>/actions, obs/...)")
                T = self._length(g, path)
                yield _Steps(path, f"{path}:/data/{k}", g, member(g, "obs", path), T, key=self.action_keys[0])
        elif layout == "minari":
            for k in sorted((k for k in h.keys() if k.startswith("episode_")), key=natural_key):
                g = _group(h, k, path, "an episode group (episode_<n>/actions, observations)")
                T = self._length(g, path)
                yield _Steps(path, f"{path}:/{k}", g, member(g, "observations", path), T,
                             final_obs=True, key=self.action_keys[0])
        else:
            acts = member(h, "actions", path)
            if not _is_array(acts):
                raise DynamoError(f"{path}:/actions: a group, expected the (N, da) array of actions")
            n = len(acts)
            done = np.zeros(n, dtype=bool)
            for k in ("terminals", "timeouts"):
                d = member(h, k, path)
                if d is not None:
                    d = np.asarray(d[:], dtype=bool).reshape(-1)
                    if len(d) != n:
                        raise DynamoError(f"{path}:/{k} has {len(d)} rows, /actions has {n}")
                    done |= d
            ends = list(np.flatnonzero(done) + 1)
            if not ends or ends[-1] != n:
                ends.append(n)
            s = 0
            for e, t in enumerate(ends):
                yield _Steps(path, f"{path} (steps {s}:{t}, episode {e})", h, member(h, "observations", path), t - s,
                             start=s, n_rows=n, key=self.action_keys[0])
                s = t

    def _length(self, g, path) -> int:
        for k in self.action_keys:
            ds = member(g, k, path)
            if ds is not None and _is_array(ds):
                return len(ds)
        obs = member(g, "obs", path)
        if obs is not None and hasattr(obs, "keys"):
            for k in obs.keys():
                ds = member(obs, k, path)
                if _is_array(ds):
                    return len(ds)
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
                file_task = file_instruction(h, path) if layout == "robomimic" else None
                for st in self._episodes(h, path, layout):
                    instr = _text(st.group.attrs.get("language_instruction")) if layout == "robomimic" else None
                    task = (task_name(path), file_task) if file_task else (instr, instr) if instr else (None, None)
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
                    yield Episode(name=st.name, views=views, action=action, state=state, task=task[0],
                                  instruction=task[1])
