"""Rollout videos: views side by side, upscaled (nearest) for viewing, mp4 via imageio-ffmpeg, gif fallback."""

from __future__ import annotations

import os
from pathlib import Path

import numpy as np

from dynamo.utils import atomic_path


def tile_views(frames: np.ndarray) -> np.ndarray:
    """(T, V, H, W, 3) or (T, H, W, 3) uint8 -> (T, H, V*W, 3): views side by side."""
    frames = np.asarray(frames)
    if frames.ndim == 4:
        return frames
    T, V, H, W, C = frames.shape
    return frames.transpose(0, 2, 1, 3, 4).reshape(T, H, V * W, C)


def upscale(frames: np.ndarray, min_height: int = 256) -> np.ndarray:
    """Integer nearest-neighbour upscale of (T, H, W, 3) so that H >= min_height (H, W kept even for mp4)."""
    k = max(1, int(np.ceil(min_height / frames.shape[1])))
    if k > 1:
        frames = frames.repeat(k, axis=1).repeat(k, axis=2)
    H, W = frames.shape[1:3]
    return frames[:, : H - H % 2, : W - W % 2]


def write_video(path, frames: np.ndarray, fps: int = 10, min_height: int = 256) -> Path:
    """Write frames ((T, V, H, W, 3) or (T, H, W, 3) uint8) to ``path`` (.mp4; .gif if ffmpeg fails).

    Returns the path written (the suffix may have changed to .gif)."""
    import imageio.v2 as imageio

    frames = upscale(tile_views(frames), min_height)
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    if path.suffix.lower() != ".gif":
        try:
            with atomic_path(path.with_suffix(".mp4")) as tmp:
                _write_mp4(tmp, frames, fps)
            return path.with_suffix(".mp4")
        except Exception:  # no ffmpeg / codec here: fall back to gif
            pass
    gif = path.with_suffix(".gif")
    with atomic_path(gif) as tmp:
        imageio.mimsave(str(tmp), list(frames), format="GIF", duration=1000 / fps, loop=0)
    return gif


def _write_mp4(path, frames: np.ndarray, fps: int) -> None:
    import imageio_ffmpeg

    T, H, W, _ = frames.shape
    w = imageio_ffmpeg.write_frames(str(path), (W, H), fps=fps, codec="libx264", quality=7, macro_block_size=2,
                                    ffmpeg_log_level="error", output_params=["-f", "mp4"])
    w.send(None)  # start ffmpeg
    for f in frames:
        w.send(np.ascontiguousarray(f))
    w.close()


def video_ok(path: os.PathLike) -> bool:
    p = Path(path)
    return p.exists() and p.stat().st_size > 0
