"""Video decoding (PyAV) and the ``video`` importer: a folder of per-episode recordings.

Expected tree (the path for real-robot recordings such as the paper's Allegro and xArm data)::

    SRC/
      <episode>/                    one folder per episode, at any depth (SRC/<task>/<demo>/ works too):
                                    an episode folder is one holding an actions file; sorted naturally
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
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from dynamo import DynamoError
from dynamo.data.formats._common import (
    Episode, as_rows, concat_rows, natural_key, read_image_file, resize_frame, split_keys, to_uint8_rgb,
)

VIDEO_EXTS = (".mp4", ".avi", ".mov", ".mkv", ".webm")
IMAGE_EXTS = (".png", ".jpg", ".jpeg", ".bmp")
ARRAY_EXTS = (".npy", ".csv")
FRAME_ARRAY_EXTS = (".npy", ".pt", ".pth")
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


def read_video(path, size=None) -> np.ndarray:
    """Every frame of a video as (T, H, W, 3) uint8 (resized to ``size`` = (h, w) as decoded)."""
    container, stream = _open(path)
    try:
        frames = [resize_frame(f.to_ndarray(format="rgb24"), size) for _, f in _frames(container, stream, path)]
    finally:
        container.close()
    if not frames:
        raise DynamoError(f"{path}: video has no frames")
    return np.stack(frames)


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
        x = x[:, [i for i, n in enumerate(names) if n not in CLOCK_COLUMNS]]
    return x


def _table(ep_dir: Path, stem: str) -> Path | None:
    for ext in ARRAY_EXTS:
        if (ep_dir / f"{stem}{ext}").is_file():
            return ep_dir / f"{stem}{ext}"
    return None


def _load_frame_array(p: Path) -> np.ndarray:
    try:
        if p.suffix == ".npy":
            return np.load(p, allow_pickle=False)
        import torch

        return torch.load(p, map_location="cpu", weights_only=True).numpy()
    except Exception as e:
        raise DynamoError(f"{p}: unreadable frame array ({type(e).__name__}: {e})") from None


def _cameras_in(ep_dir: Path, table_stems: set[str]) -> dict[str, Path]:
    """camera name -> its file or folder; lossless forms win over video."""
    rank, cams = {}, {}
    for p in ep_dir.iterdir():
        ext = p.suffix.lower()
        if p.is_dir() and any(q.suffix.lower() in IMAGE_EXTS for q in p.iterdir()):
            name, r = p.name, 1
        elif p.is_file() and ext in VIDEO_EXTS:
            name, r = p.stem, 2
        elif p.is_file() and ext in FRAME_ARRAY_EXTS and p.stem not in table_stems:
            if ext == ".npy" and len(np.load(p, mmap_mode="r", allow_pickle=False).shape) != 4:
                continue  # a per-step table (states, proprioception), not frames
            name, r = p.stem, 0
        else:
            continue
        if name not in cams or r < rank[name]:
            cams[name], rank[name] = p, r
    return cams


def _read_camera(p: Path, size) -> np.ndarray:
    if p.is_dir():
        files = sorted((q for q in p.iterdir() if q.suffix.lower() in IMAGE_EXTS), key=lambda q: natural_key(q.name))
        return np.stack([resize_frame(read_image_file(q), size) for q in files])
    if p.suffix.lower() in FRAME_ARRAY_EXTS:
        from dynamo.data.formats._common import resize_frames

        return resize_frames(to_uint8_rgb(_load_frame_array(p), str(p)), size)
    return read_video(p, size)


class VideoFolderSource:
    format = "video"

    def __init__(self, src, cameras=None, action_key=None, state_key=None, image_size=None):
        self.root = Path(src)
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
        found = _cameras_in(first, table_stems)
        if not found:
            raise DynamoError(f"{first}: no camera (expected <camera>.mp4, <camera>/ images or <camera>.npy frames)")
        self.cameras = split_keys(cameras) or sorted(found, key=natural_key)
        missing = [c for c in self.cameras if c not in found]
        if missing:
            raise DynamoError(f"{first}: camera {missing[0]!r} is not there (found: {sorted(found)})")
        self.n_episodes = len(self.episode_dirs)
        self.attrs = {"action_files": self.action_stems, "state_files": self.state_stems}

    def _tables(self, d: Path, stems: list[str], what: str):
        out = []
        for s in stems:
            p = _table(d, s)
            if p is None:
                raise DynamoError(f"{d}: no {what} file {s}.npy|.csv")
            out.append((p, read_table(p)))
        return out

    def __iter__(self):
        table_stems = set(self.action_stems + self.state_stems)
        for d in self.episode_dirs:
            actions = self._tables(d, self.action_stems, "action")
            states = self._tables(d, self.state_stems, "state")
            found = _cameras_in(d, table_stems)
            views = []
            for c in self.cameras:
                if c not in found:
                    raise DynamoError(f"{d}: camera {c!r} is not there (found: {sorted(found)})")
                views.append(_read_camera(found[c], self.size))
            T = len(views[0])
            for p, x in actions + states:
                if len(x) != T:
                    raise DynamoError(f"{p}: {len(x)} rows but camera {self.cameras[0]!r} has {T} frames")
            yield Episode(name=str(d), views=views, action=concat_rows([x for _, x in actions]),
                          state=concat_rows([x for _, x in states]))
