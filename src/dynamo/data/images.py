"""Frames: any common layout to (T, H, W, 3) uint8, and the one resize (PIL bilinear, antialiased) that the
importers, the embedding cache and deployment all use, so a deployed policy sees what it was trained on."""

from __future__ import annotations

import numpy as np

from dynamo.errors import DynamoError


def refuse_non_finite(x: np.ndarray, where: str) -> None:
    from dynamo.data.store import first_bad_row

    bad = first_bad_row(x)
    if bad is not None:
        raise DynamoError(f"{where}: row {bad} holds NaN or inf")


def to_uint8_rgb(x, where: str) -> np.ndarray:
    """Frames in any common layout -> (T, H, W, 3) uint8.

    Accepts HWC or CHW, 1 (grey), 3 (RGB) or 4 (RGBA: alpha dropped) channels, uint8 or float
    (floats with max <= 1 are scaled by 255, others rounded and clipped to [0, 255]).
    """
    x = np.asarray(x)
    if x.ndim == 3:  # (T, H, W) grey
        x = x[..., None]
    if x.ndim != 4:
        raise DynamoError(f"{where}: frames have shape {x.shape}, expected (T, H, W, 3)")
    if x.shape[-1] not in (1, 3, 4) and x.shape[1] in (1, 3, 4):
        x = x.transpose(0, 2, 3, 1)  # CHW -> HWC
    c = x.shape[-1]
    if c not in (1, 3, 4):
        raise DynamoError(f"{where}: frames have shape {x.shape}, expected (T, H, W, 3)")
    if c == 4:
        x = x[..., :3]
    if x.dtype != np.uint8:
        if not np.issubdtype(x.dtype, np.number):
            raise DynamoError(f"{where}: frames have dtype {x.dtype}, expected uint8")
        x = x.astype(np.float32)
        refuse_non_finite(x, where)   # NaN would become a black pixel without a word
        if x.size and float(x.max()) <= 1.0:
            x = x * 255.0
        x = np.clip(np.rint(x), 0, 255).astype(np.uint8)
    if c == 1:
        x = np.repeat(x, 3, axis=-1)
    return np.ascontiguousarray(x)


def resize_frames(x: np.ndarray, size: tuple[int, int] | None) -> np.ndarray:
    """(T, H, W, 3) uint8 -> (T, h, w, 3) uint8, each frame resized with PIL's bilinear filter.

    PIL's bilinear resampling is antialiased: when shrinking, the triangle filter is widened by the
    reduction factor, so every source pixel contributes (no aliasing from skipped pixels). The aspect
    ratio is not kept: frames are scaled to exactly (h, w), no cropping.
    """
    if size is None or tuple(x.shape[1:3]) == tuple(size):
        return x
    from PIL import Image

    h, w = size
    out = np.empty((len(x), h, w, 3), dtype=np.uint8)
    for i, f in enumerate(x):
        out[i] = np.asarray(Image.fromarray(f).resize((w, h), Image.BILINEAR))
    return out


def resize_frame(f: np.ndarray, size: tuple[int, int] | None) -> np.ndarray:
    """One (H, W, 3) uint8 frame, resized like ``resize_frames`` (readers call it as they decode, so a
    large source frame never has to stay in memory)."""
    if size is None or tuple(f.shape[:2]) == tuple(size):
        return f
    from PIL import Image

    return np.asarray(Image.fromarray(f).resize((size[1], size[0]), Image.BILINEAR))
