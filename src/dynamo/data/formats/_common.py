"""Shared pieces of the importers: the Episode a reader yields, image normalisation, resizing, key lists.

Every reader turns one source episode into an ``Episode``: one (T, H, W, 3) uint8 array per camera plus
(T, d) float32 state/action. The driver in ``dynamo.data.formats`` resizes, checks and writes it, so a
reader only has to know its file layout.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from dynamo.errors import DynamoError
from dynamo.data.images import refuse_non_finite, resize_frames, to_uint8_rgb


@dataclass
class Episode:
    name: str                                   # file / group it came from: named in errors
    views: list[np.ndarray]                     # V x (T, H, W, 3) uint8, in camera order
    action: np.ndarray | None = None            # (T, da) float32
    state: np.ndarray | None = None             # (T, ds) float32
    extra: dict = field(default_factory=dict)   # further (T, k) arrays written as data/<key>
    task: str | None = None                     # the episode's task (a name or an instruction); None: none given
    instruction: str | None = None              # its language instruction, when the source names the task otherwise

    def check(self, cameras: list[str]) -> int:
        """The episode's length T; every view, the action and the state must agree on it."""
        if not self.views:
            raise DynamoError(f"{self.name}: no camera frames")
        T = len(self.views[0])
        for cam, v in zip(cameras, self.views):
            if len(v) != T:
                raise DynamoError(f"{self.name}: camera {cam!r} has {len(v)} frames, camera {cameras[0]!r} has {T}")
        if T == 0:
            raise DynamoError(f"{self.name}: empty episode (0 frames)")
        for k, v in (("action", self.action), ("state", self.state), *self.extra.items()):
            if v is not None and len(v) != T:
                raise DynamoError(f"{self.name}: {k} has {len(v)} rows but the cameras have {T} frames")
        return T


def split_keys(s: str | None) -> list[str] | None:
    """'a,b' -> ['a', 'b']; None / '' -> None."""
    if s is None:
        return None
    keys = [k.strip() for k in str(s).split(",") if k.strip()]
    return keys or None


def as_rows(x, where: str) -> np.ndarray:
    """Any numeric (T,) / (T, ...) array -> (T, d) float32. A NaN or inf is refused, naming the first bad row, and
    so are rows of no values (a (T, 0) table: nothing to learn or act on)."""
    x = np.asarray(x)
    if x.dtype == object or not (np.issubdtype(x.dtype, np.number) or x.dtype == np.bool_):
        raise DynamoError(f"{where}: not a numeric array (dtype {x.dtype})")
    if x.ndim == 0:
        raise DynamoError(f"{where}: a single value, expected one row per step")
    width = int(np.prod(x.shape[1:]))
    if width == 0:
        raise DynamoError(f"{where}: shape {tuple(x.shape)}, rows of no values (expected (T, d) with d >= 1)")
    x = x.astype(np.float32)
    refuse_non_finite(x, where)
    return x.reshape(len(x), width) if x.ndim != 2 else x


def load_npy(path, mmap: bool = False) -> np.ndarray:
    """A .npy file of numbers (``mmap``: memory-mapped, only its header read). Refused, naming the file: anything
    that is not a .npy file (junk, a truncated header) and an array of Python objects (pickled data, which an
    importer never loads)."""
    from numpy.lib import format as npf

    try:
        with open(path, "rb") as f:
            try:
                version = npf.read_magic(f)
            except ValueError:
                raise DynamoError(f"{path}: not a .npy file (it does not start with the NumPy header)") from None
            try:
                read = npf.read_array_header_1_0 if version == (1, 0) else npf.read_array_header_2_0
                _, _, dtype = read(f)
            except ValueError as e:
                raise DynamoError(f"{path}: corrupt .npy header ({e})") from None
    except OSError as e:
        raise DynamoError(f"{path}: unreadable ({e.strerror or e})") from None
    if dtype.hasobject:
        raise DynamoError(f"{path}: an array of Python objects (dtype {dtype}), i.e. pickled data, which is never "
                          "loaded; expected numbers")
    try:
        return np.load(path, mmap_mode="r" if mmap else None, allow_pickle=False)
    except Exception as e:
        raise DynamoError(f"{path}: unreadable .npy ({type(e).__name__}: {e})") from None


def concat_rows(parts: list[np.ndarray]) -> np.ndarray | None:
    return None if not parts else np.concatenate(parts, axis=1) if len(parts) > 1 else parts[0]


def looks_like_images(shape, dtype) -> bool:
    """(T, H, W, C) or (T, C, H, W) with C in {1, 3, 4} and H, W >= 8."""
    if len(shape) != 4:
        return False
    if shape[-1] in (1, 3, 4) and min(shape[1:3]) >= 8:
        return True
    return shape[1] in (1, 3, 4) and min(shape[2:4]) >= 8 and dtype == np.uint8


def parse_size(s) -> tuple[int, int] | None:
    """'96' -> (96, 96); '120x160' -> (120, 160) as (H, W); None -> None."""
    if s is None or s == "":
        return None
    if isinstance(s, int):
        return (s, s)
    if isinstance(s, (tuple, list)):
        return (int(s[0]), int(s[1]))
    parts = str(s).lower().replace(",", "x").split("x")
    try:
        hw = tuple(int(p) for p in parts)
    except ValueError:
        raise DynamoError(f"--image-size: {s!r} is not S or HxW") from None
    if len(hw) == 1:
        hw = (hw[0], hw[0])
    if len(hw) != 2 or min(hw) <= 0:
        raise DynamoError(f"--image-size: {s!r} is not S or HxW")
    return hw


def read_frames(arr, start: int, stop: int, size, where: str, chunk: int = 256) -> np.ndarray:
    """Rows [start, stop) of an on-disk image array (h5py / zarr) as (T, h, w, 3) uint8, read and
    resized ``chunk`` frames at a time."""
    if size is None:
        return to_uint8_rgb(arr[start:stop], where)
    parts = [resize_frames(to_uint8_rgb(arr[i:min(i + chunk, stop)], where if i == start else f"{where}, frames "
                                        f"from {i - start} on"), size) for i in range(start, stop, chunk)]
    return np.concatenate(parts) if parts else np.zeros((0, *size, 3), np.uint8)


def decode_image_bytes(data: bytes, where: str) -> np.ndarray:
    """PNG / JPEG / ... bytes -> (H, W, 3) uint8."""
    import io

    from PIL import Image

    try:
        with Image.open(io.BytesIO(data)) as im:
            return np.asarray(im.convert("RGB"))
    except Exception as e:
        raise DynamoError(f"{where}: unreadable image ({type(e).__name__}: {e})") from None


def read_image_file(path, where: str | None = None) -> np.ndarray:
    from PIL import Image

    try:
        with Image.open(path) as im:
            return np.asarray(im.convert("RGB"))
    except Exception as e:
        raise DynamoError(f"{where or path}: unreadable image ({type(e).__name__}: {e})") from None


def natural_key(s: str):
    """Sort 'ep2' before 'ep10'."""
    import re

    return [int(t) if t.isdigit() else t for t in re.split(r"(\d+)", str(s))]
