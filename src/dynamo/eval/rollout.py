"""The rollout harness: any policy, any registered env, N seeded episodes in parallel, the benchmark's metric.

A *policy* is an object with ``reset()`` and ``act(obs) -> action`` (obs is the env's dict,
``{"pixels": (V, H, W, 3) uint8, "state": ...}``). It may also define ``bind_env(env)``, called once with the
worker's env before the first episode (scripted oracles and random policies read the env; learned
policies must not). Each worker builds its own policy with ``policy_factory()``, which must be picklable
when ``workers > 1`` (a top-level function, a class, or ``functools.partial`` of one).

Episodes run through the one episode loop, ``dynamo.envs.episode.run_episode`` (the same loop that makes the
demonstrations), without a terminal frame; a video shows the T + 1 observations, the last one included.

Seeds: episode i of an evaluation with seed S runs env seed ``EVAL_SEED_BASE + S * SEED_STRIDE + i``
(10**9 + ...), disjoint from the collector's training seeds ``K * SEED_STRIDE + i`` (see dynamo.envs.collect).
Before each episode the env's action space is seeded with the episode seed (random policies use it), and so is
torch's random generator (``torch.manual_seed(seed)``: VQ-BeT's sampled codes, a diffusion policy's noise), so an
evaluation repeats exactly, whatever the number of workers.

Goals. A goal-conditioned policy (its config's ``goal_conditioned``; it has ``set_goal(obs)``) is evaluated on an
env whose module gives goal observations: before episode i, ``goal_observation(env, seed)`` returns the last
observation of a scripted demonstration of that episode's goal from a seed no training or evaluation episode uses
(LIBERO Goal: the same goal, ``seed + GOAL_SEED_OFFSET``), and the policy's ``set_goal`` gets it. The goal image so
comes from a demonstration the policy was not trained on, as in the paper's goal-conditioned evaluation.

Tasks. A task-conditioned policy (BAKU: ``model.task_conditioned``; it has ``set_task``) is evaluated on an env whose
module names each episode's task, and before episode i the policy's ``set_task`` gets it (it finds it among the
tasks it was trained on; an unknown one is an error):

- an env module with ``task_reset_options(task)`` (the kitchen, whose tasks are orders of 4 sub-tasks, any of which
  a reset can plan) is reset into the policy's own tasks in turn: episode i does ``task_names[i % n]``, with the
  reset options that plan it (a learned task embedding knows only the tasks it was trained on); a task the env
  cannot plan is an error naming it, before any episode runs;
- otherwise, and for a policy that lists no tasks, the module's ``episode_task(env, seed)`` names the task that the
  seeded reset sets (LIBERO Goal: the name of goal ``seed % 10``, so episode i has goal i % 10).

Each episode records its ``task``, and the summary adds ``per_task``: the env's aggregate metrics over the episodes
of each task (kitchen: tasks_completed_mean, success_rate, ...), beside the overall ones (LIBERO Goal reports
``success_per_goal`` for any policy too). A policy that is not task-conditioned gets neither.

Metrics come from the env module: ``episode_metrics(infos)`` per episode (Push-T: final / max coverage,
success) and ``aggregate_metrics`` for the summary (Push-T: final_coverage_mean, the paper's number,
max_coverage_mean, success_rate, episodes).
"""

from __future__ import annotations

import functools
import os
import sys
import time
from concurrent.futures.process import BrokenProcessPool
from pathlib import Path
from typing import Callable

import numpy as np

from dynamo.envs import base as envs
from dynamo.envs.collect import EVAL_SEED_BASE, SEED_STRIDE
from dynamo.envs.episode import run_episode
from dynamo.errors import DynamoError
from dynamo.utils import seeded_torch, worker_pool, write_json


def eval_seed(seed: int, i: int) -> int:
    return EVAL_SEED_BASE + int(seed) * SEED_STRIDE + int(i)


# ---- reference policies --------------------------------------------------------------------------
class RandomPolicy:
    """Uniform samples from the env's action space (seeded per episode by the harness)."""

    def bind_env(self, env):
        self.space = env.action_space

    def reset(self):
        pass

    def act(self, obs):
        return self.space.sample()


class ExpertPolicy:
    """The env's scripted expert (``make_expert``), as a policy: it reads the env's simulator state."""

    def __init__(self, env_name: str):
        self.env_name = env_name
        self.expert = None

    def bind_env(self, env):
        self.expert = envs.make_expert(self.env_name, env)

    def reset(self):
        self.expert.reset()

    def act(self, obs):
        return self.expert.act(obs)


# ---- workers -------------------------------------------------------------------------------------
_WORKER: dict = {}


