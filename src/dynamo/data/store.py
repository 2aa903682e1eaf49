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

Writing (``dynamo.data.writer``: EpisodeWriter, write_store) is atomic: a writer fills ``<out>.partial`` and
renames it to ``<out>`` on ``commit()``. An episode becomes part of the partial store in one atomic step: its
rows are appended to every array, then its end to ``meta/episode_ends``, and last the attribute ``committed``
of ``meta/episode_ends`` (one small file, replaced atomically) is set to the number of whole episodes. zarr
grows an array's shape before it writes the rows, so anything past the committed count may be half written;
a reader trusts only the committed count, and so does a killed writer reopened with ``resume=True``.
Reading is lazy: frames come from zarr chunks on demand, so memory does not grow with the dataset. Opening a
store checks that every chunk the episodes need is there (zarr would read a missing chunk as black frames), and
first that its metadata is JSON and names codecs installed here (``check_metadata``).
"""

from __future__ import annotations

import hashlib
import json
import os
from pathlib import Path

import numpy as np

from dynamo.errors import DynamoError

COMMITTED = "committed"  # attribute of meta/episode_ends: how many of its entries are whole episodes
_ABSENT = object()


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


def open_group(path):
    """The zarr v2 group at ``path`` (a folder or a .zip), read-only, after :func:`check_metadata`: every zarr read of
    a store (EpisodeStore, the zarr importer) opens it here."""
    import zarr
    from zarr.storage import normalize_store_arg

    store = normalize_store_arg(str(path), mode="r")
    check_metadata(store, Path(path))
    return zarr.open_group(store, mode="r")


def check_metadata(store, where: Path) -> None:
    """Refuse, naming the file, the metadata that zarr would trip over later with an exception of its own
    (JSONDecodeError, UnknownCodecError, KeyError ...): a ``.zgroup`` / ``.zarray`` / ``.zattrs`` that is not a JSON
    object, array metadata zarr cannot decode, and a compressor or filter whose codec is not installed here (such as
    Diffusion Policy's ``imagecodecs_jpeg2k``). Walks the group tree from the root reading metadata only: chunks are
    neither read nor listed. A root that is no zarr group is left to zarr (the caller's own message)."""
    from zarr.storage import contains_array, contains_group, listdir

    def load(key):
        try:
            meta = json.loads(bytes(store[key]))
        except ValueError as e:           # JSONDecodeError, UnicodeDecodeError
            raise DynamoError(f"{where}/{key}: not JSON ({e})") from None
        if not isinstance(meta, dict):
            raise DynamoError(f"{where}/{key}: a JSON {type(meta).__name__}, expected an object")
        return meta

    def array(path):
        key = f"{path}/.zarray"
        meta = load(key)
        from zarr.meta import Metadata2

        try:
            Metadata2.decode_array_metadata(dict(meta))
        except Exception as e:
            e = e.__cause__ or e          # zarr's MetadataError wraps the KeyError / TypeError that says what
            raise DynamoError(f"{where}/{key}: not zarr array metadata ({type(e).__name__}: {e})") from None
        for what, cfg in [("compressor", meta.get("compressor")), *(("filter", f) for f in meta.get("filters") or [])]:
            if cfg is not None:
                _check_codec(cfg, what, f"{where}/{key}")
        if f"{path}/.zattrs" in store:
            load(f"{path}/.zattrs")

    def group(path):
        prefix = f"{path}/" if path else ""
        load(prefix + ".zgroup")
        if prefix + ".zattrs" in store:
            load(prefix + ".zattrs")
        for name in sorted(listdir(store, path)):
            child = prefix + name
            if name.startswith("."):
                continue
            if contains_array(store, child):
                array(child)
            elif contains_group(store, child):
                group(child)

    if contains_group(store, ""):
        group("")


def _check_codec(cfg, what: str, where: str) -> None:
    """A compressor / filter config of a .zarray: its codec must be known to numcodecs here (imagecodecs' codecs are
    registered when that package is installed)."""
    import numcodecs

    if not isinstance(cfg, dict) or not isinstance(cfg.get("id"), str):
        raise DynamoError(f"{where}: {what} {cfg!r} is not a codec config (an object with an 'id')")
    codec = cfg["id"]
    for attempt in (0, 1):
        try:
            numcodecs.get_codec(dict(cfg))
            return
        except Exception as e:
            # numcodecs >= 0.13 raises UnknownCodecError, older ones a ValueError; both say "codec not available"
            if "codec not available" not in str(e):
                raise DynamoError(f"{where}: {what} {codec!r} refuses its config ({type(e).__name__}: {e})") from None
        if attempt == 0 and codec.startswith("imagecodecs_"):
            try:
                from imagecodecs.numcodecs import register_codecs
            except ImportError:
                break
            register_codecs()
        else:
            break
    hint = " (pip install imagecodecs)" if codec.startswith("imagecodecs_") else ""
    raise DynamoError(f"{where}: {what} {codec!r} is not installed here, so its chunks cannot be decoded{hint}")


def attrs_differ(have, want: dict, only_wanted: bool = False) -> str | None:
    """None when a store's root attributes ``have`` match the wanted ``want``; otherwise the keys that differ, as
    ``"key=have's, not want's"`` joined by ", " (in ``want``'s order, then the keys only ``have`` holds).

    This is the one test of "the same dataset" (a complete store ``dynamo collect`` would reuse, a partial one it
    or ``EpisodeWriter`` would resume). Values compare as JSON (attrs are stored as JSON: a tuple is a list);
    ``views`` is ignored (the writer adds it with the first episode); ``only_wanted``: so are the keys ``want``
    lacks (a complete store may hold more)."""
    have = json.loads(json.dumps({k: v for k, v in have.items() if k != "views"}))
    want = json.loads(json.dumps(want))
    keys = [*want, *([] if only_wanted else [k for k in have if k not in want])]
    diff = [f"{k}={have.get(k)!r}, not {want.get(k)!r}" for k in keys if have.get(k, _ABSENT) != want.get(k, _ABSENT)]
    return ", ".join(diff) or None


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
        try:
            self.root = open_group(self.path)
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

    @property
    def has_pixels(self) -> bool:
        """False for a state-only collection (``dynamo collect --state-only``): its frames are all zeros."""
        if not hasattr(self, "_has_pixels"):     # read once: frames() asks on every loader batch
            self._has_pixels = self.root.attrs.get("pixels") != "none"
        return self._has_pixels

    # ---- reading ------------------------------------------------------------------------------
    def _no_pixels(self) -> None:
        if not self.has_pixels:
            raise DynamoError(f"{self.path}: collected with --state-only, so it has no pixels to encode; train a "
                              "policy on its state (--encoder state), or collect the demos again with pixels")

    def frames(self, start: int, stop: int) -> np.ndarray:
        """Frames of global steps [start, stop) as (T, V, H, W, 3) uint8 (refused for a state-only store)."""
        self._no_pixels()
        return self._frames(start, stop)

    def _frames(self, start: int, stop: int) -> np.ndarray:
        return np.stack([np.asarray(self.data[k][start:stop]) for k in self.views], axis=1)

    def frames_at(self, idx: np.ndarray) -> np.ndarray:
        """Frames at arbitrary global step indices, (len(idx), V, H, W, 3) uint8 (refused for a state-only store)."""
        self._no_pixels()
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

    def episode_tasks(self) -> np.ndarray | None:
        """(E,) int64 task index of each episode (meta/episode_tasks, into attrs ``task_names`` /
        ``task_instructions``), or None for a single-task store."""
        meta = self.root["meta"]
        if "episode_tasks" not in meta:
            return None
        x = np.asarray(meta["episode_tasks"][: self.n_episodes], dtype=np.int64)
        if len(x) != self.n_episodes:
            raise DynamoError(f"{self.path}/meta/episode_tasks: {len(x)} entries for {self.n_episodes} episodes")
        return x

    def episode(self, e: int) -> dict:
        """Episode ``e``: frames (T, V, H, W, 3) uint8 (zeros in a state-only store) and state / action (T, d)
        float32 (NaN / inf refused)."""
        s, t = int(self.episode_starts[e]), int(self.episode_ends[e])
        out = {"frames": self._frames(s, t)}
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


# ---- the env a store was recorded in ------------------------------------------------------------------------
FROM_FLAG, FROM_STORE = "from --env", "from the store's attributes"


def recorded_env(store: EpisodeStore) -> str | None:
    """The env a store's demonstrations come from (attrs ``env``, written by ``dynamo collect``); None for a store
    that records none (an imported real-robot dataset)."""
    env = store.attrs.get("env")
    return str(env) if env else None


def resolve_env(store: EpisodeStore, env: str | None = None, preset: str | None = None,
                has_preset: bool = True) -> tuple[str | None, str | None]:
    """(the env, where it came from: FROM_FLAG / FROM_STORE / None): ``env`` (``--env``) when given, else the
    store's recorded one. An ``env`` that contradicts the store's is refused in one line, unless ``preset`` (the
    hyperparameter row) is named explicitly: then the caller asked for that combination on purpose
    (``has_preset``: whether the verb has a --preset to say so)."""
    have = recorded_env(store)
    if env is None:
        return have, (FROM_STORE if have else None)
    if have is not None and env != have and preset is None:
        hint = f", or name the hyperparameter row with --preset to use {env!r} on it anyway" if has_preset else ""
        raise DynamoError(f"--env {env}: {store.path} records env {have!r} (its attrs); drop --env to use {have!r}{hint}")
    return env, FROM_FLAG


def env_line(env: str | None, source: str | None) -> str:
    """One line: which env a verb uses and where that came from (``resolve_env``)."""
    if env is None:
        return "env: none (the store records no env, as an imported dataset)"
    return f"env: {env} ({source})"
