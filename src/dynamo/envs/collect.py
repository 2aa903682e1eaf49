"""Demonstrations from a scripted expert, for any env module with ``expert_episode(seed, image_size)``.

Each env module's ``expert_episode`` runs its expert through the one episode loop
(``dynamo.envs.episode.run_episode``, the loop evaluation uses too) and returns the stored arrays (frames,
state, action: frame/state t is what action t was chosen from, plus the terminal frame its ``TERMINAL_ACTION``
declares), ``success`` and ``metrics``, and optionally ``episode_meta`` ({key: scalar}, stored as meta/<key>: a
multi-task env's ``episode_tasks``, the index of the episode's task in the module's ``TASK_NAMES`` /
``TASK_INSTRUCTIONS``, which the store's attrs ``task_names`` / ``task_instructions`` list). A module without such a
fixed table may instead name each episode's task, ``task`` (and ``instruction``; the kitchen: the episode's order of 4
sub-tasks, one of 840): the store's table is then the distinct tasks in order of first appearance, as the importers
build theirs (:class:`_TaskTable`). A candidate is kept when ``success`` is true.

Seeds. Candidate episode ``i`` (i = 0, 1, 2, ...) of a collection with seed K runs the expert on env seed
``K * SEED_STRIDE + i``. Only successful episodes are kept: a failed candidate is dropped and the next
seed is tried, so the dataset is "the first N successful candidates", a deterministic function of
(env, K, image size). With the default K = 0 the seeds are 0, 1, 2, ...; evaluation
(``dynamo.eval.rollout``) uses seeds from ``EVAL_SEED_BASE`` = 10**9 on, so they never overlap
(for any K < 10,000 and fewer than 100,000 candidates per collection).

Parallel workers run candidates ahead in seed order; results are written in seed order, so the output
is identical for any number of workers. The store is filled through ``EpisodeWriter`` (atomic: it lives
in ``<out>.partial`` until complete). A killed collection is resumed by running the same command again:
the partial store's attrs (env, image size, seed; compared by ``dynamo.data.store.attrs_differ``) must
match, its whole episodes are kept, and ``meta/episode_seeds`` tells where to continue.

State only (``state_only=True``, ``dynamo collect --state-only``): for an env module that declares ``STATE_ONLY``
(its expert reads the state, and ``make_env(render=False)`` skips the renderer: Block Pushing, the kitchen), the
episodes are simulated without pixels, several times faster. The store keeps its usual layout with all-zero
frames (they compress to almost nothing) and the attribute ``pixels = "none"``, so that anything that would read
them (pretraining, an image encoder, a probe) is refused in one line; policies on ``--encoder state`` train on it.
The same seeds give the same states and actions as a collection with pixels.
"""

from __future__ import annotations

import importlib
import os
from collections import deque
from concurrent.futures.process import BrokenProcessPool
from pathlib import Path
from typing import Callable

import numpy as np

from dynamo.data.store import COMMITTED, EpisodeStore, attrs_differ
from dynamo.data.writer import EpisodeWriter, partial_path
from dynamo.envs.base import env_module, get_spec
from dynamo.errors import DynamoError
from dynamo.utils import worker_pool

SEED_STRIDE = 100_000
EVAL_SEED_BASE = 10**9
FORMAT = "dynamo-collect-1"
NO_PIXELS = "none"          # the store attribute ``pixels`` of a state-only collection


def candidate_seed(seed: int, i: int) -> int:
    return int(seed) * SEED_STRIDE + int(i)


def _episode(module: str, seed: int, image_size: int, state_only: bool = False,
             options: dict | None = None) -> tuple[int, dict]:
    """Worker: (seed, one expert episode of env module ``module``) (the module goes by name: picklable)."""
    mod = importlib.import_module(module)
    if not state_only and not options:
        return seed, mod.expert_episode(seed, image_size)
    env = mod.make_env(image_size=image_size, **({"render": False} if state_only else {}), **(options or {}))
    try:
        return seed, mod.expert_episode(seed, image_size, env=env)
    finally:
        env.close()


def dataset_attrs(env_name: str, image_size: int, seed: int, state_only: bool = False,
                  options: dict | None = None) -> dict:
    attrs = {"format": FORMAT, "env": env_name, "image_size": int(image_size), "seed": int(seed),
             "seed_rule": f"seed * {SEED_STRIDE} + i, successful episodes only"}
    if state_only:
        attrs["pixels"] = NO_PIXELS
    if options:
        attrs["env_options"] = dict(sorted(options.items()))
    return attrs


