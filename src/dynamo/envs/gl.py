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


MAX_IMAGE = 4096    # px: the largest square frame the mujoco envs render (an offscreen buffer of 4096^2 is ~130 MB)


def check_size(size: int, env: str) -> None:
    """Refuse, before any model is loaded or GL touched, a frame size the offscreen renderer will not make."""
    from dynamo.errors import DynamoError

    if int(size) > MAX_IMAGE:
        raise DynamoError(f"--image-size {size}: {env} renders frames of at most {MAX_IMAGE} px; choose a smaller one")


def make_renderer(model, height: int, width: int, env: str):
    """A ``mujoco.Renderer`` for ``model`` (its offscreen buffer grown to the frame size). A GL backend that cannot
    make an offscreen context here (MUJOCO_GL=osmesa without libOSMesa, glfw without a display) is one DynamoError
    naming MUJOCO_GL; the half-made renderer and GL context go quietly (their __del__ would print a traceback)."""
    import contextlib
    import gc
    import sys
    import warnings

    import mujoco

    from dynamo.errors import DynamoError

    vis = model.vis.global_
    vis.offwidth, vis.offheight = max(vis.offwidth, int(width)), max(vis.offheight, int(height))
    r = mujoco.Renderer.__new__(mujoco.Renderer)
    r._gl_context = r._mjr_context = None        # what its close() (and __del__) reads if __init__ stops early
    failed, hook = None, sys.unraisablehook
    sys.unraisablehook = lambda unraisable: None
    try:
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")       # glfw's GLFWError warnings before it fails
            try:
                r.__init__(model, int(height), int(width))
            except Exception as e:
                first = (str(e).strip().splitlines() or [""])[0][:160]
                failed = f"{type(e).__name__}{': ' + first if first else ''}"
        if failed:
            with contextlib.suppress(Exception):
                r.close()
            del r
            gc.collect()
    finally:
        sys.unraisablehook = hook
    if failed:
        raise DynamoError(f"{env}: cannot render {width}x{height} px frames offscreen with "
                          f"MUJOCO_GL={os.environ.get('MUJOCO_GL', '')} ({failed}); MUJOCO_GL=egl (the default) works "
                          "headless with libegl1 and libgl1-mesa-dri")
    return r
