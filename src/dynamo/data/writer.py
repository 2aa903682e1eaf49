"""EpisodeWriter and write_store: episodes into a store folder (the layout of dynamo.data.store), atomically.

A writer fills ``<out>.partial`` and renames it to ``<out>`` on ``commit()``. An episode becomes part of the
partial store in one atomic step: its rows are appended to every array, then its end to ``meta/episode_ends``,
and last the attribute ``committed`` of ``meta/episode_ends`` (one small file, replaced atomically) is set to the
number of whole episodes. zarr grows an array's shape before it writes the rows, so anything past the committed
count may be half written: a killed writer reopened with ``EpisodeWriter(out, resume=True)`` trusts only the
committed count, cuts every array back to it and goes on from there; the result is the same, file for file, as
an uninterrupted run.
"""

from __future__ import annotations

import json
import os
import shutil
from pathlib import Path

import numpy as np

from dynamo.data.store import COMMITTED, EpisodeStore, attrs_differ, first_bad_row
from dynamo.errors import DynamoError

IMAGE_CHUNK = 32  # frames per zarr chunk for image arrays

PARTIAL_MARK = ".dynamo-partial"   # in <out>.partial: the writer made this folder (it may remove it)


def partial_path(out) -> Path:
    """``<out>.partial``, the store being written (its name cut to the file-name limit for a long ``out``)."""
    from dynamo.utils import sibling

    return sibling(out, "", ".partial")


def _compressor():
    from numcodecs import Blosc

    return Blosc(cname="lz4", clevel=3, shuffle=Blosc.NOSHUFFLE)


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
        from dynamo.outputs import acquire

        self.out = Path(out)
        self.tmp = partial_path(self.out)
        self.attrs = dict(attrs or {})
        self._locked = acquire(self.out, "write")    # one writer of <out> (and its partial) at a time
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
        import zarr

        try:
            root = zarr.open_group(str(self.tmp), mode="r+")
            old = {k: v for k, v in root.attrs.items() if k != "views"}
        except Exception:
            return None
        same = attrs_differ(old, self.attrs) is None
        if old and not same and _committed(root) == 0:
            return None                    # no whole episode of those settings in it: replaced, not refused
        if old and not same:
            raise DynamoError(f"{self.tmp}: holds a partial dataset made with other settings "
                              f"({old} != {json.loads(json.dumps(self.attrs))}); remove it or change --out")
        try:
            if same and "data" in root and "episode_ends" in root["meta"]:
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
        try:
            (self.tmp / PARTIAL_MARK).write_text("a partial episode store being written by dynamo\n")
            import zarr

            self.root = zarr.open_group(str(self.tmp), mode="w-")
            self.root.attrs.update(self.attrs)
            self.root.create_group("data")
            self.root.create_group("meta")
            self.ends = []
            self._ends_arr = self.root["meta"].array("episode_ends", np.zeros(0, dtype=np.int64), chunks=(4096,),
                                                     dtype=np.int64)
            self._ends_arr.attrs[COMMITTED] = 0
        except BaseException:              # a full disk: no skeleton is left behind
            shutil.rmtree(self.tmp, ignore_errors=True)
            self._unlock()
            raise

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
            from dynamo.utils import temp_sibling

            aside = temp_sibling(self.out, ".old")
            os.replace(self.out, aside)
            os.replace(self.tmp, self.out)
            shutil.rmtree(aside) if aside.is_dir() else aside.unlink()
        else:
            os.replace(self.tmp, self.out)
        self._unlock()
        return EpisodeStore(self.out)

    def abort(self):
        if self.tmp.exists() and self._own_partial():
            shutil.rmtree(self.tmp)
        self._unlock()

    def _unlock(self):
        if self._locked:
            from dynamo.outputs import release

            release(self.out)
            self._locked = False


def _committed(root) -> int | None:
    """The committed episode count of a partial store's root group (None when it cannot be read)."""
    try:
        ends = root["meta"]["episode_ends"]
        c = ends.attrs.get(COMMITTED, len(ends))
        return int(c)
    except Exception:
        return None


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
