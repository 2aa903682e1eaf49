"""Video decoding (PyAV) and the ``video`` importer: a folder of per-episode recordings.

Expected tree (the path for real-robot recordings such as the paper's Allegro and xArm data)::

    SRC/
      <episode>/                    one folder per episode, at any depth (SRC/<task>/<demo>/ works too):
                                    an episode folder is one holding an actions file; sorted naturally.
                                    When every episode folder lies below SRC in a folder of its own, that
                                    folder's name is the episode's task (instruction: its name, _ as spaces)
        actions.npy | actions.csv   (T, da) one row per frame         (--action-key: file stem(s))
        states.npy  | states.csv    (T, ds) optional                   (--state-key: file stem(s))
        <camera>.mp4                a camera as a video (.mp4 .avi .mov .mkv .webm), or
        <camera>/000000.png ...     as a folder of images (.png .jpg .jpeg .bmp), sorted naturally, or
        <camera>.npy | .pt | .pth   as a (T, H, W, 3) uint8 array (numpy, or a torch tensor)

Each episode must hold every camera (``--cameras a,b`` picks and orders them; the default is every
camera of the first episode, sorted) with as many frames as the actions file has rows. When a camera
name exists in several forms, the lossless one wins (array, then images, then video). A comma list
for ``--action-key`` / ``--state-key`` concatenates those files column-wise, e.g. the DynaMo LIBERO
release's ``--state-key robot0_joint_pos,robot0_eef,robot0_gripper_qpos,object_states``. CSV files may
have a header row; columns named timestamp / time / t / frame / frame_index / index are dropped
(clocks, not actions).

Streams recorded at different rates (e.g. a 30 Hz camera, a 60 Hz hand, a 50 Hz arm) are aligned by
time when their lengths differ (or ``--fps`` is given): every stream then needs a clock in seconds, on
one shared time base::

        <camera>_timestamps.npy | .csv   (T,) per camera; a video without one uses its frame times
        actions.csv with a t / time / timestamp column, or actions_timestamps.npy (same for states)

The episode's steps are camera 0's frames inside the span all streams cover; every other stream gives
the row nearest in time (an error if it has a gap of more than 1.5 of its usual spacing there).
``--fps F`` keeps the frame nearest each t0 + k / F (e.g. the paper's 4 Hz Allegro / 10 Hz xArm rates).
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from dynamo.errors import DynamoError
from dynamo.data.images import resize_frame, to_uint8_rgb
from dynamo.data.formats._common import (Episode, as_rows, concat_rows, load_npy, natural_key, read_image_file,
                                         split_keys)

VIDEO_EXTS = (".mp4", ".avi", ".mov", ".mkv", ".webm")
IMAGE_EXTS = (".png", ".jpg", ".jpeg", ".bmp")
ARRAY_EXTS = (".npy", ".csv")
FRAME_ARRAY_EXTS = (".npy", ".pt", ".pth")
CLOCK_COLUMNS = {"timestamp", "time", "t", "frame", "frame_index", "index"}
TIME_COLUMNS = ("timestamp", "time", "t")


# ---- decoding ------------------------------------------------------------------------------------
def _open(path):
    import av

    try:
        container = av.open(str(path))
        stream = container.streams.video[0]
    except IndexError:
        raise DynamoError(f"{path}: no video stream in this file") from None
    except Exception as e:  # av.error.* (InvalidDataError, FileNotFoundError, ...)
        raise DynamoError(f"{path}: unreadable video ({type(e).__name__}: {e})") from None
    stream.thread_type = "AUTO"
    return container, stream


def _frames(container, stream, path):
    """Yield (time_s, av.VideoFrame) in decode order; a broken stream becomes a DynamoError."""
    rate = float(stream.average_rate or stream.guessed_rate or 30)
    try:
        for i, f in enumerate(container.decode(stream)):
            yield (f.time if f.time is not None else i / rate), f
    except DynamoError:
        raise
    except Exception as e:
        raise DynamoError(f"{path}: unreadable video ({type(e).__name__}: {e})") from None


def read_video(path, size=None, with_times: bool = False):
    """Every frame of a video as (T, H, W, 3) uint8 (resized to ``size`` = (h, w) as decoded);
    with ``with_times`` also the (T,) presentation times in seconds."""
    container, stream = _open(path)
    times, frames = [], []
    try:
        for t, f in _frames(container, stream, path):
            times.append(t)
            frames.append(resize_frame(f.to_ndarray(format="rgb24"), size))
    finally:
        container.close()
    if not frames:
        raise DynamoError(f"{path}: video has no frames")
    return (np.stack(frames), np.asarray(times, dtype=np.float64)) if with_times else np.stack(frames)


def read_video_at(path, timestamps, tolerance_s: float, size=None) -> np.ndarray:
    """Frames nearest to ``timestamps`` (seconds, non-decreasing) as (T, H, W, 3) uint8.

    Seeks to the key frame before the first timestamp and decodes only up to the last, so an episode
    that is a window of a long multi-episode video (LeRobot v3.0) costs only its own frames.
    A timestamp with no frame within ``tolerance_s`` is an error (a dropped or missing frame).
    """
    ts = np.asarray(timestamps, dtype=np.float64)
    if len(ts) == 0:
        raise DynamoError(f"{path}: no timestamps asked for")
    if np.any(np.diff(ts) < 0):
        raise DynamoError(f"{path}: timestamps are not increasing")
    lo, hi = ts[0] - tolerance_s, ts[-1] + tolerance_s
    container, stream = _open(path)
    times, frames = [], []
    try:
        if lo > 0 and stream.time_base:
            container.seek(int(lo / float(stream.time_base)), stream=stream, backward=True, any_frame=False)
        for t, f in _frames(container, stream, path):
            if t < lo:
                continue
            if t > hi:
                break
            times.append(t)
            frames.append(resize_frame(f.to_ndarray(format="rgb24"), size))
    finally:
        container.close()
    if not frames:
        raise DynamoError(f"{path}: no frames between {ts[0]:.3f}s and {ts[-1]:.3f}s")
    times = np.asarray(times)
    j = np.clip(np.searchsorted(times, ts), 1, len(times) - 1) if len(times) > 1 else np.zeros(len(ts), int)
    if len(times) > 1:
        j = np.where(np.abs(times[j - 1] - ts) <= np.abs(times[j] - ts), j - 1, j)
    err = np.abs(times[j] - ts)
    bad = np.flatnonzero(err > tolerance_s)
    if len(bad):
        k = bad[0]
        raise DynamoError(
            f"{path}: no frame at t={ts[k]:.4f}s (nearest {times[j[k]]:.4f}s; {len(bad)} of {len(ts)} timestamps missing): "
            "the video is shorter than its table or has dropped frames"
        )
    return np.stack([frames[i] for i in j])


# ---- the folder-of-recordings importer -----------------------------------------------------------
def read_clock(path) -> np.ndarray | None:
    """``<stem>_timestamps.npy|.csv`` beside ``path`` (one time in seconds per row), if there is one."""
    path = Path(path)
    for ext in ARRAY_EXTS:
        p = path.with_name(f"{path.stem}_timestamps{ext}")
        if p.is_file():
            x = read_table(p)
            if x.shape[1] != 1:
                raise DynamoError(f"{p}: expected one time per row, got {x.shape[1]} columns")
            return x[:, 0].astype(np.float64)
    return None


def read_table_and_clock(path):
    """(T, d) float32 rows and their (T,) clock (a CSV time column, or a _timestamps file) or None."""
    path = Path(path)
    if path.suffix == ".csv":
        x, clock = _read_csv(path)
    else:
        x, clock = read_table(path), None
    return x, clock if clock is not None else read_clock(path)


def read_table(path) -> np.ndarray:
    """actions/states file (.npy or .csv) -> (T, d) float32."""
    path = Path(path)
    if path.suffix == ".npy":
        return as_rows(load_npy(path), str(path))
    return _read_csv(path)[0]


def _read_csv(path: Path):
    """-> (rows without clock columns, the first timestamp/time/t column as float64 or None)."""
    lines = [ln for ln in path.read_text().splitlines() if ln.strip()]
    if not lines:
        raise DynamoError(f"{path}: empty file")
    head = [c.strip() for c in lines[0].split(",")]
    try:
        [float(c) for c in head]
        names, body = None, lines
    except ValueError:
        names, body = [c.lower() for c in head], lines[1:]
    try:
        x = np.array([[float(c) for c in ln.split(",")] for ln in body], dtype=np.float32).reshape(len(body), -1)
    except ValueError as e:
        raise DynamoError(f"{path}: not a numeric CSV ({e})") from None
    clock = None
    if names is not None:
        if len(names) != x.shape[1]:
            raise DynamoError(f"{path}: header has {len(names)} columns, rows have {x.shape[1]}")
        times = [i for i, n in enumerate(names) if n in TIME_COLUMNS]
        if times:  # re-read the time column in float64: wall-clock seconds do not fit float32
            clock = np.array([float(ln.split(",")[times[0]]) for ln in body], dtype=np.float64)
        x = x[:, [i for i, n in enumerate(names) if n not in CLOCK_COLUMNS]]
    return as_rows(x, str(path)), clock


def _table(ep_dir: Path, stem: str) -> Path | None:
    for ext in ARRAY_EXTS:
        if (ep_dir / f"{stem}{ext}").is_file():
            return ep_dir / f"{stem}{ext}"
    return None


def _load_frame_array(p: Path) -> np.ndarray:
    if p.suffix == ".npy":
        return load_npy(p)
    try:
        import torch

        return torch.load(p, map_location="cpu", weights_only=True).numpy()
    except Exception as e:
        raise DynamoError(f"{p}: unreadable frame array ({type(e).__name__}: {e})") from None


def _cameras_in(ep_dir: Path, table_stems: set[str], only=None) -> dict[str, Path]:
    """camera name -> its file or folder; lossless forms win over video. Every .npy that is not a table is looked
    at (its header: frames are 4-D), and one that is not a numeric .npy is refused; with ``only`` (--cameras), only
    the .npy files of those cameras."""
    rank, cams = {}, {}
    for p in ep_dir.iterdir():
        ext = p.suffix.lower()
        if p.is_dir() and any(q.suffix.lower() in IMAGE_EXTS for q in p.iterdir()):
            name, r = p.name, 1
        elif p.is_file() and ext in VIDEO_EXTS:
            name, r = p.stem, 2
        elif p.is_file() and ext in FRAME_ARRAY_EXTS and p.stem not in table_stems:
            if only is not None and p.stem not in only:
                continue
            if ext == ".npy" and load_npy(p, mmap=True).ndim != 4:
                continue  # a per-step table (states, proprioception), not frames
            name, r = p.stem, 0
        else:
            continue
        if name not in cams or r < rank[name]:
            cams[name], rank[name] = p, r
    return cams


def _read_camera(p: Path, size):
    """-> (frames (T, h, w, 3) uint8, clock (T,) seconds or None): a ``<camera>_timestamps`` file
    if there is one, else a video's presentation times."""
    clock = read_clock(p)
    if p.is_dir():
        files = sorted((q for q in p.iterdir() if q.suffix.lower() in IMAGE_EXTS), key=lambda q: natural_key(q.name))
        frames = [resize_frame(read_image_file(q), size) for q in files]
        for q, f in zip(files, frames):
            if f.shape != frames[0].shape:
                raise DynamoError(f"{q}: a {f.shape[0]}x{f.shape[1]} image, but {files[0].name} is "
                                  f"{frames[0].shape[0]}x{frames[0].shape[1]}: a camera's frames share one size "
                                  "(or pass --image-size S to resize them all)")
        return np.stack(frames), clock
    if p.suffix.lower() in FRAME_ARRAY_EXTS:
        from dynamo.data.images import resize_frames

        return resize_frames(to_uint8_rgb(_load_frame_array(p), str(p)), size), clock
    frames, pts = read_video(p, size, with_times=True)
    return frames, clock if clock is not None else pts


