"""Importers: datasets people already have -> EpisodeStore.

    lerobot   LeRobotDataset v2.0 / v2.1 / v3.0 (meta/info.json, parquet, mp4 or images in parquet); a folder, or
              a Hub dataset repo id ORG/NAME (read from the Hugging Face cache, downloaded there first: formats.hub)
    zarr      Diffusion Policy replay-buffer zarr (validated in place, or copied with other keys)
    hdf5      robomimic / LIBERO (data/demo_<n>), Minari (episode_<n>), D4RL (flat arrays + terminals)
    video     a folder of per-episode recordings: <episode>/<camera>.mp4 or <camera>/ images + actions.npy|csv

Each format module has a Source class, ``Source(src, cameras, action_key, state_key)`` with ``cameras``
(source names of the views, in order), ``n_episodes``, ``attrs`` and ``__iter__`` yielding one
``Episode`` at a time (``image_size`` (h, w) or None: readers resize frames as they decode them). ``import_dataset`` streams those episodes through an ``EpisodeWriter``: memory
holds one episode, the output appears at ``out`` only when every episode is written (the writer fills
``out.partial`` and renames it), and any error removes the partial folder.

Tasks: a reader sets ``Episode.task`` (and ``instruction``) where its source names the episode's task (LeRobot's
``tasks``, LIBERO's ``problem_info`` language instruction, a video folder's parent folder); the store then holds
``meta/episode_tasks`` and the attrs ``task_names`` / ``task_instructions`` (:meth:`EpisodeStore.episode_tasks`).
"""

from __future__ import annotations

import importlib
from pathlib import Path

import numpy as np

from dynamo.errors import DynamoError
from dynamo.data.images import resize_frames
from dynamo.data.formats._common import Episode, parse_size
from dynamo.data.formats.hub import resolve_source

FORMATS = {
    "lerobot": ("dynamo.data.formats.lerobot", "LeRobotSource"),
    "zarr": ("dynamo.data.formats.zarr_dp", "ZarrSource"),
    "hdf5": ("dynamo.data.formats.hdf5", "HDF5Source"),
    "video": ("dynamo.data.formats.video", "VideoFolderSource"),
}

__all__ = ["FORMATS", "Episode", "open_source", "import_dataset"]


TIMED = ("lerobot", "video")  # formats whose steps carry timestamps: they can be resampled with fps=


def open_source(fmt: str, src, cameras=None, action_key=None, state_key=None, image_size=None, fps=None):
    """The reader for ``src`` in format ``fmt`` (checks layout, cameras and keys up front)."""
    if fmt not in FORMATS:
        raise DynamoError(f"format {fmt!r}: unknown (choose from {', '.join(FORMATS)})")
    extra = {}
    if fps is not None:
        if fmt not in TIMED:
            raise DynamoError(f"--fps: {fmt} datasets carry no timestamps to resample by; use --every N")
        if float(fps) <= 0:
            raise DynamoError(f"--fps: {fps} is not a positive rate")
        extra["fps"] = float(fps)
    module, cls = FORMATS[fmt]
    try:
        mod = importlib.import_module(module)
    except ModuleNotFoundError as e:
        raise DynamoError(f"format {fmt!r} needs the {e.name!r} package: pip install 'dynamo[formats]'") from None
    return getattr(mod, cls)(src, cameras=cameras, action_key=action_key, state_key=state_key,
                             image_size=parse_size(image_size), **extra)