def _init_worker(env_name: str, policy_factory: Callable, image_size: int, max_steps: int, video_dir, fps: int):
    os.environ.setdefault("OMP_NUM_THREADS", "1")
    env = envs.make_env(env_name, image_size=image_size)
    policy = policy_factory()
    if hasattr(policy, "bind_env"):
        policy.bind_env(env)
    if video_dir is None and hasattr(env, "render_pixels") and getattr(policy, "encoder", False) is None:
        env.render_pixels = False   # a policy on the state (no encoder) needs no pixels: do not render them
    if goal_conditioned(policy) and not hasattr(envs.env_module(env_name), "goal_observation"):
        raise DynamoError(f"the policy is goal-conditioned, but {env_name!r} has no goals to give it "
                          "(goal-conditioned evaluation: libero_goal)")
    if task_conditioned(policy) and not hasattr(envs.env_module(env_name), "episode_task"):
        raise DynamoError(f"the policy is task-conditioned, but {env_name!r} has no tasks to give it "
                          "(task-conditioned evaluation: libero_goal, kitchen)")
    if "torch" in sys.modules:
        sys.modules["torch"].set_num_threads(1)
    _WORKER.update(env=env, policy=policy, env_name=env_name, max_steps=max_steps, video_dir=video_dir, fps=fps)


def _run_indexed(job: tuple[int, int, bool]) -> dict:
    """Episode ``i`` with env seed ``seed`` in this worker: its metrics (and its video when ``record``)."""
    i, seed, record = job
    w = _WORKER
    t0 = time.perf_counter()
    goal = {}
    if goal_conditioned(w["policy"]):
        goal_obs, goal_seed = envs.env_module(w["env_name"]).goal_observation(w["env"], seed)
        w["policy"].set_goal(goal_obs)
        goal = {"goal_seed": int(goal_seed)}
    options = None
    if task_conditioned(w["policy"]):
        task, options = _task_for_episode(w, i, seed)
        w["policy"].set_task(task)
        goal["task"] = task
    with seeded_torch(seed):                                          # a sampling policy's draws: this episode's own
        run = run_episode(w["env"], w["policy"], seed, w["max_steps"], record=record,  # no terminal frame: evaluation
                          options=options)
    ep = {"index": i, "seed": int(seed), "steps": len(run["infos"]), **envs.episode_metrics(w["env_name"], run["infos"]),
          **goal, "seconds": round(time.perf_counter() - t0, 3)}
    if record:
        from dynamo.eval.video import write_video

        frames = np.concatenate([run["frames"], run["final_obs"]["pixels"][None]])   # T + 1: ends on the last obs
        path = write_video(Path(w["video_dir"]) / f"episode_{i:03d}_seed{seed}.mp4", frames, fps=w["fps"])
        ep["video"] = str(path)
    return ep


def _task_for_episode(w: dict, i: int, seed: int) -> tuple[str, dict | None]:
    """(the task of episode ``i``, env seed ``seed``, for the worker's task-conditioned policy; the reset options
    that set it, or None): see the module docstring. The policy's tasks are checked against the env once, all of
    them, at its first episode (in the worker, so a DynamoError reaches the caller as itself)."""
    module = envs.env_module(w["env_name"])
    names = [str(t) for t in getattr(w["policy"], "task_names", None) or []]
    if not (names and hasattr(module, "task_reset_options")):
        return module.episode_task(w["env"], seed), None
    if "task_plan" not in w:
        w["task_plan"] = [(t, module.task_reset_options(t)) for t in names]
    return w["task_plan"][int(i) % len(names)]


MAX_TASK_LINES = 10     # a report prints the numbers of at most this many tasks (its JSON keeps every task's)


def per_task(env_name: str, episodes: list[dict]) -> dict | None:
    """{task: the env's aggregate metrics over its episodes} (tasks in order of first appearance; tables nested in
    them, LIBERO's success_per_goal, left out) when the episodes carry a task; None when they do not."""
    if not episodes or "task" not in episodes[0]:
        return None
    out = {}
    for task in dict.fromkeys(e["task"] for e in episodes):
        agg = envs.aggregate_metrics(env_name, [e for e in episodes if e["task"] == task])
        out[task] = {k: v for k, v in agg.items() if not isinstance(v, dict)}
    return out


def goal_conditioned(policy) -> bool:
    """Whether a policy wants a goal observation before each episode (a loaded policy's config says so)."""
    config = getattr(getattr(policy, "model", None), "config", None)
    return bool(getattr(config, "goal_conditioned", False)) and hasattr(policy, "set_goal")


def task_conditioned(policy) -> bool:
    """Whether a policy wants the task of each episode (``set_task``; a loaded BAKU policy's config says so)."""
    return bool(getattr(getattr(policy, "model", None), "task_conditioned", False)) and hasattr(policy, "set_task")