def nearest(clock: np.ndarray, t: np.ndarray) -> np.ndarray:
    """Index of the entry of sorted ``clock`` nearest to each ``t``."""
    j = np.clip(np.searchsorted(clock, t), 1, max(len(clock) - 1, 1))
    if len(clock) == 1:
        return np.zeros(len(t), dtype=np.int64)
    return np.where(np.abs(clock[j - 1] - t) <= np.abs(clock[j] - t), j - 1, j)


def align(streams: list[tuple[str, int, np.ndarray | None]], fps: float | None, where: str,
          ref_name: str = "the first stream") -> list[np.ndarray]:
    """Row indices into every stream for the episode's steps.

    ``streams`` = [(name, length, clock or None)], the first is the reference (camera 0). When all
    lengths agree and no ``fps`` is asked for, rows pair up by index. Otherwise every stream needs a
    clock: the steps are the reference's frames inside the span all streams cover, give or take half
    a stream's spacing (subsampled to
    ``fps`` if given: the frame nearest each t0 + k / fps), and each stream contributes its row
    nearest in time. A stream with a gap longer than 1.5 of its usual spacing at a step is an error.
    """
    n0 = streams[0][1]
    if fps is None and all(n == n0 for _, n, _ in streams):
        return [np.arange(n0)] * len(streams)
    untimed = [name for name, _, c in streams if c is None]
    if untimed:
        off = [(name, n) for name, n, c in streams if n != n0] or [(streams[0][0], n0)]
        name, n = next(((nm, k) for nm, k in off if nm in untimed), off[0])
        raise DynamoError(f"{name}: {n} rows but {ref_name} has {n0} frames; to align by time instead, every stream "
                          f"needs timestamps and {Path(untimed[0]).name} has none (a {Path(untimed[0]).stem}_timestamps.npy, "
                          "or a t/time/timestamp column in a CSV)")
    for name, n, c in streams:
        if len(c) != n:
            raise DynamoError(f"{where}: {name} has {n} rows but {len(c)} timestamps")
        if np.any(np.diff(c) < 0):
            raise DynamoError(f"{where}: timestamps of {name} are not increasing")
    ref = streams[0][2]
    spacing = [float(np.median(np.diff(c))) if len(c) > 1 else np.inf for _, _, c in streams]
    inside = np.ones(len(ref), dtype=bool)  # within every stream's span, give or take half its spacing
    for (_, _, c), sp in zip(streams, spacing):
        inside &= (ref >= c[0] - 0.5 * sp) & (ref <= c[-1] + 0.5 * sp)
    steps = np.flatnonzero(inside)
    if len(steps) == 0:
        raise DynamoError(f"{where}: the streams' timestamps do not overlap")
    if fps is not None:
        t = ref[steps]
        targets = t[0] + np.arange(int(np.floor((t[-1] - t[0]) * fps + 1e-6)) + 1) / fps
        steps = steps[np.unique(nearest(t, targets))]
    out = []
    for (name, n, c), sp in zip(streams, spacing):
        idx = nearest(c, ref[steps])
        gap = np.abs(c[idx] - ref[steps])
        if np.any(gap > 1.5 * sp + 1e-6):
            k = int(np.argmax(gap))
            raise DynamoError(f"{where}: {name} has no row within {1.5 * sp:.4f}s of t={ref[steps][k]:.4f}s (a gap)")
        out.append(idx)
    return out