def import_dataset(fmt: str, src, out, cameras=None, action_key=None, state_key=None, image_size=None,
                   fps: float | None = None, every: int = 1, progress: bool = True, overwrite: bool = False,
                   revision: str | None = None):
    """Convert ``src`` into an EpisodeStore at ``out``, one episode at a time; returns the store.

    ``src`` of a ``lerobot`` dataset may be a Hub repo id (``ORG/NAME``, not an existing path, and ``ORG`` not a
    local folder) at ``revision`` (default main): its snapshot in the Hugging Face cache is read, downloaded first
    where missing (:mod:`dynamo.data.formats.hub`; ``HF_HUB_OFFLINE=1`` reads only the cache); ``out`` may not lie
    inside that snapshot.

    ``image_size`` (S or (H, W) or 'HxW') resizes every frame with PIL's antialiased bilinear filter
    (no crop, aspect ratio not kept). Without it, cameras of different sizes are all resized to the largest
    one's (most pixels; its frames pass unchanged) and one line says so; every episode must then have the
    first one's camera sizes.
    ``fps`` resamples timed sources (lerobot, video) to that rate by timestamps (the step nearest each
    t0 + k / fps); ``every`` keeps every n-th step of any source. Both pick actions, they do not sum
    them: right for absolute actions (poses, joint targets), not for deltas.
    """
    from tqdm import tqdm

    from dynamo.data.writer import EpisodeWriter

    size = parse_size(image_size)
    every = int(every)
    if every < 1:
        raise DynamoError(f"--every: {every} is not a positive step")
    src, hub = resolve_source(fmt, src, revision, progress)
    if hub:                             # the snapshot folder is an input too: no output inside the Hub's cache
        from dynamo.outputs import check_inputs

        check_inputs(out, [src])
    source = open_source(fmt, src, cameras=cameras, action_key=action_key, state_key=state_key, image_size=size, fps=fps)
    attrs = {
        "source_format": fmt, "source": str(Path(src).resolve()), **hub, "cameras": list(source.cameras),
        "image_size": list(size) if size else None,
        **{k: v for k, v in source.attrs.items() if k not in ("views",)},
    }
    if fps is not None:
        attrs["source_fps"], attrs["fps"] = attrs.get("fps"), float(fps)
    if every > 1:
        attrs["every"] = every
        if attrs.get("fps"):
            attrs["source_fps"], attrs["fps"] = attrs["fps"], attrs["fps"] / every
    writer = EpisodeWriter(out, attrs=_jsonable(attrs), overwrite=overwrite)
    hw, steps, native = None, 0, None
    tasks = _Tasks()
    try:
        with tqdm(total=source.n_episodes, unit="ep", desc=f"import {fmt}", disable=None if progress else True) as bar:
            for ep in source:
                if every > 1:
                    ep = _every(ep, every)
                ep.check(source.cameras)
                if image_size is None:
                    sizes = {c: tuple(v.shape[1:3]) for c, v in zip(source.cameras, ep.views)}
                    if native is None and len(set(sizes.values())) > 1:
                        size = _largest(sizes)
                        _say(f"cameras differ in size ({', '.join(f'{c} {h}x{w}' for c, (h, w) in sizes.items())}); "
                             f"every camera is resized to the largest, {size[0]}x{size[1]} (--image-size to choose)")
                        writer.root.attrs["image_size"] = list(size)
                    if native is not None and sizes != native:
                        raise DynamoError(f"{ep.name}: cameras are {sizes}, the first episode's {native}; "
                                          "pass --image-size S")
                    native = sizes
                views = [resize_frames(v, size) for v in ep.views]  # readers resize as they decode: a no-op then
                sizes = {c: tuple(v.shape[1:3]) for c, v in zip(source.cameras, views)}
                if len(set(sizes.values())) > 1:
                    raise DynamoError(f"{ep.name}: cameras have different image sizes {sizes}; pass --image-size S")
                if hw is not None and tuple(views[0].shape[1:3]) != hw:
                    raise DynamoError(f"{ep.name}: images are {tuple(views[0].shape[1:3])}, earlier episodes {hw}; "
                                      "pass --image-size S")
                hw = tuple(views[0].shape[1:3])
                meta = tasks.episode_meta(ep, writer.n_episodes)
                try:
                    writer.add_episode(np.stack(views, axis=1), state=ep.state, action=ep.action, episode_meta=meta,
                                       **ep.extra)
                except DynamoError as e:
                    raise DynamoError(f"{ep.name}: {e}") from None
                steps += len(views[0])
                bar.update(1)
                bar.set_postfix(frames=steps, refresh=False)
        if writer.n_episodes == 0:
            raise DynamoError(f"{src}: no episodes")
        if tasks.names:                                  # meta/episode_tasks indexes these (EpisodeStore.episode_tasks)
            writer.root.attrs.update(task_names=list(tasks.names), task_instructions=list(tasks.instructions))
    except BaseException:
        writer.abort()
        raise
    return writer.commit()


def _largest(sizes: dict) -> tuple[int, int]:
    """The (h, w) of the camera with the most pixels (the first such camera on a tie)."""
    return max(sizes.values(), key=lambda hw: hw[0] * hw[1])


def _say(msg: str) -> None:
    import sys

    print(f"dynamo import: note: {msg}", file=sys.stderr, flush=True)


def _every(ep: Episode, n: int) -> Episode:
    cut = (lambda x: None if x is None else x[::n])
    return Episode(name=ep.name, views=[v[::n] for v in ep.views], action=cut(ep.action), state=cut(ep.state),
                   extra={k: v[::n] for k, v in ep.extra.items()}, task=ep.task, instruction=ep.instruction)


class _Tasks:
    """The tasks of an import, indexed in order of first appearance: ``names`` / ``instructions`` become the store's
    attrs ``task_names`` / ``task_instructions`` and each episode's index its row of meta/episode_tasks. Every
    episode has a task or none has (a store's task table covers all its episodes)."""

    def __init__(self):
        self.names: list[str] = []
        self.instructions: list[str] = []
        self.first: bool | None = None          # whether the first episode had a task

    def episode_meta(self, ep: Episode, n_written: int) -> dict:
        has = ep.task is not None
        if self.first is None:
            self.first = has
        if has != self.first:
            raise DynamoError(f"{ep.name}: {'has' if has else 'has no'} task ({ep.task!r}) but episode 0 "
                              f"{'has none' if has else 'has one'}; a store holds a task for every episode or for none")
        if not has:
            return {}
        name = str(ep.task)
        if name not in self.names:
            self.names.append(name)
            self.instructions.append(str(ep.instruction) if ep.instruction else name.replace("_", " "))
        return {"episode_tasks": np.int64(self.names.index(name))}


def _jsonable(d: dict) -> dict:
    import json

    return json.loads(json.dumps(d, default=lambda o: o.tolist() if hasattr(o, "tolist") else str(o)))