def evaluate(env_name: str, policy_factory: Callable, episodes: int, seed: int = 0, workers: int = 1,
             image_size: int = 96, video_dir=None, n_videos: int = 4, max_steps: int | None = None,
             out=None, progress: bool = True, fps: int = 10, overrides: dict | None = None) -> dict:
    """Run ``episodes`` seeded episodes; returns {"summary": aggregate + timing, "episodes": [per episode]}.

    Videos of the first ``n_videos`` episodes go to ``video_dir`` (views side by side); ``out`` (a .json
    path) receives the whole result. ``max_steps`` defaults to the env's registered limit. ``overrides`` (the
    run-time settings the factory applies, ``policy_factory``) is recorded in the summary.
    """
    spec = envs.get_spec(env_name)
    if int(episodes) <= 0:
        raise DynamoError(f"--episodes must be positive, got {episodes}")
    if int(workers) <= 0:
        raise DynamoError(f"--workers must be positive, got {workers}")
    max_steps = int(max_steps or spec.max_steps)
    record_n = min(int(n_videos), int(episodes)) if video_dir is not None else 0
    jobs = [(i, eval_seed(seed, i), i < record_n) for i in range(int(episodes))]
    init = (env_name, policy_factory, int(image_size), max_steps, None if video_dir is None else str(video_dir), fps)
    from tqdm import tqdm

    t0 = time.perf_counter()
    bar = tqdm(total=len(jobs), desc=f"eval {env_name}", unit="ep", disable=not progress, dynamic_ncols=True)
    results = []
    try:
        if workers == 1 or len(jobs) == 1:
            _init_worker(*init)
            for j in jobs:
                results.append(_run_indexed(j))
                bar.update(1)
        else:
            with worker_pool(min(workers, len(jobs)), _init_worker, init) as pool:
                try:
                    for r in pool.map(_run_indexed, jobs):  # in episode order
                        results.append(r)
                        bar.update(1)
                except BrokenProcessPool:
                    raise DynamoError(f"eval {env_name}: a worker process died (out of memory? killed?); "
                                      "try fewer --workers") from None
    finally:
        bar.close()
        _WORKER.clear()
    wall = time.perf_counter() - t0
    summary = envs.aggregate_metrics(env_name, results)
    tasks = per_task(env_name, results)
    if tasks is not None:
        summary["per_task"] = tasks
    steps = int(sum(r["steps"] for r in results))
    summary.update({"env": env_name, "seed": int(seed), "first_env_seed": jobs[0][1], "steps": steps,
                    "seconds": round(wall, 2), "env_steps_per_s": round(steps / max(wall, 1e-9), 1)})
    if overrides:
        summary["overrides"] = dict(overrides)
    result = {"summary": summary, "episodes": results}
    if out is not None:
        write_json(out, result)
    return result


# ---- what `dynamo eval` rolls out, and where it may write ---------------------------------------------
def policy_env(policy) -> str | None:
    """The env a loaded policy was trained for: its own ``env``, else its training store's ``env`` attr."""
    from dynamo.envs.base import REGISTRY

    env = getattr(policy, "env", None)
    if env not in REGISTRY:
        data = (getattr(policy, "meta", None) or {}).get("data")
        try:
            from dynamo.data.store import EpisodeStore

            env = EpisodeStore(data).attrs.get("env") if data else None
        except Exception:  # the training data may be gone: then we just do not know
            env = None
    return env if env in REGISTRY else None


def policy_factory(spec: str, env_name: str | None, overrides: dict | None = None):
    """(picklable factory, name, the policy's image size or None, its env or None) for --policy SPEC;
    ``overrides``: run-time settings of a policy folder (``dynamo eval --set``, see ``load_policy``)."""
    from dynamo.policies.deploy import load_policy

    if overrides and spec in ("expert", "random"):
        raise DynamoError(f"--set: the {spec} policy has no settings; --set changes a trained policy's run-time settings")
    if spec == "expert":
        return functools.partial(ExpertPolicy, env_name or "pusht"), "expert", None, None
    if spec == "random":
        return RandomPolicy, "random", None, None
    path = Path(spec)
    if not path.is_dir():
        raise DynamoError(f"{spec}: not a policy folder (expected expert, random or a folder from train-policy)")
    probe = load_policy(path, overrides=overrides)  # fail here, once, with the loader's message, before the workers
    size, env = getattr(probe, "image_size", None), policy_env(probe)
    del probe
    return functools.partial(load_policy, str(path), overrides=overrides or None), str(path), size, env


def inside(path, folder) -> bool:
    return path is not None and Path(path).resolve().parent == Path(folder).resolve()


def _is_eval_report(path) -> bool:
    import json

    try:
        r = json.loads(Path(path).read_text())
    except (OSError, ValueError):
        return False
    return isinstance(r, dict) and set(r) == {"summary", "episodes"}


def claim_outputs(policy: str, video, out, overwrite: bool = False):
    """The output rule (dynamo.outputs) for eval, checked before any rollout; returns a context for the rollouts.

    --video DIR is a folder eval makes and marks; an earlier eval's needs --overwrite, which removes only the
    videos and report that its mark lists. --out FILE may replace only an earlier eval report, with --overwrite.
    Neither may be, lie inside or contain the policy folder.
    """
    from contextlib import nullcontext

    from dynamo.outputs import check_file_output, check_inputs, claimed, input_paths, own_entries

    inputs = input_paths(policy) if policy not in ("expert", "random") else []
    if video:
        check_inputs(video, inputs, "--video")
    own = own_entries(video) if video and inside(out, video) else set()
    if out and Path(out).name not in own:
        check_file_output(out, verb="eval", inputs=inputs, overwrite=overwrite, is_own=_is_eval_report)
    if not video:
        return nullcontext()
    return claimed(video, verb="eval", inputs=inputs, overwrite=overwrite, name="--video")