def check_options(env_name: str, module, options: dict | None) -> dict:
    """``dynamo collect --set`` options checked against the env module's ``COLLECT_OPTIONS`` (name -> type) and
    ``COLLECT_RULES``: the make_env keywords that change which demonstrations are collected (the kitchen's
    ``orders``). An env without them, or an unknown name, is one DynamoError."""
    if not options:
        return {}
    kinds = getattr(module, "COLLECT_OPTIONS", None)
    if not kinds:
        raise DynamoError(f"collect --set {', '.join(options)}: {env_name} takes no collect settings "
                          "(envs that do: kitchen)")
    from dynamo.settings import check_settings

    rules = getattr(module, "COLLECT_RULES", {})
    return check_settings(dict(options), kinds, rules, where=f"{env_name} collect setting")


def collect(env_name: str, episodes: int, image_size: int = 96, seed: int = 0, out: str | os.PathLike = "data",
            workers: int = 1, progress: bool = True, max_candidates: int | None = None,
            on_episode: Callable[[int, dict], None] | None = None, state_only: bool = False,
            options: dict | None = None) -> EpisodeStore:
    """Collect ``episodes`` successful expert episodes of ``env_name`` into the store ``out``.

    ``max_candidates`` (default 3 * episodes + 20) bounds how many seeds are tried before giving up.
    ``on_episode(n_written, episode)`` is called after each written episode (progress hooks, tests).
    ``state_only``: simulate without pixels (see the module docstring). ``options``: the env's collect settings
    (:func:`check_options`; the kitchen's ``orders``), passed to its ``make_env`` and kept in the attrs
    ``env_options``, so that a store collected with other options is another dataset.
    One process at a time collects into ``out`` (its output lock, :func:`dynamo.outputs.output_lock`): a second is
    refused, never handed the first one's live partial store.
    """
    from dynamo.outputs import output_lock

    with output_lock(out, "collect"):
        return _collect(env_name, episodes, image_size, seed, out, workers, progress, max_candidates, on_episode,
                        state_only, options)