class VideoFolderSource:
    format = "video"

    def __init__(self, src, cameras=None, action_key=None, state_key=None, image_size=None, fps=None):
        self.root = Path(src)
        self.fps = fps
        if not self.root.is_dir():
            raise DynamoError(f"{self.root}: not a folder (expected one sub-folder per episode)")
        self.size = image_size
        given_a, given_s = split_keys(action_key), split_keys(state_key)
        # default stems: the first of actions/action (states/state) that the first episode has
        self.action_stems = given_a
        self.state_stems = given_s
        stems = given_a or ["actions", "action"]
        self.episode_dirs = sorted(
            {p.parent for s in stems for ext in ARRAY_EXTS for p in self.root.rglob(f"{s}{ext}")
             if not any(part.startswith(".") for part in p.relative_to(self.root).parts)},
            key=lambda p: natural_key(str(p.relative_to(self.root))))
        if not self.episode_dirs:
            raise DynamoError(f"{self.root}: no episode folders (a folder holding {stems[0]}.npy|.csv and "
                              "<camera>.mp4 files or <camera>/ image folders)")
        first = self.episode_dirs[0]
        if self.action_stems is None:
            self.action_stems = [next(s for s in stems if _table(first, s))]
        if self.state_stems is None:
            self.state_stems = [s for s in ("states", "state") if _table(first, s)][:1]
        table_stems = set(self.action_stems + self.state_stems)
        self.wanted = split_keys(cameras)   # --cameras: only their files are read; else every .npy is looked at
        found = _cameras_in(first, table_stems, self.wanted)
        if not found:
            raise DynamoError(f"{first}: no camera (expected <camera>.mp4, <camera>/ images or <camera>.npy frames)")
        self.cameras = split_keys(cameras) or sorted(found, key=natural_key)
        missing = [c for c in self.cameras if c not in found]
        if missing:
            raise DynamoError(f"{first}: camera {missing[0]!r} is not there (found: {sorted(found)})")
        self.n_episodes = len(self.episode_dirs)
        self.attrs = {"action_files": self.action_stems, "state_files": self.state_stems}
        # SRC/<task>/<demo>/: the parent folder names the task, when every episode folder has one below SRC
        nested = all(d.parent != self.root for d in self.episode_dirs)
        self.tasks = [d.parent.name if nested else None for d in self.episode_dirs]

    def _tables(self, d: Path, stems: list[str], what: str):
        out = []
        for s in stems:
            p = _table(d, s)
            if p is None:
                raise DynamoError(f"{d}: no {what} file {s}.npy|.csv")
            out.append((p, *read_table_and_clock(p)))
        return out

    def __iter__(self):
        table_stems = set(self.action_stems + self.state_stems)
        for d, task in zip(self.episode_dirs, self.tasks):
            actions = self._tables(d, self.action_stems, "action")
            states = self._tables(d, self.state_stems, "state")
            found = _cameras_in(d, table_stems, self.wanted)
            views, streams = [], []
            for c in self.cameras:
                if c not in found:
                    raise DynamoError(f"{d}: camera {c!r} is not there (found: {sorted(found)})")
                frames, clock = _read_camera(found[c], self.size)
                views.append(frames)
                streams.append((str(found[c]), len(frames), clock))
            streams += [(str(p), len(x), clock) for p, x, clock in actions + states]
            idx = align(streams, self.fps, str(d), f"camera {self.cameras[0]!r}")
            V = len(views)
            views = [v[i] for v, i in zip(views, idx[:V])]
            tables = [x[i] for (_, x, _), i in zip(actions + states, idx[V:])]
            yield Episode(name=str(d), views=views, action=concat_rows(tables[:len(actions)]),
                          state=concat_rows(tables[len(actions):]), task=task)
