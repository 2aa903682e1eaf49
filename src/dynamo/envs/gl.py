"""Offscreen GL for the mujoco envs (kitchen, libero_goal): call ``prepare()`` before mujoco is imported.

- ``MUJOCO_GL`` defaults to ``egl``, which works headless with mesa's EGL + llvmpipe (libegl1, libgl1-mesa-dri);
  the user's own setting wins.
- mesa's software GL (llvmpipe) and triton each load their own LLVM: once a GL context has loaded mesa's, importing
  triton -- which torch does when it builds its first optimiser -- segfaults. Loading triton first is safe.
"""

from __future__ import annotations

import importlib.util
import os


def prepare() -> bool:
    """Set the GL backend and preload triton; returns whether the user had chosen ``MUJOCO_GL`` themselves."""
    chosen = "MUJOCO_GL" in os.environ
    os.environ.setdefault("MUJOCO_GL", "egl")
    if importlib.util.find_spec("triton") is not None:
        try:
            import triton  # noqa: F401
        except Exception:
            pass
    return chosen
