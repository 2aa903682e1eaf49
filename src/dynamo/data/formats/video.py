"""Video decoding (PyAV) and the ``video`` importer: a folder of per-episode recordings.

Expected tree (the path for real-robot recordings such as the paper's Allegro and xArm data)::

    SRC/
      <episode>/                    one folder per episode, any names, sorted naturally (ep2 < ep10)
        <camera>.mp4                a camera as a video file (.mp4 .avi .mov .mkv .webm) ...
        <camera>/000000.png ...     ... or as a folder of images (.png .jpg .jpeg .bmp), sorted naturally
        actions.npy | actions.csv   (T, da) one row per frame          (--action-key: the file's stem)
        states.npy  | states.csv    (T, ds) optional, one row per frame (--state-key: the file's stem)

Every episode must hold every camera (``--cameras a,b`` picks and orders them; the default is all
cameras of the first episode, sorted) and the same number of frames in each camera as rows in the
actions file. CSV files may have a header row; columns named timestamp / time / t / frame / frame_index /
index are dropped (they are clocks, not actions).
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from dynamo import DynamoError
from dynamo.data.formats._common import Episode, as_rows, natural_key, read_image_file, split_keys, to_uint8_rgb

VIDEO_EXTS = (".mp4", ".avi", ".mov", ".mkv", ".webm")
IMAGE_EXTS = (".png", ".jpg", ".jpeg", ".bmp")
ARRAY_EXTS = (".npy", ".csv")
CLOCK_COLUMNS = {"timestamp", "time", "t", "frame", "frame_index", "index"}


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


def read_video(path) -> np.ndarray:
    """Every frame of a video as (T, H, W, 3) uint8."""
    container, stream = _open(path)
    try:
        frames = [f.to_ndarray(format="rgb24") for _, f in _frames(container, stream, path)]
    finally:
        container.close()
    if not frames:
        raise DynamoError(f"{path}: video has no frames")
    return np.stack(frames)


def read_video_at(path, timestamps, tolerance_s: float) -> np.ndarray:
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
            frames.append(f.to_ndarray(format="rgb24"))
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
def read_table(path) -> np.ndarray:
    """actions/states file (.npy or .csv) -> (T, d) float32."""
    path = Path(path)
    if path.suffix == ".npy":
        try:
            x = np.load(path, allow_pickle=False)
        except Exception as e:
            raise DynamoError(f"{path}: unreadable .npy ({type(e).__name__}: {e})") from None
        return as_rows(x, str(path))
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
    if names is not None:
        if len(names) != x.shape[1]:
            raise DynamoError(f"{path}: header has {len(names)} columns, rows have {x.shape[1]}")
        keep = [i for i, n in enumerate(names) if n not in CLOCK_COLUMNS]
        x = x[:, keep]
    return x


def _find_table(ep_dir: Path, stems: list[str]) -> Path | None:
    for s in stems:
        for ext in ARRAY_EXTS:
            p = ep_dir / f"{s}{ext}"
            if p.exists():
                return p
    return None


def _cameras_in(ep_dir: Path, table_stems: set[str]) -> dict[str, Path]:
    cams = {}
    for p in ep_dir.iterdir():
        if p.is_dir() and any(q.suffix.lower() in IMAGE_EXTS for q in p.iterdir()):
            cams[p.name] = p
        elif p.is_file() and p.suffix.lower() in VIDEO_EXTS and p.stem not in table_stems:
            cams[p.stem] = p
    return cams


def _read_camera(p: Path) -> np.ndarray:
    if p.is_dir():
        files = sorted((q for q in p.iterdir() if q.suffix.lower() in IMAGE_EXTS), key=lambda q: natural_key(q.name))
        return to_uint8_rgb(np.stack([read_image_file(q) for q in files]), str(p))
    return read_video(p)


class VideoFolderSource:
    format = "video"

    def __init__(self, src, cameras=None, action_key=None, state_key=None):
        self.root = Path(src)
        if not self.root.is_dir():
            raise DynamoError(f"{self.root}: not a folder (expected one sub-folder per episode)")
        self.episode_dirs = sorted((p for p in self.root.iterdir() if p.is_dir() and not p.name.startswith(".")),
                                   key=lambda p: natural_key(p.name))
        if not self.episode_dirs:
            raise DynamoError(f"{self.root}: no episode folders (expected SRC/<episode>/<camera>.mp4 + actions.npy)")
        self.action_stems = split_keys(action_key) or ["actions", "action"]
        self.state_stems = split_keys(state_key) or ["states", "state"]
        self.state_required = state_key is not None
        first = self.episode_dirs[0]
        found = _cameras_in(first, set(self.action_stems + self.state_stems))
        if not found:
            raise DynamoError(f"{first}: no camera (expected <camera>.mp4 files or <camera>/ folders of images)")
        self.cameras = split_keys(cameras) or sorted(found, key=natural_key)
        missing = [c for c in self.cameras if c not in found]
        if missing:
            raise DynamoError(f"{first}: camera {missing[0]!r} is not there (found: {sorted(found)})")
        if _find_table(first, self.action_stems) is None:
            raise DynamoError(f"{first}: no actions file ({' / '.join(s + '.npy|.csv' for s in self.action_stems)})")
        self.n_episodes = len(self.episode_dirs)
        self.attrs = {}

    def __iter__(self):
        stems = set(self.action_stems + self.state_stems)
        for d in self.episode_dirs:
            found = _cameras_in(d, stems)
            views = []
            for c in self.cameras:
                if c not in found:
                    raise DynamoError(f"{d}: camera {c!r} is not there (found: {sorted(found)})")
                views.append(_read_camera(found[c]))
            a_path = _find_table(d, self.action_stems)
            if a_path is None:
                raise DynamoError(f"{d}: no actions file ({' / '.join(s + '.npy|.csv' for s in self.action_stems)})")
            s_path = _find_table(d, self.state_stems)
            if s_path is None and self.state_required:
                raise DynamoError(f"{d}: no state file {self.state_stems[0]}.npy|.csv")
            action = read_table(a_path)
            state = read_table(s_path) if s_path is not None else None
            ep = Episode(name=str(d), views=views, action=action, state=state)
            T = len(views[0])
            for name, x, p in (("actions", action, a_path), ("states", state, s_path)):
                if x is not None and len(x) != T:
                    raise DynamoError(f"{p}: {name} has {len(x)} rows but camera {self.cameras[0]!r} has {T} frames")
            yield ep