def _collect(env_name, episodes, image_size, seed, out, workers, progress, max_candidates, on_episode, state_only,
             options=None):
    spec = get_spec(env_name)           # unknown name -> DynamoError
    module = env_module(env_name)       # missing extra -> DynamoError
    if not hasattr(module, "expert_episode"):
        raise DynamoError(f"environment {env_name!r} has no scripted expert (expert_episode) to collect with")
    if state_only and not getattr(module, "STATE_ONLY", False):
        raise DynamoError(f"collect --state-only: {env_name}'s expert episodes are not simulated without pixels "
                          "(envs that are: blockpush, kitchen)")
    if int(episodes) <= 0:
        raise DynamoError(f"--episodes must be positive, got {episodes}")
    if int(image_size) <= 0:
        raise DynamoError(f"--image-size must be positive, got {image_size}")
    if int(workers) <= 0:
        raise DynamoError(f"--workers must be positive, got {workers}")
    options = check_options(env_name, module, options)
    out = Path(out)
    attrs = dataset_attrs(env_name, image_size, seed, state_only, options)
    if getattr(module, "STATE_NAMES", None):
        attrs["state_names"] = list(module.STATE_NAMES)
    if getattr(module, "TASK_INSTRUCTIONS", None):        # multi-task envs: meta/episode_tasks indexes these
        attrs["task_names"] = list(module.TASK_NAMES)
        attrs["task_instructions"] = list(module.TASK_INSTRUCTIONS)
    if out.exists():
        _check_existing(out, attrs)
        store = EpisodeStore(out)
        if store.n_episodes >= episodes:
            return store  # the same dataset, already complete
        raise DynamoError(f"{out}: already holds {store.n_episodes} episodes of this dataset (asked for {episodes}); "
                          "choose another --out")
    max_candidates = int(max_candidates or 3 * episodes + 20)

    table = None if "task_names" in attrs else _TaskTable.of_partial(out, attrs)   # episodes may name their task
    if table is not None and table.names:
        if _resumable(out, {**attrs, **table.attrs()}):  # the partial's table so far: part of the attrs it resumes with
            attrs = {**attrs, **table.attrs()}
        else:
            table = _TaskTable()
    writer = EpisodeWriter(out, attrs=attrs, resume=_resumable(out, attrs))  # refuses a partial with other attrs
    if table is not None:
        table.keep_committed(writer)
    n_done = writer.n_episodes   # the committed episodes; each one's seed is in meta/episode_seeds
    if n_done > episodes:
        raise DynamoError(f"{writer.tmp}: a partial collection already holds {n_done} > {episodes} episodes; "
                          "ask for at least that many or remove it")
    next_i = (int(writer.root["meta"]["episode_seeds"][n_done - 1]) - candidate_seed(seed, 0) + 1) if n_done else 0

    bar = _progress(episodes, n_done, env_name, enabled=progress)
    tried = failed = 0
    try:
        for ep_seed, ep in _episodes_in_order(spec.module, seed, next_i, image_size, workers, max_candidates - next_i,
                                              lambda: episodes - writer.n_episodes, state_only, options):
            tried += 1
            if not ep["success"]:
                failed += 1
                bar.set_postfix(failed=failed, tried=tried)
                continue
            bar.set_postfix(failed=failed, tried=tried, refresh=False)
            meta = {"episode_seeds": np.int64(ep_seed), **ep.get("episode_meta", {})}
            if table is not None:
                meta.update(table.episode_meta(ep, ep_seed, writer))
            writer.add_episode(frames=ep["frames"], state=ep.get("state"), action=ep.get("action"), episode_meta=meta)
            bar.update(1)
            if on_episode is not None:
                on_episode(writer.n_episodes, ep)
            if writer.n_episodes >= episodes:
                break
    except Exception:
        if writer.n_episodes == 0:         # an error (a full disk, a frame size the renderer refuses) before any
            writer.abort()                 # episode: nothing to resume, the partial goes (a kill or Ctrl-C leaves it)
        raise
    finally:
        bar.close()
    if writer.n_episodes < episodes:
        raise DynamoError(f"{env_name}: only {writer.n_episodes}/{episodes} successful episodes in "
                          f"{max_candidates} seeds; the partial store {writer.tmp} is kept (rerun to resume)")
    return writer.commit()


def _episodes_in_order(module: str, seed: int, start: int, image_size: int, workers: int, budget: int,
                       need: Callable[[], int], state_only: bool = False, options: dict | None = None):
    """Yield (seed, expert episode) for candidates start, start+1, ... (at most ``budget``) in seed order.

    With workers, up to 2 per worker run ahead, but never more than ``need()`` (episodes still wanted)."""
    seeds = iter([candidate_seed(seed, i) for i in range(start, start + max(budget, 0))])
    if workers == 1:
        for s in seeds:
            if need() <= 0:
                return
            yield _episode(module, s, image_size, state_only, options)
        return
    with worker_pool(workers) as pool:
        window: deque = deque()

        def top_up():
            while len(window) < min(2 * workers, need()):
                s = next(seeds, None)
                if s is None:
                    return
                window.append(pool.submit(_episode, module, s, image_size, state_only, options))

        try:
            top_up()
            while window:
                try:
                    result = window.popleft().result()
                except BrokenProcessPool:
                    raise DynamoError("collect: a worker process died (out of memory? killed?); rerun the same "
                                      "command to resume, perhaps with fewer --workers") from None
                yield result
                top_up()
        finally:
            for f in window:
                f.cancel()


