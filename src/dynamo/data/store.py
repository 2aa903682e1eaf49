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
An episode becomes part of the partial store in one atomic step: its rows are appended to every array, then
its end to ``meta/episode_ends``, and last the attribute ``committed`` of ``meta/episode_ends`` (one small file,
replaced atomically) is set to the number of whole episodes. zarr grows an array's shape before it writes the
rows, so anything past the committed count may be half written: a killed writer reopened with
``EpisodeWriter(out, resume=True)`` trusts only the committed count, cuts every array back to it and goes on
from there; the result is the same, file for file, as an uninterrupted run.
Reading is lazy: frames come from zarr chunks on demand, so memory does not grow with the dataset. Opening a
store checks that every chunk the episodes need is there (zarr would read a missing chunk as black frames).
"""

from __future__ import annotations

import hashlib
import json
import os
import shutil
from pathlib import Path

import numpy as np

from dynamo.errors import DynamoError

IMAGE_CHUNK = 32  # frames per zarr chunk for image arrays
COMMITTED = "committed"  # attribute of meta/episode_ends: how many of its entries are whole episodes


def _zarr():
    import zarr

    return zarr


def _compressor():
    from numcodecs import Blosc

    return Blosc(cname="lz4", clevel=3, shuffle=Blosc.NOSHUFFLE)


def _chunk_keys(arr, rows: int):
    """(store key, first row, last row + 1) of every chunk of zarr array ``arr`` holding one of its first ``rows``
    rows (arrays of one or more dimensions, chunked along any of them)."""
    import itertools

    prefix = f"{arr.path}/" if arr.path else ""
    sep = getattr(arr, "_dimension_separator", None) or "."
    c0 = arr.chunks[0]
    rows = min(rows, arr.shape[0])
    for idx in itertools.product(range(-(-rows // c0)), *[range(k) for k in arr.cdata_shape[1:]]):
        yield prefix + sep.join(map(str, idx)), idx[0] * c0, min((idx[0] + 1) * c0, rows)


def missing_chunk(arr, rows: int, where: str) -> None:
    """Refuse a zarr array that lacks a chunk of its first ``rows`` rows: zarr would read it as fill values
    (black frames, zero actions) without a word. ``where`` names the array in the message."""
    from zarr.storage import listdir

    store = arr.chunk_store
    names = None
    if (getattr(arr, "_dimension_separator", None) or ".") == ".":
        try:
            names = set(listdir(store, arr.path))
        except Exception:  # a store that cannot list: ask for each key
            names = None
    for key, a, b in _chunk_keys(arr, rows):
        name = key.rsplit("/", 1)[-1]
        if not (name in names if names is not None else key in store):
            raise DynamoError(f"{where}: chunk {name} (rows {a}-{b - 1}) is missing; the store is incomplete "
                              "(a copy cut short?), zarr would read it as zeros")


def first_bad_row(x: np.ndarray) -> int | None:
    """Index of the first row of ``x`` holding a NaN or an infinity, or None (integer arrays have none)."""
    x = np.asarray(x)
    if not np.issubdtype(x.dtype, np.floating) or x.size == 0:
        return None
    bad = np.flatnonzero(~np.isfinite(x.reshape(len(x), -1)).all(1))
    return int(bad[0]) if len(bad) else None


class EpisodeStore:
    """Read-only, lazy view of a store folder.

    Opening refuses, with one line naming the array: no or garbage ``meta/episode_ends``, image arrays that are
    not (N, H, W, 3) uint8, arrays shorter than the episodes, and a missing chunk. Only the committed episodes
    of ``meta/episode_ends`` are read (see the module docstring). ``array()`` refuses NaN / inf rows.
    """

    def __init__(self, path: str | os.PathLike):
        self.path = Path(path)
        if not self.path.exists():
            raise DynamoError(f"{self.path}: no such dataset (expected a zarr folder with data/ and meta/episode_ends)")
        zarr = _zarr()
        try:
            self.root = zarr.open_group(str(self.path), mode="r")
            for g in ("data", "meta", "meta/episode_ends"):
                if g not in self.root:
                    raise DynamoError(f"{self.path}: no {g} (an episode store has data/ and meta/episode_ends)")
            self.data = self.root["data"]
            ends_arr = self.root["meta"]["episode_ends"]
            integral = np.issubdtype(ends_arr.dtype, np.integer) or np.issubdtype(ends_arr.dtype, np.floating)
            if ends_arr.ndim != 1 or not integral:
                raise DynamoError(f"{self.path}/meta/episode_ends: {ends_arr.dtype} array of shape {ends_arr.shape}, "
                                  "expected (E,) integers (the cumulative end step of each episode)")
            missing_chunk(ends_arr, ends_arr.shape[0], f"{self.path}/meta/episode_ends")
            raw = np.asarray(ends_arr[:])
            committed = ends_arr.attrs.get(COMMITTED)
        except DynamoError:
            raise
        except Exception as e:  # zarr raises several types for missing/corrupt groups
            raise DynamoError(f"{self.path}: not a readable episode store ({type(e).__name__}: {e})") from None
        if raw.dtype.kind == "f" and not np.all(np.isfinite(raw) & (raw == np.round(raw))):
            raise DynamoError(f"{self.path}/meta/episode_ends: holds values that are not whole step counts")
        ends = raw.astype(np.int64)
        if isinstance(committed, int) and 0 <= committed < len(ends):
            ends = ends[:committed]    # entries past the committed count belong to an episode cut off mid-write
        self.episode_ends = ends
        if len(ends) and (np.any(np.diff(ends) <= 0) or ends[0] <= 0):
            bad = int(np.flatnonzero(np.diff(np.r_[0, ends]) <= 0)[0])
            raise DynamoError(f"{self.path}/meta/episode_ends: not strictly increasing from 1 (entry {bad} is "
                              f"{int(ends[bad])} after {int(ends[bad - 1]) if bad else 0})")
        self.views = self._find_views()
        if not self.views:
            raise DynamoError(f"{self.path}: no image array in data/ (expected data/img of shape (N, H, W, 3) uint8)")
        n = self.n_steps
        for k in self.views:
            arr = self.data[k]
            if arr.ndim != 4 or arr.shape[-1] != 3 or arr.shape[0] < n:
                raise DynamoError(f"{self.path}/data/{k}: shape {arr.shape}, expected ({n}, H, W, 3) "
                                  f"(meta/episode_ends needs {n} steps)")
            if arr.dtype != np.uint8:
                raise DynamoError(f"{self.path}/data/{k}: images are {arr.dtype}, expected uint8 (copy it with "
                                  f"`dynamo import zarr {self.path} --out NEW`, which converts them)")
            first = self.data[self.views[0]].shape[1:3]
            if arr.shape[1:3] != first:
                raise DynamoError(f"{self.path}/data/{k}: images are {arr.shape[1:3]}, data/{self.views[0]} {first}; "
                                  "views must share a size")
        for k in ("state", "action"):
            if k in self.data:
                arr = self.data[k]
                if arr.ndim not in (1, 2) or arr.shape[0] < n:
                    raise DynamoError(f"{self.path}/data/{k}: shape {arr.shape}, expected ({n}, d) "
                                      f"(meta/episode_ends needs {n} steps)")
        for k in [*self.views, *(k for k in ("state", "action") if k in self.data)]:
            missing_chunk(self.data[k], n, f"{self.path}/data/{k}")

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
        """The whole of data/<key> (state or action: small) as (n_steps, d) float32. A NaN or inf is refused,
        naming the first bad row: nothing downstream (probes, policies) can learn from it."""
        if key not in self.data:
            raise DynamoError(f"{self.path}: no data/{key} in this dataset")
        x = np.asarray(self.data[key][: self.n_steps], dtype=np.float32)
        bad = first_bad_row(x)
        if bad is not None:
            raise DynamoError(f"{self.path}/data/{key}: row {bad} ({self._step_name(bad)}) holds NaN or inf")
        return x

    def _step_name(self, row: int) -> str:
        e = int(np.searchsorted(self.episode_ends, row, side="right"))
        return f"episode {e}, step {row - int(self.episode_starts[e])}" if e < self.n_episodes else "past the episodes"

    def fingerprint(self) -> str:
        """A hash of what the frames are: the stored bytes of every chunk of every view and of meta/episode_ends,
        with their shapes. It changes whenever any frame or episode boundary does, and is streamed one chunk at a
        time (memory stays flat; the cost is one read of the compressed images)."""
        h = hashlib.sha256()
        arrays = [(f"data/{k}", self.data[k], self.n_steps) for k in self.views]
        ends = self.root["meta"]["episode_ends"]
        for name, arr, rows in [*arrays, ("meta/episode_ends", ends, ends.shape[0])]:
            h.update(json.dumps([name, list(arr.shape), str(arr.dtype), list(arr.chunks)]).encode())
            store = arr.chunk_store
            for key, a, b in _chunk_keys(arr, rows):
                blob = store.get(key)
                if blob is None:
                    raise DynamoError(f"{self.path}/{name}: chunk {key.rsplit('/', 1)[-1]} (rows {a}-{b - 1}) "
                                      "is missing")
                blob = bytes(blob) if not isinstance(blob, bytes) else blob
                h.update(len(blob).to_bytes(8, "little"))
                h.update(blob)
        return h.hexdigest()[:32]

    def episode(self, e: int) -> dict:
        """Episode ``e``: frames (T, V, H, W, 3) uint8 and state / action (T, d) float32 (NaN / inf refused)."""
        s, t = int(self.episode_starts[e]), int(self.episode_ends[e])
        out = {"frames": self.frames(s, t)}
        for k in ("state", "action"):
            if k in self.data:
                x = np.asarray(self.data[k][s:t], dtype=np.float32)
                bad = first_bad_row(x)
                if bad is not None:
                    raise DynamoError(f"{self.path}/data/{k}: row {s + bad} (episode {e}, step {bad}) holds NaN or inf")
                out[k] = x
        return out

    def __repr__(self) -> str:
        return (
            f"EpisodeStore({str(self.path)!r}, episodes={self.n_episodes}, steps={self.n_steps}, "
            f"views={self.views}, image={self.image_shape}, state={self.has_state}, action={self.has_action})"
        )


def open_store(path) -> EpisodeStore:
    return EpisodeStore(path)


PARTIAL_MARK = ".dynamo-partial"   # in <out>.partial: the writer made this folder (it may remove it)

class EpisodeWriter:
    """Append episodes into ``<out>.partial``; ``commit()`` renames it to ``<out>`` (atomic).

    ``resume=True`` reopens an existing ``<out>.partial`` and continues after its last committed episode (a
    partial killed while it was being created starts afresh). ``attrs`` are stored on the root group (env name,
    seed, image size...): a resumed writer checks that they match, so a resumed collection cannot silently mix
    two datasets. Each ``add_episode`` is one atomic step (see the module docstring): a kill at any instant
    leaves the episodes committed so far, and nothing else that a reader or a resumed writer would use.
    """

    def __init__(self, out, view_names: list[str] | None = None, attrs: dict | None = None, resume: bool = False,
                 overwrite: bool = False):
        self.out = Path(out)
        self.tmp = self.out.with_name(self.out.name + ".partial")
        self.attrs = dict(attrs or {})
        if self.out.exists() and not overwrite:
            raise DynamoError(f"{self.out}: already exists (choose another --out, or remove it first)")
        self._arrays: dict = {}   # data/<key>
        self._meta: dict = {}     # meta/<key>: one row per episode (episode_ends aside)
        self.view_names = None if view_names is None else list(view_names)
        self._refuse_foreign_partial()
        root = self._open_partial() if resume and self.tmp.exists() else None
        if root is None:
            self._create()
        else:
            self.root = root
            views = root.attrs.get("views")          # absent until the first episode is written
            if views:
                self.view_names = list(views)
            self._recover()

    def _open_partial(self):
        """The partial store to resume, or None when it is not whole enough to (killed while being created).
        One made with other attrs is refused."""
        try:
            root = _zarr().open_group(str(self.tmp), mode="r+")
            old = {k: v for k, v in root.attrs.items() if k not in ("views",)}
        except Exception:
            return None
        want = json.loads(json.dumps(self.attrs))
        if old and old != want:
            raise DynamoError(f"{self.tmp}: holds a partial dataset made with other settings ({old} != {want}); "
                              "remove it or change --out")
        try:
            if old == want and "data" in root and "episode_ends" in root["meta"]:
                return root
        except Exception:
            pass
        return None

    def _own_partial(self) -> bool:
        """Whether ``<out>.partial`` is a writer's (marked, a zarr group, or empty): only then may it be removed."""
        t = self.tmp
        if not t.exists():
            return True
        if not t.is_dir() or t.is_symlink():
            return False
        return (t / PARTIAL_MARK).exists() or (t / ".zgroup").exists() or not any(t.iterdir())

    def _refuse_foreign_partial(self):
        if not self._own_partial():
            raise DynamoError(f"{self.tmp}: exists and was not made by dynamo (a partial store goes there); "
                              "move it away or choose another --out")

    def _create(self):
        """A new, empty partial store. Its pieces are written in an order that lets a resumed writer tell a
        whole skeleton (episode_ends with its committed count) from one cut off while being made."""
        self._refuse_foreign_partial()
        if self.tmp.exists():
            shutil.rmtree(self.tmp)
        self.tmp.mkdir(parents=True)       # marked before zarr writes anything, so a kill leaves a marked folder
        (self.tmp / PARTIAL_MARK).write_text("a partial episode store being written by dynamo\n")
        self.root = _zarr().open_group(str(self.tmp), mode="w-")
        self.root.attrs.update(self.attrs)
        self.root.create_group("data")
        self.root.create_group("meta")
        self.ends = []
        self._ends_arr = self.root["meta"].array("episode_ends", np.zeros(0, dtype=np.int64), chunks=(4096,),
                                                 dtype=np.int64)
        self._ends_arr.attrs[COMMITTED] = 0

    def _recover(self):
        """Keep the committed episodes of a killed writer and cut every array back to them.

        The committed count is the authority (an older partial without it: the entries of episode_ends that are
        increasing and backed by rows in every array). Arrays are cut with ``_truncate``, so a kill during the
        recovery itself is harmless too, and zarr's temporary files of a write cut off are removed."""
        import re

        meta = self.root["meta"]
        ends_arr = meta["episode_ends"]
        raw = np.asarray(ends_arr[:], dtype=np.int64)
        data = {k: self.root["data"][k] for k in self.root["data"].array_keys()}
        extra = {k: meta[k] for k in meta.array_keys() if k != "episode_ends"}
        committed = ends_arr.attrs.get(COMMITTED)
        k = min(int(committed) if isinstance(committed, int) else len(raw), len(raw),
                *(a.shape[0] for a in extra.values()))
        rows = min((a.shape[0] for a in data.values()), default=0)
        good, prev = 0, 0
        while good < k and prev < raw[good] <= rows:
            prev, good = int(raw[good]), good + 1
        n = int(raw[good - 1]) if good else 0
        for a in data.values():
            _truncate(a, n)
        for a in extra.values():
            _truncate(a, good)
        _truncate(ends_arr, good)
        ends_arr.attrs[COMMITTED] = good
        self.ends = [int(x) for x in raw[:good]]
        self._arrays, self._meta, self._ends_arr = data, extra, ends_arr
        for f in self.tmp.rglob("*.partial"):
            if f.is_file() and re.fullmatch(r".+\.[0-9a-f]{32}\.partial", f.name):
                f.unlink()

    @property
    def n_episodes(self) -> int:
        return len(self.ends)

    def _view_keys(self, n_views: int) -> list[str]:
        if self.view_names is None:
            self.view_names = ["img"] + [f"img_{i}" for i in range(1, n_views)]
        if len(self.view_names) != n_views:
            raise DynamoError(f"{self.out}: episode has {n_views} views, the dataset has {len(self.view_names)}")
        return self.view_names

    def _check_rows(self, group: str, key: str, x: np.ndarray):
        have = (self._arrays if group == "data" else self._meta).get(key)
        if have is not None and (have.shape[1:] != x.shape[1:] or have.dtype != x.dtype):
            raise DynamoError(f"{self.out}: {group}/{key} rows are {have.shape[1:]} {have.dtype}, "
                              f"got {x.shape[1:]} {x.dtype}")

    def _append(self, group: str, key: str, x: np.ndarray, chunk_rows: int, compress: bool):
        arrays = self._arrays if group == "data" else self._meta
        if key not in arrays:
            arrays[key] = self.root[group].zeros(
                key, shape=(0, *x.shape[1:]), chunks=(chunk_rows, *x.shape[1:]), dtype=x.dtype,
                compressor=_compressor() if compress else None,
            )
        arrays[key].append(x)

    def add_episode(self, frames: np.ndarray, state: np.ndarray | None = None, action: np.ndarray | None = None,
                    episode_meta: dict | None = None, **extra: np.ndarray):
        """frames (T, V, H, W, 3) uint8 (or (T, H, W, 3) for one view); state (T, ds); action (T, da); further
        (T, k) columns as data/<key>; ``episode_meta`` {key: scalar} one row per episode in meta/<key>.

        Everything is checked before anything is written (shapes, dtypes, NaN / inf); then the rows go in,
        then the episode's end, and last the committed count: the one write that makes the episode part of
        the store."""
        frames = np.asarray(frames)
        if frames.ndim == 4:
            frames = frames[:, None]
        if frames.ndim != 5 or frames.shape[-1] != 3 or frames.dtype != np.uint8:
            raise DynamoError(f"{self.out}: frames must be (T, V, H, W, 3) uint8, got {frames.shape} {frames.dtype}")
        T = frames.shape[0]
        if T == 0:
            raise DynamoError(f"{self.out}: empty episode")
        cols = {}
        for k, v in {"state": state, "action": action, **extra}.items():
            if v is None:
                continue
            try:
                v = np.asarray(v, dtype=np.float32)
            except (TypeError, ValueError):
                raise DynamoError(f"{self.out}: {k} is not numeric") from None
            if v.ndim == 0 or len(v) != T:
                raise DynamoError(f"{self.out}: {k} has {len(v) if v.ndim else 0} steps but the episode has {T} frames")
            v = v.reshape(T, -1) if v.ndim == 1 else v
            bad = first_bad_row(v)
            if bad is not None:
                raise DynamoError(f"{self.out}: data/{k} step {bad} of episode {self.n_episodes} holds NaN or inf")
            self._check_rows("data", k, v)
            cols[k] = v
        metas = {k: np.asarray([v]) for k, v in (episode_meta or {}).items()}
        for k, v in metas.items():
            self._check_rows("meta", k, v)
        keys = self._view_keys(frames.shape[1])
        for v, k in enumerate(keys):
            self._check_rows("data", k, frames[:1, v])
        if self.n_episodes == 0:
            self.root.attrs["views"] = keys
        for v, k in enumerate(keys):
            self._append("data", k, np.ascontiguousarray(frames[:, v]), IMAGE_CHUNK, compress=True)
        for k, v in cols.items():
            self._append("data", k, v, 4096, compress=False)
        for k, v in metas.items():
            self._append("meta", k, v, 4096, compress=False)
        end = (self.ends[-1] if self.ends else 0) + T
        self._ends_arr.append(np.array([end], dtype=np.int64))
        self._ends_arr.attrs[COMMITTED] = len(self.ends) + 1   # the commit point: one small file, replaced atomically
        self.ends.append(end)

    def commit(self) -> EpisodeStore:
        """Rename the partial store to ``out``. An ``out`` being replaced (overwrite) is first moved aside, so a
        kill leaves either the old store or the new one whole, never a half-deleted folder."""
        if not self.ends:
            raise DynamoError(f"{self.out}: no episodes written")
        (self.tmp / PARTIAL_MARK).unlink(missing_ok=True)   # a committed store is not partial (it stays ours: .zgroup)
        if self.out.exists():
            aside = self.out.with_name(f".{self.out.name}.old{os.getpid()}")
            os.replace(self.out, aside)
            os.replace(self.tmp, self.out)
            shutil.rmtree(aside) if aside.is_dir() else aside.unlink()
        else:
            os.replace(self.tmp, self.out)
        return EpisodeStore(self.out)

    def abort(self):
        if self.tmp.exists() and self._own_partial():
            shutil.rmtree(self.tmp)


def _truncate(arr, n: int) -> None:
    """Cut zarr array ``arr`` to ``n`` rows and leave the files an uninterrupted writer leaves: rows past ``n``
    in its last chunk go back to the fill value (zarr keeps them otherwise). Rows [0, n) stay intact at every
    step, so a kill in the middle of this is harmless."""
    if arr.shape[0] > n:
        arr.resize(n, *arr.shape[1:])
    c = arr.chunks[0]
    if n % c and arr.fill_value is not None:
        end = n - n % c + c
        arr.resize(end, *arr.shape[1:])
        arr[n:end] = arr.fill_value
        arr.resize(n, *arr.shape[1:])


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