class _TaskTable:
    """The task table of a collection whose episodes name their task (``task`` / ``instruction`` of expert_episode):
    the distinct tasks in order of first appearance, in seed order, so the same for any number of workers.

    A new task goes into the store's attrs ``task_names`` / ``task_instructions`` just *before* the first episode
    that has it is written, so every committed episode's index is in the attrs; a resumed collection reads the table
    back from its partial store and cuts it to the tasks its committed episodes use (a kill between the two writes
    leaves one task too many). Every episode has a task or none has (a store's table covers all its episodes)."""

    def __init__(self, names=(), instructions=()):
        self.names, self.instructions = list(names), list(instructions)
        self.first: bool | None = None         # whether the first episode had a task
        self.partial: Path | None = None       # the partial store resumed, when it held episodes

    @classmethod
    def of_partial(cls, out: Path, attrs: dict) -> _TaskTable:
        """The table of ``<out>.partial`` when it is this collection's (its other attrs match ``attrs``), else empty."""
        tmp = partial_path(out)
        if not tmp.exists():
            return cls()
        try:
            have = dict(_zarr_group(tmp).attrs)
        except Exception:  # not readable: EpisodeWriter decides what to do with it
            return cls()
        names, instr = have.pop("task_names", None), have.pop("task_instructions", None)
        if not names or attrs_differ(have, attrs) is not None:
            return cls()
        return cls(names, instr or names)

    def attrs(self) -> dict:
        return {"task_names": list(self.names), "task_instructions": list(self.instructions)}

    def keep_committed(self, writer: EpisodeWriter) -> None:
        """Cut a resumed table to the tasks of the writer's committed episodes (all of them when there are none)."""
        meta = writer.root["meta"]
        n = writer.n_episodes
        used = np.asarray(meta["episode_tasks"][:n]) if n and "episode_tasks" in meta else np.zeros(0, np.int64)
        self.first = bool(len(used)) if n else None
        self.partial = writer.tmp if n else None
        keep = int(used.max()) + 1 if len(used) else 0
        if keep < len(self.names):
            self.names, self.instructions = self.names[:keep], self.instructions[:keep]
            self._write(writer)

    def _write(self, writer: EpisodeWriter) -> None:
        if self.names:
            writer.root.attrs.update(self.attrs())
        else:
            for k in ("task_names", "task_instructions"):
                if k in writer.root.attrs:
                    del writer.root.attrs[k]

    def episode_meta(self, ep: dict, seed: int, writer: EpisodeWriter) -> dict:
        """{"episode_tasks": index} of episode ``ep`` (of env seed ``seed``), its task added to the table (and the
        attrs) if new; {} for an env whose episodes have no task."""
        has = ep.get("task") is not None
        if self.first is None:
            self.first = has
        if has != self.first:
            older = (f"; {self.partial} was collected without tasks by an older dynamo: remove it or choose another "
                     "--out") if has and self.partial is not None else ""
            raise DynamoError(f"collect: the episode of seed {seed} {'has' if has else 'has no'} task, but the "
                              f"earlier ones {'have none' if has else 'have one'}; a store holds a task for every "
                              f"episode or for none{older}")
        if not has:
            return {}
        name = str(ep["task"])
        if name not in self.names:
            self.names.append(name)
            self.instructions.append(str(ep.get("instruction") or name))
            self._write(writer)
        return {"episode_tasks": np.int64(self.names.index(name))}


def _resumable(out: Path, attrs: dict) -> bool:
    """Resume ``<out>.partial`` unless it is ours and holds no whole episode yet (killed before the first one
    was written: then it starts afresh). A partial with other attrs is left to EpisodeWriter to refuse."""
    tmp = partial_path(out)
    if not tmp.exists():
        return True
    try:
        root = _zarr_group(tmp)
        ours = attrs_differ(root.attrs, attrs) is None
        ends = root["meta"]["episode_ends"]
        empty = int(ends.attrs.get(COMMITTED, len(ends))) == 0
    except Exception:  # not a readable zarr group: let EpisodeWriter report it
        return True
    return not (ours and empty)


def _zarr_group(path: Path):
    import zarr

    return zarr.open_group(str(path), mode="r")


def _check_existing(out: Path, attrs: dict) -> None:
    try:
        old = EpisodeStore(out).attrs
    except DynamoError:
        raise DynamoError(f"{out}: exists and is not a dataset from `dynamo collect`; choose another --out") from None
    diff = attrs_differ(old, attrs, only_wanted=True)
    for key in ("pixels", "env_options"):     # a state-only store is not one with pixels, nor orders=8 the default
        if diff is None and old.get(key) != attrs.get(key):
            diff = f"{key}={old.get(key)!r}, not {attrs.get(key)!r}"
    if diff is not None:
        raise DynamoError(f"{out}: holds a different dataset ({diff}); choose another --out or remove it")


def _progress(total: int, initial: int, desc: str, enabled: bool):
    from tqdm import tqdm

    return tqdm(total=total, initial=initial, desc=f"collect {desc}", unit="ep", disable=not enabled, dynamic_ncols=True)
